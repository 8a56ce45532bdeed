"""Association across photos, on the true wires of a scene projected into its true cameras
(no rendering: fast), with the noise and the clutter a segmentation leaves."""

from __future__ import annotations

import numpy as np
import pytest
from curve_helpers import photo_curves
from mavlink_helpers import scene_trajectory

from process.associate import AssociationConfig, associate, sample_curves
from process.build_problem import plane_assignment
from process.wires2d import Wire2D, normals_of
from sim.random_scene import random_scene
from sim.scene import cap_megapixels
from sim.trajectory import Trajectory
from sim.world import build_world
from sim.world_flight import camera_model


def photos(name: str, noise_px: float, seed: int = 0):
    scene, world, traj, _ = scene_trajectory(name)
    return _projected(scene, world, traj, noise_px, seed)


def random_photos(seed: int, max_megapixels: float, noise_px: float = 0.3):
    """The same on a scene of the random family (seeds < 1000 only: the tuning seeds)."""
    assert seed < 1000
    scene = cap_megapixels(random_scene(seed), max_megapixels)
    world = build_world(scene)
    return _projected(scene, world, Trajectory(world, scene.seed), noise_px, seed)


def _projected(scene, world, traj, noise_px: float, seed: int):
    cam = camera_model(scene)
    rng = np.random.default_rng(seed)
    poses, segs, truth_of = {}, {}, {}
    for seq, t in enumerate(traj.photo_times_s):
        pose = traj.camera_pose(t)
        poses[seq] = pose
        segs[seq], shows = photo_curves(cam, pose, [w.points_enu_m for w in world.wires],
                                        rng, noise_px)
        truth_of.update({(seq, i): wi for i, wi in shows.items()})
    return cam, poses, segs, truth_of, world


@pytest.mark.parametrize("name", ["drone-3wire", "handheld-6wire"])
def test_every_wire_is_one_group_acrossphotos(name: str) -> None:
    cam, poses, segs, truth_of, world = photos(name, noise_px=0.3)
    curves = sample_curves(segs, cam, AssociationConfig())
    a = associate(curves, poses, cam, None, AssociationConfig())
    labels = [{truth_of[(c.seq, c.wire2d_id)] for c in g} for g in a.groups]
    assert all(len(lab) == 1 for lab in labels), labels  # no group mixes two wires
    assert sorted(next(iter(lab)) for lab in labels) == list(range(len(world.wires)))
    # each group holds every photo that saw its wire
    for g, lab in zip(a.groups, labels):
        seen = {seq for (seq, _), wi in truth_of.items() if wi == next(iter(lab))}
        assert {c.seq for c in g} == seen
    # the starting plane lies near the true one (the solvers refine it)
    normal = np.array([np.cos(a.phi), np.sin(a.phi), 0.0])
    for g, off, lab in zip(a.groups, a.offsets, labels):
        true_pts = world.wires[next(iter(lab))].points_enu_m
        assert abs(off - float(np.median(true_pts @ normal))) < 0.05 * abs(
            off - np.mean([p.position_enu_m for p in poses.values()], axis=0) @ normal)


def test_a_curve_seen_once_is_left_out_and_said() -> None:
    cam, poses, segs, truth_of, world = photos("drone-3wire", noise_px=0.3)
    stray = np.column_stack([np.linspace(100, 2200, 300), np.linspace(300, 420, 300)])
    segs[4].wires.append(Wire2D(99, stray, normals_of(stray), 0.3, 2.0))
    a = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)
    assert any(c.seq == 4 and c.wire2d_id == 99 for c in a.rejected)
    assert any("photo 4: curve 99 matches no curve" in w for w in a.warnings)
    assert len(a.groups) == len(world.wires)


def test_planes_from_offsets() -> None:
    labels, centres = plane_assignment([-4.1, 3.9, -3.95, 4.05, -4.0, 4.1], 2)
    assert labels == [0, 1, 0, 1, 0, 1]
    assert centres == pytest.approx([-4.0167, 4.0167], abs=1e-3)
    assert plane_assignment([1.0, 2.0], None) == ([0, 1], [1.0, 2.0])


def test_a_curve_bridged_onto_another_wire_is_cut() -> None:
    cam, _, segs, _, _ = photos("drone-3wire", noise_px=0.3)
    a, b = segs[5].wires[0].points_px, segs[5].wires[1].points_px
    # the segmentation's merging ran from the end of one wire across 200+ px to another
    left, right = a[a[:, 0] < 1000], b[b[:, 0] > 1300]
    bridged = np.vstack([left, right])
    segs[5].wires = [Wire2D(0, bridged, normals_of(bridged), 0.4, 2.0)]
    curves = [c for c in sample_curves(segs, cam, AssociationConfig()) if c.seq == 5]
    assert len(curves) == 2 and {c.wire2d_id for c in curves} == {0}
    assert curves[0].px[:, 0].max() < 1000
    assert curves[1].px[:, 0].min() > 1300


