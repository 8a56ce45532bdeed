"""The default solver: one sparse, robust least-squares problem (scipy ``least_squares``).

Unknowns: the camera increments (rotation vector and shift), the azimuth of
the planes' common normal, one offset per plane, and one catenary
``(s0, z0, log a)`` per wire. Residuals, each divided by its own sigma so
that no weight is set by hand (the paper's lambda, its open problem, becomes
the ratio of the sigmas):

- every sampled wire point, cast on its wire's plane, to the wire's catenary,
  measured across the curve and expressed in pixels of its photo
  (``sigma_wire_px``);
- every SfM observation against its point re-triangulated from the current
  cameras, as in the paper's eps_P (``sigma_point_px``, by default the SfM's
  own mean reprojection error); by default (``points = "marginal"``) as the
  quadratic form those residuals make in the camera increments once the points
  are marginalised out (:mod:`process.point_marginal`): a handful of rows with a
  constant Jacobian, so that the cost of refining the cameras no longer grows
  with the points; the other rows (each one camera and the shared unknowns) have
  an analytic Jacobian (:mod:`process.wire_residuals`);
- every camera against its pose prior from the log (the prior's sigmas).

Robustness is set per kind of residual: the priors are Gaussian (no loss);
SfM points get a soft L1 beyond 3 sigmas; the wire points are solved twice on
the fixed cameras, first under a soft L1 of 3 px (a rough start copes with
it), then, where that pass leaves a spread of at most 3 px, under a Cauchy
loss of that spread (at least ``sigma_wire_px``; a wider spread is the
cameras' own error, as on pose priors alone). The second pass matters: 2-5 % of a segmented
curve lies 2-5 px off the wire (where it crosses a pole or a tree), and a
soft L1 still lets those points pull; with the depth of a wire that runs
parallel to the flight path this weakly determined, they had turned the planes
by 0.12 deg (0.1 m at the span's ends) even with the true cameras.

The planes stage has a handful of unknowns and is solved with an exact
trust-region step: the wire's depth, its azimuth and its catenary are strongly
coupled, and the iterative (lsmr) step crept towards the minimum in hundreds
of evaluations and stopped short of it.

The wire residual is the paper's consistency requirement with the catenary as
the common curve, so a solution that fits it makes the photos' projections
coincide: eps_W is computed afterwards by :mod:`process.problem` for both
solvers alike.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import csr_matrix, lil_matrix, vstack
from scipy.spatial.transform import Rotation

from .catenary import Catenary
from .point_marginal import marginal_rows
from .problem import (
    Problem,
    State,
    apply_increments,
    cast,
    initial_state,
    reprojection_px,
    retriangulate,
)
from .wire_fit import parabola_catenary
from .wire_residuals import Layout, WireRows, prior_jacobian, robust

GAUGE_RAD = 1e-5  # sigma of the mean rotation increment of the cameras


@dataclass(frozen=True)
class FastConfig:
    sigma_wire_px: float = 1.0
    sigma_point_px: float | None = None  # None: the SfM's mean reprojection error
    start_scale_px: float = 3.0  # soft L1 scale of the wire residuals in the first pass
    point_scale: float = 3.0  # soft L1 scale of the point residuals (in their sigmas)
    max_nfev: int = 60
    refine_cameras: bool = True
    # "marginal": the SfM points' hold on the cameras linearised once with the points
    # marginalised out (process.point_marginal: a camera refinement costs what its wire
    # residuals cost); "explicit": every point re-triangulated at every evaluation (the
    # paper's eps_P; cost grows with points x cameras)
    points: str = "marginal"
    # after the camera refinement, the refined cameras brought onto the priors again by
    # the similarity process/sfm.py fits (centres and gravity, each by its sigma): the
    # refinement holds the mean rotation where the SfM alignment put it (GAUGE_RAD), and
    # that alignment saw the SfM's centres, not the refined ones (random-46, hand-held,
    # RTK: SfM centres 0.79 m rms off the true ones after the best similarity, refined
    # 0.031 m; the centres' 2.6 m of height then hold the roll about the path)
    # (not after ground control points: they, not the priors, place the model)
    # Off by default: on the tuning seeds it helped two (random-46 0.658 -> 0.544 m,
    # random-38 0.481 -> 0.442) and hurt one (random-24 0.270 -> 0.287), on the fresh seeds
    # it hurt both measured (1007 0.468 -> 0.474, 1008 0.483 -> 0.486), and it took the
    # suite's seed-24 check (tests/test_sim_random.py) from rel 0.150 to 0.174 m. On when a
    # family-wide measurement shows it helps.
    realign: bool = False


def _robust(r: np.ndarray, scale: float, kind: str) -> np.ndarray:
    """Residuals rescaled so that their squares are the robust loss ``rho``
    (:func:`process.wire_residuals.robust`)."""
    return robust(r, scale, kind)[0]


def _spread_px(r: np.ndarray, floor: float) -> float:
    """The robust spread (1.4826 MAD) of residuals, at least ``floor``."""
    r = r[np.isfinite(r) & (r != 0.0)]
    return max(floor, 1.4826 * float(np.median(np.abs(r)))) if len(r) else floor


@dataclass
class Solution:
    state: State
    catenaries: list[Catenary]  # per track, in its plane's (s, z)
    evaluations: int
    seconds: float
    optimizer: str
    lambda_: float | None
    message: str = ""
    # per wire sample, across its catenary (px), before any loss
    wire_residuals_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    # the robust loss (kind, scale px) the wire residuals were last solved under
    wire_loss: tuple[str, float] = ("soft_l1", 3.0)


def initial_catenary(p: Problem, state: State, track_index: int) -> Catenary:
    """A parabola through the track's points on its plane, as a catenary."""
    track = p.tracks[track_index]
    idx = p.cam_index
    sz = np.vstack([cast(state, idx[c.seq], c.rays, track.plane)[0] for c in track.curves])
    return parabola_catenary(sz[:, 0], sz[:, 1])


