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


def _ground_points(seed: int = 0, noise_px: float = 0.3):
    """drone-3wire's true cameras and 3000 points on the ground and on things above it,
    observed with ``noise_px`` of noise where a camera sees them: a Problem with points."""
    from mavlink_helpers import scene_trajectory

    from process.build_problem import point_observations
    from process.problem import Problem
    from sim.world_flight import camera_model

    scene, _, traj, _ = scene_trajectory("drone-3wire")
    cam = camera_model(scene)
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-40, 60, 3000), rng.uniform(-20, 20, 3000),
                           rng.uniform(0, 12, 3000)])
    poses = [traj.camera_pose(t) for t in traj.photo_times_s]
    obs = []
    for seq, pose in enumerate(poses):
        uv, front = cam.project(pose, pts)
        ok = front & cam.in_image(np.nan_to_num(uv, nan=-1e9))
        for i in np.flatnonzero(ok):
            obs.append((int(i), seq, uv[i] + rng.normal(0, noise_px, 2)))
    seqs = list(range(len(poses)))
    points = point_observations(cam, seqs, pts, obs, max_points=10_000)
    return Problem(cam, seqs, poses, [], 0, 0.0, np.zeros(0), points)


def _energy_points_free(p, state, sigma_px: float) -> float:
    """The points' squared reprojection error (in sigmas) with every point moved to its
    own best place for these cameras (Gauss-Newton per point from the re-triangulation)."""
    from process.point_marginal import point_jacobians
    from process.problem import retriangulate

    X = retriangulate(p, state)
    for _ in range(4):
        r, _, J_X = point_jacobians(p, state, sigma_px, None, X)
        S = np.zeros((p.points.n_points, 3, 3))
        g = np.zeros((p.points.n_points, 3))
        np.add.at(S, p.points.point, np.einsum("mki,mkj->mij", J_X, J_X))
        np.add.at(g, p.points.point, np.einsum("mki,mk->mi", J_X, r))
        X = X - np.linalg.solve(S + 1e-12 * np.eye(3), g[:, :, None])[:, :, 0]
    r, _, _ = point_jacobians(p, state, sigma_px, None, X)
    return float(np.sum(r ** 2))


def test_marginalised_points_match_their_reprojection_error() -> None:
    """The points' hold on the cameras as a quadratic form in the camera increments must
    give the same change of their reprojection error as moving the cameras and placing
    every point anew (at the moves the wires make: millidegrees, millimetres)."""
    from process.point_marginal import marginal_rows
    from process.problem import apply_increments, initial_state

    p = _ground_points()
    sigma = 0.3
    U = marginal_rows(p, initial_state(p), sigma, robust_scale=None)
    base = _energy_points_free(p, initial_state(p), sigma)
    quad0 = float(np.sum(U[:, -1] ** 2))
    rng = np.random.default_rng(3)
    for size in (1e-4, 5e-4):
        inc = np.column_stack([rng.normal(0, size, (p.n_cams, 3)),
                               rng.normal(0, 10 * size, (p.n_cams, 3))])  # rad, m
        moved = apply_increments(p, inc[:, :3], inc[:, 3:], 0.0, np.zeros(0))
        exact = _energy_points_free(p, moved, sigma) - base
        quad = float(np.sum((U @ np.append(inc.ravel(), 1.0)) ** 2)) - quad0
        # the moves raise the error by hundreds to thousands of sigma^2 (not noise)
        assert exact > 100, exact
        assert abs(quad - exact) < 0.01 * exact, (size, quad, exact)  # measured 0.002-0.06 %


def test_a_runaway_catenary_does_not_stop_the_solve() -> None:
    """A straight track runs its catenary's a to infinity, a kinked one to 0 (corridor-30's
    span job of 14 photos: a = 0 and a = inf after the planes stage, and the next stage
    began on non-finite residuals: 'Residuals are not finite in the initial point'). A
    warm start with such catenaries must still solve, its a held to [1 m, 1e9 m]."""
    from dataclasses import replace

    from process.catenary import Catenary
    from process.fast_solver import LOG_A_MAX, LOG_A_MIN, _solve

    cam, poses, segs, _, _ = photos("drone-3wire", noise_px=0.25)
    assoc = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)
    problem = build_problem(cam, poses, assoc, {}, None)
    cfg = FastConfig(refine_cameras=False)
    first = solve_fast(problem, cfg)
    cats = list(first.catenaries)
    cats[0] = Catenary(float("inf"), cats[0].s0_m, cats[0].z0_m)
    cats[-1] = Catenary(0.0, cats[-1].s0_m, cats[-1].z0_m)
    sol = _solve(problem, cfg, None, replace(first, catenaries=cats), ("soft_l1", 3.0))
    assert all(np.isfinite([c.a_m, c.s0_m, c.z0_m]).all() for c in sol.catenaries)
    assert all(np.exp(LOG_A_MIN) <= c.a_m <= np.exp(LOG_A_MAX) for c in sol.catenaries)
    assert np.isfinite(sol.wire_residuals_px).all()


