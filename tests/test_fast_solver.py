"""The default solver on true wires seen by true cameras, with the clutter a segmentation
leaves: it must find the true planes (a wire parallel to the flight path has a weakly
determined depth, so a biased loss or a step that stops short shows at once)."""

from __future__ import annotations

import numpy as np
from test_associate import photos

from process.associate import AssociationConfig, associate, sample_curves
from process.build_problem import build_problem
from process.fast_solver import FastConfig, solve_fast


def _with_stray_runs(segs, share: float, seed: int = 1) -> None:
    """``share`` of each curve's points, in runs of 6, pushed 2.5-5 px off the wire
    (measured on drone-3wire's segmentation: 2-4 % of the points, 2-5 px off)."""
    rng = np.random.default_rng(seed)
    for wires in segs.values():
        for w in wires.wires:
            n = len(w.points_px)
            for start in rng.choice(n - 6, int(share * n / 6), replace=False):
                off = rng.choice([-1, 1]) * rng.uniform(2.5, 5.0)
                w.points_px[start:start + 6] += off * w.normals[start:start + 6]


def test_true_planes_from_true_cameras_despite_stray_points() -> None:
    cam, poses, segs, truth_of, world = photos("drone-3wire", noise_px=0.25)
    _with_stray_runs(segs, 0.04)
    assoc = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)
    problem = build_problem(cam, poses, assoc, {}, None)
    sol = solve_fast(problem, FastConfig(refine_cameras=False))
    n = sol.state.normal
    true_normal = np.array([0.0, 1.0, 0.0])  # the scene's line runs east
    assert np.degrees(np.arccos(min(1.0, abs(n @ true_normal)))) < 0.03
    errors = []
    for track in problem.tracks:
        wire = world.wires[truth_of[(track.curves[0].seq, track.curves[0].wire2d_id)]]
        errors.append(sol.state.offsets[track.plane] - float(np.median(wire.points_enu_m @ n)))
    # at ~30 m the noise alone leaves each plane within about 2.5 cm, with no common bias;
    # under a soft L1 of 3 px the stray runs pushed all three planes 3-6 cm the same way
    assert abs(np.mean(errors)) < 0.015, errors
    assert np.max(np.abs(errors)) < 0.035, errors