# the catenary parameter a (m) is solved as log a, held to [1 m, 1e9 m]: past 1e9 m a wire
# is straight (its sag over the longest span the scene family draws, 450 m, is
# s^2 / 8a = 2.5e-5 m), below 1 m it is no wire (the family's tightest, 12 m of sag over
# 60 m, has a = 37 m). Unbounded, a track of a 14-photo span job of corridor-30 ran a to 0
# and another to inf (exp overflow), and the next step started from non-finite residuals
# and crashed (2026-12-16)
LOG_A_MIN, LOG_A_MAX = 0.0, float(np.log(1e9))


class _Layout(Layout):
    """Where each unknown sits in the parameter vector (cameras first)."""

    def __init__(self, p: Problem, refine_cameras: bool) -> None:
        super().__init__(**vars(Layout.of(p, refine_cameras)))
        self.cam = 0

    def unpack(self, p: Problem, x: np.ndarray) -> tuple[State, list[Catenary]]:
        if self.C:
            inc = x[:6 * self.C].reshape(-1, 6)
            dw, dc = inc[:, :3], inc[:, 3:]
        else:
            dw = dc = np.zeros((p.n_cams, 3))
        state = apply_increments(p, dw, dc, p.phi0 + x[self.phi],
                                 p.offsets0 + x[self.off:self.cat])
        cats = [Catenary(float(np.exp(np.clip(x[self.cat + 3 * i + 2], LOG_A_MIN, LOG_A_MAX))),
                         float(x[self.cat + 3 * i]),
                         float(x[self.cat + 3 * i + 1])) for i in range(len(p.tracks))]
        return state, cats