def test_analytic_jacobian_matches_finite_differences() -> None:
    """The wire rows' and prior rows' Jacobian (process/wire_residuals.py) against central
    differences, column by column, on drone-3wire with the cameras moved off their start
    (rotations 10 mrad: the left Jacobian of SO(3) matters there) and the planes and
    catenaries off their fit, under both losses the solver uses."""
    from dataclasses import replace

    from scipy.optimize._numdiff import approx_derivative
    from scipy.spatial.transform import Rotation

    from process.camera_model import Pose
    from process.fast_solver import LOG_A_MAX, LOG_A_MIN, _Layout
    from process.wire_residuals import WireRows, prior_jacobian, robust

    cam, poses, segs, _, _ = photos("drone-3wire", noise_px=0.25)
    assoc = associate(sample_curves(segs, cam, AssociationConfig()), poses, cam, None)
    problem = build_problem(cam, poses, assoc, {}, None)
    fit = solve_fast(problem, FastConfig(refine_cameras=False))
    lay = _Layout(problem, True)
    rows = WireRows(problem, lay, (LOG_A_MIN, LOG_A_MAX))
    rng = np.random.default_rng(0)
    x = np.zeros(lay.n)
    x[:6 * lay.C] = rng.normal(0, 1e-2, 6 * lay.C)
    x[lay.phi] = fit.state.phi - problem.phi0 + 1e-4
    x[lay.off:lay.cat] = fit.state.offsets - problem.offsets0 + 0.02
    for i, c in enumerate(fit.catenaries):
        x[lay.cat + 3 * i: lay.cat + 3 * i + 3] = c.s0_m + 0.5, c.z0_m + 0.05, np.log(c.a_m)
    for kind in ("soft_l1", "cauchy"):
        J = rows.jacobian(x, lambda r, kind=kind: robust(r, 1.5, kind)[1]).toarray()
        Jn = approx_derivative(lambda v, kind=kind: robust(rows.residuals_px(v), 1.5, kind)[0],
                               x, method="3-point", abs_step=1e-6)
        col_err = np.abs(J - Jn).max(axis=0) / (np.abs(Jn).max(axis=0) + 1e-9)
        assert np.abs(Jn).max(axis=0).min() > 0  # every unknown moves some residual
        # measured: <= 2e-6 (rounding and truncation of the differences); without the
        # left Jacobian the rotation columns are 4e-2 off
        assert col_err.max() < 1e-4, (kind, int(np.argmax(col_err)), col_err.max())

    # the prior rows: shift and rotation vector off a prior, in its sigmas
    priors = [Pose(Rotation.from_rotvec(rng.normal(0, 0.02, 3)).as_matrix() @ q.R_enu_camera,
                   q.position_enu_m + rng.normal(0, 0.1, 3)) for q in problem.poses0]
    sm, sr = np.array([[0.05, 0.05, 0.1]] * lay.C), np.full((lay.C, 1), 0.01)

    def prior_rows(v: np.ndarray) -> np.ndarray:
        p2 = replace(problem, priors=priors)
        state = lay.unpack(p2, v)[0]
        dc = (state.c - [q.position_enu_m for q in priors]) / sm
        rv = Rotation.from_matrix(state.R @ np.transpose(
            [q.R_enu_camera for q in priors], (0, 2, 1))).as_rotvec() / sr
        return np.column_stack([dc, rv]).ravel()

    state = lay.unpack(problem, x)[0]
    rv = Rotation.from_matrix(state.R @ np.transpose(
        [q.R_enu_camera for q in priors], (0, 2, 1))).as_rotvec()
    Jp = prior_jacobian(x[:6 * lay.C].reshape(-1, 6)[:, :3], rv, list(range(lay.C)), sm, sr,
                        lay).toarray()
    Jpn = approx_derivative(prior_rows, x, method="3-point", abs_step=1e-7)
    assert np.abs(Jp - Jpn).max() < 1e-4 * np.abs(Jpn).max()
