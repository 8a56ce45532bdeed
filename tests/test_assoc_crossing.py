"""Association on a flight across the span, where ghost planes always exist.

Cameras at one height across the line look along the wires; on a plane at offset y a
curve's cast is its wire scaled about its camera by (y - y_cam) / (y_wire - y_cam), so two
different wires seen from two photos coincide on some plane, always, and with evenly
spaced cameras and conductors a ghost holds three consecutive photos exactly. The
cheapest-pair-first grouping joined a ghost pair first on every crossing tuning seed
(session 9: seeds 12, 13, 19); the support-first grouping takes the plane most photos
agree on. The curves here are the true wires projected into the true cameras (no
rendering: fast), with 0.3 px noise."""

from __future__ import annotations

import numpy as np
from curve_helpers import photo_curves

from process.associate import AssociationConfig, associate, sample_curves
from process.camera_model import CameraModel, Pose

# 3 conductors 4 m apart at one height, running east; none at the cameras' mean offset
# (0), where the sweep has no plane (the nearest at +-0.18 m, 3-12 px off from 6 m)
WIRE_Y_M = (-3.0, 1.0, 5.0)
CAMERA_Y_M = np.arange(-18.0, 18.01, 6.0)  # 7 photos across the span, every 6 m


def _crossing_flight(noise_px: float = 0.3, seed: int = 0, seen_x_m=None):
    """``seen_x_m``: per photo, the stretch (x from, x to) of the wires it shows (all by
    default), as a pylon or the frame's edge cuts them."""
    cam = CameraModel.simple(1600, 1200, 1300.0)
    x = np.arange(5.0, 160.0, 0.25)
    sag = 3.0 * (1.0 - ((x - 80.0) / 80.0) ** 2)  # 160 m span, 3 m sag
    wires = [np.column_stack([x, np.full_like(x, y), 25.0 - sag]) for y in WIRE_Y_M]
    pitch = np.radians(6.0)  # looking east, a little up at the wires
    fwd = np.array([np.cos(pitch), 0.0, np.sin(pitch)])
    right = np.array([0.0, -1.0, 0.0])
    R = np.column_stack([right, np.cross(fwd, right), fwd])  # camera x, y (down), z
    rng = np.random.default_rng(seed)
    poses, segs, truth_of = {}, {}, {}
    for seq, y in enumerate(CAMERA_Y_M):
        pose = Pose(R, np.array([-15.0, y, 18.0]))
        poses[seq] = pose
        lo, hi = seen_x_m[seq] if seen_x_m is not None else (-np.inf, np.inf)
        segs[seq], shows = photo_curves(cam, pose, wires, rng, noise_px,
                                        lambda pts, lo=lo, hi=hi: (pts[:, 0] >= lo) & (pts[:, 0] <= hi))
        truth_of.update({(seq, i): wi for i, wi in shows.items()})
    return cam, poses, segs, truth_of


def test_a_crossing_flight_with_exact_ghosts_groups_each_wire_alone() -> None:
    cam, poses, segs, truth_of = _crossing_flight()
    assert all(len(s.wires) == 3 for s in segs.values())  # every photo sees every wire
    a = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)
    labels = [{truth_of[(c.seq, c.wire2d_id)] for c in g} for g in a.groups]
    assert all(len(lab) == 1 for lab in labels), labels  # no group mixes two wires
    photos = {}
    for g, lab in zip(a.groups, labels):
        wi = next(iter(lab))
        photos[wi] = max(photos.get(wi, 0), len({c.seq for c in g}))
    # each wire in one group of (nearly) every photo
    assert sorted(photos) == [0, 1, 2] and min(photos.values()) >= len(CAMERA_Y_M) - 1, photos


def test_a_candidate_seen_by_one_curve_of_a_pair_is_judged_on_it_either_way() -> None:
    """Photos that show different stretches of the wires: the first two photos a near
    and a far stretch that overlap, the others only the far end (a candidate overlapping
    only one curve of a hypothesis). It was once judged only when that curve came first
    in the pair, so the groups changed with the curves' order. Two such layouts: the
    groups are the same in both orders. (Ties between hypotheses broke by order on other
    layouts: the next test.)"""
    layouts = [{0: (5, 80), 1: (60, 160), **{k: (110, 160) for k in range(2, 7)}},
               {0: (5, 60), 1: (40, 160), 2: (100, 160), 3: (110, 160), 4: (100, 160),
                5: (5, 60), 6: (120, 160)}]
    for seen in layouts:
        cam, poses, segs, _ = _crossing_flight(seen_x_m=seen)
        curves = sample_curves(segs, cam, AssociationConfig())

        def groups(cs, poses=poses, cam=cam) -> set:
            a = associate(cs, poses, cam, None)
            return {frozenset((c.seq, c.wire2d_id) for c in g) for g in a.groups}

        assert groups(curves) == groups(curves[::-1]), seen


def test_the_groups_do_not_depend_on_the_curves_order() -> None:
    """Two layouts of partial views whose groups changed with the curves' order (session
    10, /tmp/lead10/order.py: ties between hypotheses broke by index, and a pair's
    refined cost differed in its last bits with its curves swapped, 374 pairs on the
    second layout): the same groups and the same plane offsets, bit for bit, in the
    given order, reversed and shuffled."""
    layouts = [{0: (5, 90), 1: (70, 160), 2: (100, 160), 3: (100, 160), 4: (5, 160),
                5: (100, 160), 6: (5, 90)},
               {k: ((5, 70) if k < 2 else (60, 160) if k < 4 else (100, 160))
                for k in range(7)}]
    rng = np.random.default_rng(3)
    for seen in layouts:
        cam, poses, segs, _ = _crossing_flight(seen_x_m=seen)
        curves = sample_curves(segs, cam, AssociationConfig())

        def groups(cs, poses=poses, cam=cam) -> tuple:
            a = associate(cs, poses, cam, None)
            return ({frozenset((c.seq, c.wire2d_id) for c in g) for g in a.groups},
                    sorted(a.offsets))

        given = groups(curves)
        assert groups(curves[::-1]) == given, seen
        assert groups([curves[i] for i in rng.permutation(len(curves))]) == given, seen


def test_a_wires_pieces_come_back_in_the_order_they_run_whatever_their_order() -> None:
    """A curve cut at gaps (``_pieces``) gives pieces of one photo and wire id; the
    canonical order puts them as they run along the wire (the order sample_curves gives),
    however they are listed."""
    from process.associate import canonical_order
    from process.problem import Curve

    def curve(seq, wid, x0, x1):
        x = np.linspace(x0, x1, 20)
        px = np.column_stack([x, 300.0 - 0.2 * x])  # runs right and up
        return Curve(seq, wid, px, np.column_stack([px, np.ones(len(px))]))

    natural = [curve(0, 1, 10, 90), curve(0, 1, 150, 300), curve(0, 1, 340, 500),
               curve(0, 2, 5, 400), curve(1, 1, 500, 340), curve(1, 1, 300, 150)]
    rng = np.random.default_rng(0)
    for _ in range(5):
        perm = rng.permutation(len(natural))
        shuffled = [natural[i] for i in perm]
        assert [perm[i] for i in canonical_order(shuffled)] == list(range(len(natural)))