def solve_fast(p: Problem, cfg: FastConfig = FastConfig(), eps_s: float | None = None
               ) -> Solution:
    """Planes and catenaries on the fixed cameras first (well posed, fast), then
    everything together from there."""
    start = time.monotonic()
    planes = replace(cfg, refine_cameras=False)
    first_loss = ("soft_l1", cfg.start_scale_px)
    first = _solve(p, planes, eps_s, None, first_loss)
    scale = _spread_px(first.wire_residuals_px, cfg.sigma_wire_px)
    # a Cauchy loss only where the photos agree closely: a wider spread is the cameras'
    # own error (pose priors alone), and there it kept a few photos and dropped the rest
    loss = ("cauchy", scale) if scale <= cfg.start_scale_px else first_loss
    steps = [first] if loss is first_loss else [first, _solve(p, planes, eps_s, first, loss)]
    if cfg.refine_cameras:
        steps.append(_solve(p, cfg, eps_s, steps[-1], loss))
        if cfg.realign:
            moved = realigned(p, steps[-1].state)
            if moved is not None:  # the planes and catenaries again, on the moved cameras
                again = _solve(moved, planes, eps_s, steps[-1], loss)
                steps.append(again)
    last = steps[-1]
    last.evaluations = sum(s.evaluations for s in steps)
    last.seconds = time.monotonic() - start
    last.wire_loss = loss
    return last


def realigned(p: Problem, state: State, min_rotation_rad: float = 1e-6) -> Problem | None:
    """``p`` with its starting cameras the refined ones moved by the similarity that takes
    them onto the priors (centres weighted by their sigmas, gravity by the attitude
    sigmas: process.sfm.fit_similarity); None where no 3 cameras have priors or the move
    is below ``min_rotation_rad`` and a thousandth of the smallest position sigma."""
    from .sfm import fit_similarity

    with_prior = [i for i in range(p.n_cams) if i < len(p.priors) and p.priors[i] is not None]
    if len(with_prior) < 3:
        return None
    down = np.array([0.0, 0.0, -1.0])
    sim = fit_similarity(
        state.c[with_prior], np.array([p.priors[i].position_enu_m for i in with_prior]),
        np.array([np.mean(p.prior_sigma_m[i]) for i in with_prior]),
        [state.R[i] @ (p.priors[i].R_enu_camera.T @ down) for i in with_prior],
        np.array([p.prior_sigma_rad[i] for i in with_prior]))
    shift = np.linalg.norm(sim.point(state.c) - state.c, axis=1).max()
    angle = Rotation.from_matrix(sim.R).magnitude()
    if angle < min_rotation_rad and shift < 1e-3 * min(np.min(s) for s in p.prior_sigma_m
                                                       if s is not None):
        return None
    from .camera_model import Pose

    poses = [Pose(sim.R @ state.R[i], sim.point(state.c[i])) for i in range(p.n_cams)]
    return replace(p, poses0=poses, phi0=float(state.phi), offsets0=np.asarray(
        state.offsets, float))