def test_wires_crossing_in_the_image_are_not_mixed() -> None:
    """random-5: a 277 m pass beside three wires at one height that cross eye level, so
    their images cross in photos 4-7 of 24. On the sweep's planes alone pairs of two wires
    from neighbouring photos agreed better (1.1 px) than pairs of one wire (3.1 px): two
    wires came out in two groups each, and 4 curves sat in another wire's group."""
    cam, poses, segs, truth_of, _ = random_photos(5, 2.0)
    a = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)
    seen: dict[int, set[int]] = {}
    for (seq, _), wi in truth_of.items():
        seen.setdefault(wi, set()).add(seq)
    largest = {wi: 0 for wi in seen}
    astray = 0
    for g in a.groups:
        labels = [truth_of[(c.seq, c.wire2d_id)] for c in g]
        major = max(set(labels), key=labels.count)
        astray += len(labels) - labels.count(major)
        largest[major] = max(largest[major], len({c.seq for c, lab in zip(g, labels)
                                                   if lab == major}))
    whole = [wi for wi in seen if largest[wi] >= 0.9 * len(seen[wi])]
    assert len(whole) >= 2, (largest, {wi: len(s) for wi, s in seen.items()})
    assert astray <= 2


def test_a_flight_across_the_span_gets_planes_across_the_wires() -> None:
    """random-12 flies across the span looking along the wires: the normal across the
    camera path (the paper's) lies along the wires, 90 deg off; the curves give it."""
    cam, poses, segs, _, world = random_photos(12, 1.0)
    a = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)
    run = world.wires[0].points_enu_m[-1, :2] - world.wires[0].points_enu_m[0, :2]
    normal = np.array([np.cos(a.phi), np.sin(a.phi)])
    off = np.degrees(np.arcsin(abs(normal @ run) / np.linalg.norm(run)))
    assert off < 1.0


def test_a_crossing_flight_sweeps_both_sides_of_its_cameras() -> None:
    """A flight that crosses the span has cameras on both sides of the wires' planes: the
    sweep must hold planes behind, between and ahead (the old sweep: ahead only, from
    2 m, where random-12's wires, 1 m and 8 m off the cameras' mean, never were)."""
    from process.associate import sweep_offsets

    one_side = sweep_offsets(np.array([-0.4, 0.0, 0.5]), 2.0, 120.0, 48)
    assert len(one_side) == 48 and one_side.min() == pytest.approx(2.0)
    both = sweep_offsets(np.linspace(-24.0, 24.0, 8), 2.0, 120.0, 48)
    assert both.min() == pytest.approx(-120.0) and both.max() == pytest.approx(120.0)
    assert np.all(np.diff(both) > 0)
    gaps = np.diff(both)
    inner = np.abs(both[:-1]) < 2.0
    near_step = one_side[1] - one_side[0]  # 0.18 m
    # filled at the near planes' spacing (twice it across the mean, where no plane is)
    assert gaps[inner].max() <= 2.0 * near_step + 1e-9


def test_a_flight_across_the_span_groups_its_wires() -> None:
    """random-12 (8 photos crossing the span, looking along 2 wires): the one-sided sweep
    and px measured at the plane's distance (the rays graze the planes: one px spans metres
    along them) grouped neither wire over 3 photos."""
    cam, poses, segs, truth_of, _ = random_photos(12, 1.0)
    a = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)
    photos_of: dict[int, int] = {}
    for g in a.groups:
        labels = [truth_of[(c.seq, c.wire2d_id)] for c in g]
        major = max(set(labels), key=labels.count)
        photos_of[major] = max(photos_of.get(major, 0),
                               len({c.seq for c, lab in zip(g, labels) if lab == major}))
    assert sorted(photos_of) == [0, 1] and min(photos_of.values()) >= 3, photos_of


def test_pairs_are_measured_only_where_their_photos_share_a_view() -> None:
    """random-5 (24 photos along a 277 m pass): a curve meets the curves of far photos on
    no plane; those pairs are settled by their extents, not measured (the old sweep
    measured every pair on every plane: curves^2 x 48). The groups are what measuring
    every pair gives (checked when this was written: identical on random-3 and -12)."""
    cam, poses, segs, _, _ = random_photos(5, 1.0)
    curves = sample_curves(segs, cam, AssociationConfig())
    a = associate(curves, poses, cam, None)
    assert 0 < a.pairs_measured < 0.4 * a.pairs_possible, (a.pairs_measured,
                                                           a.pairs_possible)
    half = [c for c in curves if c.seq < 12]
    b = associate(half, {s: p for s, p in poses.items() if s < 12}, cam, None)
    # twice the photos along the pass: about twice the work, not four times
    assert a.pairs_measured < 2.8 * b.pairs_measured, (a.pairs_measured, b.pairs_measured)
