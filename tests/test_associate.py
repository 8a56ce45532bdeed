"""Association across photos, on the true wires of a scene projected into its true cameras
(no rendering: fast), with the noise and the clutter a segmentation leaves."""

from __future__ import annotations

import numpy as np
import pytest
from mavlink_helpers import scene_trajectory

from process.associate import AssociationConfig, associate, sample_curves
from process.build_problem import plane_assignment
from process.wires2d import Wire2D, Wires2D, normals_of
from sim.world_flight import camera_model


def photos(name: str, noise_px: float, seed: int = 0):
    scene, world, traj, _ = scene_trajectory(name)
    cam = camera_model(scene)
    rng = np.random.default_rng(seed)
    poses, segs, truth_of = {}, {}, {}
    for seq, t in enumerate(traj.photo_times_s):
        pose = traj.camera_pose(t)
        poses[seq] = pose
        wires = []
        for wi, wire in enumerate(world.wires):
            uv, front = cam.project(pose, wire.points_enu_m)
            ok = front & cam.in_image(np.nan_to_num(uv, nan=-1e9))
            if ok.sum() < 50:
                continue
            pts = uv[ok] + rng.normal(0, noise_px, (ok.sum(), 2))
            wires.append(Wire2D(len(wires), pts, normals_of(pts), 0.5, 2.0))
            truth_of[(seq, wires[-1].id)] = wi
        segs[seq] = Wires2D(cam.width, cam.height, wires, len(wires))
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