def _solve(p: Problem, cfg: FastConfig, eps_s: float | None, warm: Solution | None,
           wire_loss: tuple[str, float], hold_phi: bool = False) -> Solution:
    """One stage; ``hold_phi`` (planes stage only): the azimuth held at ``p.phi0``."""
    start = time.monotonic()
    lay = _Layout(p, cfg.refine_cameras)
    state0 = apply_increments(p, np.zeros((p.n_cams, 3)), np.zeros((p.n_cams, 3)), p.phi0,
                              p.offsets0)
    x0 = np.zeros(lay.n)
    for i in range(len(p.tracks)):
        cat = warm.catenaries[i] if warm else initial_catenary(p, state0, i)
        x0[lay.cat + 3 * i: lay.cat + 3 * i + 3] = (cat.s0_m, cat.z0_m,
                                                    np.clip(np.log(cat.a_m), LOG_A_MIN,
                                                            LOG_A_MAX))
    if warm:
        x0[lay.phi] = 0.0 if hold_phi else warm.state.phi - p.phi0
        x0[lay.off:lay.cat] = warm.state.offsets - p.offsets0
    sigma_p = cfg.sigma_point_px or max(eps_s or 0.5, 0.2)
    use_points = p.points is not None and p.points.n_points > 0 and cfg.refine_cameras

    kind, scale = wire_loss
    rows = WireRows(p, lay, (LOG_A_MIN, LOG_A_MAX))

    with_prior = [i for i in range(p.n_cams) if i < len(p.priors) and p.priors[i] is not None]
    if with_prior:
        prior_c = np.array([p.priors[i].position_enu_m for i in with_prior])
        prior_Rt = np.array([p.priors[i].R_enu_camera.T for i in with_prior])
        prior_sm = np.array([np.broadcast_to(p.prior_sigma_m[i], 3) for i in with_prior])
        prior_sr = np.array([p.prior_sigma_rad[i] for i in with_prior])[:, None]

    def prior_terms(state: State) -> list[np.ndarray]:
        """Per camera with a prior: its shift (3) and rotation vector (3) off the prior,
        in the prior's sigmas."""
        if not lay.C or not with_prior:
            return []
        dc = (state.c[with_prior] - prior_c) / prior_sm
        rv = Rotation.from_matrix(state.R[with_prior] @ prior_Rt).as_rotvec() / prior_sr
        return [np.column_stack([dc, rv]).ravel()]

    def residuals_rest(x: np.ndarray) -> np.ndarray:
        """Wires and priors: each row depends on one camera (and the shared unknowns)."""
        wires = _robust(rows.residuals_px(x), scale, kind) / cfg.sigma_wire_px
        if not lay.C or not with_prior:
            return wires
        return np.concatenate([wires] + prior_terms(lay.unpack(p, x)[0]))

    def jacobian_rest(x: np.ndarray) -> csr_matrix:
        """The analytic Jacobian of ``residuals_rest`` (process/wire_residuals.py)."""
        J = rows.jacobian(x, lambda r: robust(r, scale, kind)[1] / cfg.sigma_wire_px)
        if not lay.C or not with_prior:
            return J.tocsr()
        state = lay.unpack(p, x)[0]
        dw = x[:6 * lay.C].reshape(-1, 6)[:, :3]
        rv = Rotation.from_matrix(state.R[with_prior] @ prior_Rt).as_rotvec()
        return vstack([J, prior_jacobian(dw, rv, with_prior, prior_sm, prior_sr, lay)],
                      format="csr")

    def residuals(x: np.ndarray) -> np.ndarray:
        state = lay.unpack(p, x)[0]
        out = [_robust(rows.residuals_px(x), scale, kind) / cfg.sigma_wire_px]
        if use_points:
            r = reprojection_px(p, state, retriangulate(p, state)).ravel() / sigma_p
            out.append(_robust(r, cfg.point_scale, "soft_l1"))
        out += prior_terms(state)
        if lay.C:
            # the global orientation was settled by the alignment to all the priors
            # (positions and gravity); here only the cameras' relative poses may change,
            # else the wires buy a fraction of a pixel with a roll of the whole survey
            out.append(np.mean(x[:6 * lay.C].reshape(-1, 6)[:, :3], axis=0) / GAUGE_RAD)
        return np.concatenate(out)

    # evaluations: residual evaluations, an analytic Jacobian counted as one, a
    # finite-difference one as the evaluations it takes
    if lay.C and use_points and cfg.points == "marginal":
        res, evaluations = _solve_marginal(lay, x0, residuals_rest, jacobian_rest,
                                           marginal_rows(p, initial_state(p), sigma_p,
                                                         cfg.point_scale), cfg.max_nfev)
    elif lay.C and use_points:  # every point re-triangulated: finite differences
        sparsity = _sparsity(p, lay, use_points)
        res = least_squares(residuals, x0, jac_sparsity=sparsity, method="trf",
                            x_scale="jac", tr_solver="lsmr", max_nfev=cfg.max_nfev)
        evaluations = int(res.nfev + res.njev * _groups(sparsity))
    elif lay.C:  # cameras on the wires and priors alone: large and sparse
        gauge = csr_matrix(_gauge_rows(lay))
        res = least_squares(residuals, x0, jac=lambda x: vstack([jacobian_rest(x), gauge],
                                                                  format="csr"),
                            method="trf", x_scale="jac", tr_solver="lsmr",
                            max_nfev=cfg.max_nfev)
        evaluations = int(res.nfev + res.njev)
    elif hold_phi:  # planes and catenaries, the azimuth held: its column left out
        free = np.arange(lay.n) != lay.phi
        lb, ub = _log_a_bounds(lay)

        def full(xf: np.ndarray) -> np.ndarray:
            x = np.zeros(lay.n)
            x[free] = xf
            return x

        res = least_squares(lambda xf: residuals(full(xf)), x0[free],
                            jac=lambda xf: jacobian_rest(full(xf)).toarray()[:, free],
                            bounds=(lb[free], ub[free]), method="trf", x_scale="jac",
                            tr_solver="exact", max_nfev=cfg.max_nfev)
        res.x = full(res.x)
        evaluations = int(res.nfev + res.njev)
    else:  # planes and catenaries only: small, strongly coupled
        # not bounded (unlike the held-azimuth stage above): with _log_a_bounds here the
        # two writers' logs of tests/test_foreign_flight.py (the same photos, gravity
        # equal up to rounding) gave wires 6.8-7.9 mm apart (1.4-2.2 mm unbounded);
        # not studied further, so every run but the span jobs' pooling keeps this stage
        res = least_squares(residuals, x0, jac=lambda x: jacobian_rest(x).toarray(),
                            method="trf", x_scale="jac", tr_solver="exact",
                            max_nfev=cfg.max_nfev)
        evaluations = int(res.nfev + res.njev)
    state, cats = lay.unpack(p, res.x)
    lam = (cfg.sigma_wire_px / sigma_p) ** 2 if use_points else None
    return Solution(state, cats, evaluations, time.monotonic() - start,
                    "scipy least_squares (trf)", lam, str(res.message),
                    rows.residuals_px(res.x), wire_loss)


def _log_a_bounds(lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the unknowns: each catenary's log a in [LOG_A_MIN,
    LOG_A_MAX], the rest free. As bounds, not only as the clip in ``unpack``: clipped, a
    straight wire's log a sat past its bound with a flat column (~1e-5 of the others),
    and scipy's ``x_scale="jac"`` (the inverse column norms) gave it a step 1e5 times
    the others': the planes stage then crept, 200 evaluations moving the azimuth of a
    9-wire span job of corridor-30 by 0.03 deg of the 0.3 deg to its minimum. Used by the
    held-azimuth stage only: the default planes stage is unbounded (see there), so it
    still creeps on straight wires."""
    lb, ub = np.full(lay.n, -np.inf), np.full(lay.n, np.inf)
    lb[lay.cat + 2::3], ub[lay.cat + 2::3] = LOG_A_MIN, LOG_A_MAX
    return lb, ub


def _gauge_rows(lay: _Layout) -> np.ndarray:
    """The Jacobian of the gauge rows (the mean rotation increment over ``GAUGE_RAD``)."""
    n_cam = 6 * lay.C
    J = np.zeros((3, lay.n))
    for k in range(3):
        J[k, k:n_cam:6] = 1.0 / (lay.C * GAUGE_RAD)
    return J


def _solve_marginal(lay: _Layout, x0: np.ndarray, residuals_rest, jacobian_rest,
                    U: np.ndarray, max_nfev: int):
    """The camera stage with the points marginalised (``U``, process/point_marginal.py):
    rows that are linear in ``x`` (the points' quadratic form, the gauge) get their
    constant Jacobian; the rest (each row one camera and the shared unknowns) their
    analytic one."""
    n_cam = 6 * lay.C
    J_lin = np.zeros((len(U) + 3, lay.n))
    J_lin[:len(U), :n_cam] = U[:, :n_cam]
    J_lin[len(U):] = _gauge_rows(lay)
    c_lin = np.concatenate([U[:, n_cam], np.zeros(3)])
    J_lin_sparse = csr_matrix(J_lin)

    def fun(x: np.ndarray) -> np.ndarray:
        return np.concatenate([residuals_rest(x), J_lin @ x + c_lin])

    def jac(x: np.ndarray) -> csr_matrix:
        return vstack([jacobian_rest(x), J_lin_sparse], format="csr")

    res = least_squares(fun, x0, jac=jac, method="trf", x_scale="jac", tr_solver="lsmr",
                        max_nfev=max_nfev)
    return res, int(res.nfev + res.njev)


def _sparsity(p: Problem, lay: _Layout, use_points: bool) -> lil_matrix:
    rows = []  # list of column lists
    idx = p.cam_index

    def cam_cols(i: int) -> list[int]:
        return list(range(lay.cam + 6 * i, lay.cam + 6 * i + 6)) if lay.C else []

    for ti, track in enumerate(p.tracks):
        shared = [lay.phi, lay.off + track.plane] + list(range(lay.cat + 3 * ti,
                                                               lay.cat + 3 * ti + 3))
        for cv in track.curves:
            cols = cam_cols(idx[cv.seq]) + shared
            rows.extend([cols] * len(cv.rays))
    if use_points:
        obs = p.points
        cams_of_point: list[set[int]] = [set() for _ in range(obs.n_points)]
        for pt, cam in zip(obs.point, obs.cam):
            cams_of_point[pt].add(int(cam))
        for pt in obs.point:
            cols = [c for cam in sorted(cams_of_point[pt]) for c in cam_cols(cam)]
            rows.extend([cols, cols])
    if lay.C:
        for i in range(p.n_cams):
            if i < len(p.priors) and p.priors[i] is not None:
                rows.extend([cam_cols(i)] * 6)
        # the gauge rows (the cameras' mean rotation)
        rows.extend([[c for i in range(p.n_cams) for c in cam_cols(i)[:3]]] * 3)
    J = lil_matrix((len(rows), lay.n), dtype=np.int8)
    for r, cols in enumerate(rows):
        J.rows[r] = sorted(cols)
        J.data[r] = [1] * len(cols)
    return J


def _groups(sparsity: lil_matrix) -> int:
    """Function evaluations per finite-difference Jacobian (scipy groups the columns)."""
    from scipy.optimize._numdiff import group_columns

    return int(group_columns(sparsity.tocsc()).max() + 1)


def on_cameras(p: Problem, state: State, phi: float | None = None) -> Problem:
    """``p`` started from ``state``: its cameras, azimuth (or ``phi``) and offsets."""
    from .camera_model import Pose

    return replace(p, poses0=[Pose(state.R[i], state.c[i]) for i in range(p.n_cams)],
                   phi0=float(state.phi if phi is None else phi),
                   offsets0=np.asarray(state.offsets, float).copy())


def solve_planes(p: Problem, sol: Solution, cfg: FastConfig = FastConfig(),
                 phi: float | None = None) -> Solution:
    """The planes and catenaries solved again on ``sol``'s cameras (kept as they are),
    under ``sol``'s final wire loss, warm from ``sol``; ``phi`` given: the azimuth held
    there (a corridor's span jobs pooling their azimuths, process/azimuth_pool.py)."""
    start = time.monotonic()
    q = on_cameras(p, sol.state, phi)
    out = _solve(q, replace(cfg, refine_cameras=False), None, sol, sol.wire_loss,
                 hold_phi=phi is not None)
    out.evaluations += sol.evaluations
    out.seconds = sol.seconds + time.monotonic() - start
    out.lambda_ = sol.lambda_
    return out
