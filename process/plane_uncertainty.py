"""How well the wires' planes are placed: the 1-sigma of their common azimuth and of each
plane's offset, and what follows across the line at a wire (a surveyor's across-line
error). The catenary's own uncertainty (process/plausibility.py) is within the plane
only; on a corridor the larger error is the plane's turn about the vertical (session 10:
span jobs 9.85-10.10 deg against 10.0, 5-14 cm across the line at a span's ends).

Three estimates of the azimuth's sigma, the largest reported (with the step the solve
still had to its minimum added in quadrature):

- ``covariance``: the planes stage's Jacobian at the solution (the cameras held where
  the solver left them, the catenaries marginalised), its residual variance, under the
  loss it was solved with. It counts every wire sample as independent, and the samples
  of one curve are not (its pixels come from one ridge), so it is a lower bound;
- ``jackknife``: the azimuth solved again with each wire left out in turn (planes stage,
  cameras held); its spread says how far the wires themselves disagree, whatever the
  reason (a camera's error seen by one wire, a wire that hangs off its plane). It needs
  3 wires (2 left after one is out, else one wire's azimuth, which is its own).

- ``cameras``: the same Jacobian with the cameras free as the camera stage holds them
  (priors, SfM points marginalised, the gauge row): a camera error common to the wires.

None holds the model's common error (the gauge: GNSS, the SfM alignment onto the priors);
that moves all wires alike and is in ``georeferencing``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fast_solver import (
    LOG_A_MAX,
    LOG_A_MIN,
    FastConfig,
    Solution,
    _Layout,
    on_cameras,
)
from .problem import Problem
from .wire_residuals import WireRows, robust

MIN_JACKKNIFE_WIRES = 3
DEFAULT = FastConfig()


@dataclass
class PlaneSigma:
    """1-sigma of the planes: their common azimuth (rad) and each plane's offset (m)."""

    # the larger of the two estimates below, and the step still to the minimum: the
    # root of the sum of their squares
    azimuth_rad: float
    azimuth_covariance_rad: float
    azimuth_jackknife_rad: float | None  # None: fewer than MIN_JACKKNIFE_WIRES wires
    # the azimuth's Gauss-Newton step from the solution to the linearised minimum: the
    # planes stage stops at its evaluation cap, and on a span job of corridor-30 that was
    # 0.30 deg short of its minimum (a straight wire's log a creeping along a flat valley)
    azimuth_step_rad: float
    cov: np.ndarray  # (1 + planes)^2 covariance of (phi, offsets), the planes stage's
    wires: int
    azimuth_cameras_rad: float | None = None  # with the cameras free (``with_cameras``)

    def across_m(self, plane: int, normal: np.ndarray, point_enu_m: np.ndarray) -> float:
        """1-sigma across the plane (horizontal, along its normal) at a point of it.

        A turn dphi of the normal moves a point P of the plane by ``-(a . P) dphi``
        across (``a`` the plane's horizontal direction, ``s = a . P``), an offset change
        by ``do``: var(s) = s^2 C_pp - 2 s C_po + C_oo, least at the pivot s* = C_po /
        C_pp, where it is the offset's own sigma, C_oo - C_po^2 / C_pp. About that pivot
        the turn is taken at ``azimuth_rad`` (the jackknife's where it is the larger):
        var(s) = var(s*) + (s - s*)^2 azimuth_rad^2. ``point_enu_m`` None: at the enu
        origin (the sigma of the contract's ``plane.offset_m``)."""
        c_pp, c_po, c_oo = (self.cov[0, 0], self.cov[0, 1 + plane],
                            self.cov[1 + plane, 1 + plane])
        along = np.array([-normal[1], normal[0], 0.0])
        s = 0.0 if point_enu_m is None else float(along @ np.asarray(point_enu_m, float))
        if c_pp <= 0:
            return float(np.sqrt(max(c_oo, 0.0)))
        pivot = c_po / c_pp
        var_pivot = max(c_oo - c_po ** 2 / c_pp, 0.0)
        return float(np.sqrt(var_pivot + (s - pivot) ** 2 * self.azimuth_rad ** 2))


def _free_columns(J: np.ndarray) -> np.ndarray:
    """The columns the data determine (a catenary held at its bound of ``log a``, a
    straight wire, has a zero column)."""
    norm = np.linalg.norm(J, axis=0)
    return norm > 1e-12 * max(norm.max(), 1e-300)


@dataclass
class _Linear:
    """The planes stage linearised at the solution (cameras held): its weighted rows'
    Jacobian over the determined unknowns, their residuals, each row's track, where
    phi and the offsets sit among the columns, each track's plane and catenary columns."""

    J: np.ndarray
    r: np.ndarray
    track: np.ndarray
    planes: list[int]  # column of phi, then of each plane's offset
    cat_cols: list[list[int]]  # per track, its catenary's determined columns
    plane_of: list[int]


def _at_solution(p: Problem, sol: Solution, cameras_free: bool):
    """The planes problem on ``sol``'s cameras, its unknowns at ``sol`` (increments 0,
    each catenary's s0, z0, log a), its wire rows and their residuals (px, finite mask)."""
    q = on_cameras(p, sol.state)
    lay = _Layout(q, cameras_free)
    x = np.zeros(lay.n)
    for i, cat in enumerate(sol.catenaries):
        x[lay.cat + 3 * i: lay.cat + 3 * i + 3] = (cat.s0_m, cat.z0_m,
                                                   np.clip(np.log(cat.a_m), LOG_A_MIN,
                                                           LOG_A_MAX))
    rows = WireRows(q, lay, (LOG_A_MIN, LOG_A_MAX))
    r_px = rows.residuals_px(x)
    return q, lay, x, rows, r_px, np.isfinite(r_px)


def covariance(p: Problem, sol: Solution, cfg: FastConfig = DEFAULT
               ) -> tuple[np.ndarray, _Linear] | None:
    """The (phi, offsets) covariance of the planes stage at ``sol`` (cameras held), and
    the linear system it came from; None where it is not determined."""
    q, lay, x, rows, r_px, ok = _at_solution(p, sol, False)
    kind, scale = sol.wire_loss
    r = robust(np.where(ok, r_px, 0.0), scale, kind)[0] / cfg.sigma_wire_px
    J = rows.jacobian(x, lambda v: robust(v, scale, kind)[1] / cfg.sigma_wire_px).toarray()
    J = J[ok]
    r = r[ok]
    track = rows.track[ok]
    free = _free_columns(J)
    for i in range(len(sol.catenaries)):  # a wire straight to the bound on log a: its
        # a is not determined (a column of ~1e-5 of the others), held there
        la = x[lay.cat + 3 * i + 2]
        if la <= LOG_A_MIN + 1e-9 or la >= LOG_A_MAX - 1e-9:
            free[lay.cat + 3 * i + 2] = False
    planes = np.arange(lay.phi, lay.cat)  # phi, then the offsets
    # a plane whose wire's rows all lie past the loss's clip (a ray almost parallel to
    # it: a 750-row track of corridor-30's span job 1) has no column: its offset is not
    # determined (NaN below), the azimuth still is by the others
    if not free[lay.phi]:
        return None
    Jf = J[:, free]
    m, n = Jf.shape
    if m <= n:
        return None
    s2 = float(r @ r) / (m - n)
    # scaled columns: the catenaries' s0 (m) and log a differ by orders of magnitude
    scale_c = np.linalg.norm(Jf, axis=0)
    A = (Jf / scale_c).T @ (Jf / scale_c)
    full = s2 * _inverse(A) / np.outer(scale_c, scale_c)
    col = {int(k): i for i, k in enumerate(np.flatnonzero(free))}
    pos = [col.get(int(k), -1) for k in planes]
    cats = [[col[k] for k in range(lay.cat + 3 * i, lay.cat + 3 * i + 3) if k in col]
            for i in range(len(p.tracks))]
    cov = np.full((len(pos), len(pos)), np.nan)
    known = [i for i, c in enumerate(pos) if c >= 0]
    cov[np.ix_(known, known)] = full[np.ix_([pos[i] for i in known], [pos[i] for i in known])]
    return cov, _Linear(Jf, r, track, pos, cats, [t.plane for t in p.tracks])


def with_cameras(p: Problem, sol: Solution, cfg: FastConfig = DEFAULT,
                 eps_s: float | None = None) -> float | None:
    """The azimuth's sigma (rad) with the cameras free as the camera stage holds them:
    the wire rows, every camera's prior (its sigmas), the SfM points marginalised
    (process/point_marginal.py; where the problem has them) and the gauge row of the
    mean rotation, linearised at the solution; the residual variance of the wire rows.
    A camera error common to the wires (a roll about the path moves every wire of a
    flight along it the same way) is not in the wires' spread and not in the planes
    stage's covariance: with the true cameras of drone-3wire turned by 0.03 deg per
    axis at random, the azimuth came out 0.2-2.9 deg off, the planes-only sigma 0.06-0.09
    deg. None where no camera has a prior or points (nothing then holds the cameras)."""
    from scipy.sparse import diags, vstack
    from scipy.spatial.transform import Rotation

    from .fast_solver import _gauge_rows
    from .point_marginal import marginal_rows
    from .problem import initial_state
    from .wire_residuals import prior_jacobian

    q, lay, x, rows, r_px, ok = _at_solution(p, sol, True)
    kind, scale = sol.wire_loss
    r = robust(np.where(ok, r_px, 0.0), scale, kind)[0][ok] / cfg.sigma_wire_px
    blocks = [rows.jacobian(x, lambda v: robust(v, scale, kind)[1] / cfg.sigma_wire_px
                            ).tocsr()[np.flatnonzero(ok)]]
    with_prior = [i for i in range(q.n_cams) if i < len(q.priors) and q.priors[i] is not None]
    if with_prior:
        Rt = np.array([q.priors[i].R_enu_camera.T for i in with_prior])
        rv = Rotation.from_matrix(sol.state.R[with_prior] @ Rt).as_rotvec()
        sm = np.array([np.broadcast_to(q.prior_sigma_m[i], 3) for i in with_prior])
        sr = np.array([q.prior_sigma_rad[i] for i in with_prior])[:, None]
        blocks.append(prior_jacobian(np.zeros((q.n_cams, 3)), rv, with_prior, sm, sr, lay))
    if q.points is not None and q.points.n_points > 0:
        sigma_p = cfg.sigma_point_px or max(eps_s or 0.5, 0.2)
        U = marginal_rows(q, initial_state(q), sigma_p, cfg.point_scale)
        Ju = np.zeros((len(U), lay.n))
        Ju[:, :6 * lay.C] = U[:, :6 * lay.C]
        blocks.append(Ju)
    elif not with_prior:
        return None
    blocks.append(_gauge_rows(lay))
    J = vstack(blocks, format="csc")  # sparse: rows x (6 cameras + planes + 3 per wire)
    norms = np.sqrt(np.asarray(J.multiply(J).sum(axis=0))).ravel()
    free = norms > 1e-12 * max(norms.max(), 1e-300)
    for i in range(len(sol.catenaries)):
        la = x[lay.cat + 3 * i + 2]
        if la <= LOG_A_MIN + 1e-9 or la >= LOG_A_MAX - 1e-9:
            free[lay.cat + 3 * i + 2] = False
    if not free[lay.phi]:
        return None
    m_w = int(ok.sum())
    dof = m_w - int(free[6 * lay.C:].sum())
    if dof <= 0:
        return None
    s2 = float(r @ r) / dof
    sc = norms[free]
    Js = J[:, np.flatnonzero(free)] @ diags(1.0 / sc)
    A = (Js.T @ Js).toarray()
    k = int(np.flatnonzero(np.flatnonzero(free) == lay.phi)[0])
    # the wire rows' variance factor, at least 1: the priors and points are in their own
    # sigmas, and a variance factor below 1 (wires fitting better than sigma_wire_px)
    # would shrink what the priors say
    return float(np.sqrt(max(s2, 1.0) * max(_inverse(A)[k, k], 0.0)) / sc[k])


def jackknife(lin: _Linear) -> tuple[float, np.ndarray] | None:
    """The azimuth's delete-one-wire jackknife sigma (rad) and each left-out azimuth's
    change (rad); None with fewer than ``MIN_JACKKNIFE_WIRES`` wires.

    Each wire left out by one Gauss-Newton step from the solution (the linearised
    jackknife): at the minimum the gradient of all rows is zero, so without track t's
    rows the step is ``-(H - H_t)^-1 (g - g_t) = (H - H_t)^-1 g_t`` over the unknowns the
    others determine (its catenary's columns out, and its plane's offset where no other
    track is on it). Where the solution is short of its minimum each step holds that
    distance too: their spread is what the wires disagree on. Re-solving the planes stage for each instead cost 20 s a wire on a
    9-wire span job of corridor-30 (dense SVDs, 60 evaluations each)."""
    n = len(lin.plane_of)
    if n < MIN_JACKKNIFE_WIRES:
        return None
    d = np.zeros(n)
    for t in range(n):
        rows = lin.track != t
        drop = set(lin.cat_cols[t])
        if lin.plane_of.count(lin.plane_of[t]) == 1 and lin.planes[1 + lin.plane_of[t]] >= 0:
            drop.add(lin.planes[1 + lin.plane_of[t]])
        d[t] = _step(lin, rows, drop)[lin.planes[0]]
    return float(np.sqrt((n - 1) / n * np.sum((d - d.mean()) ** 2))), d


def plane_sigma(p: Problem, sol: Solution, cfg: FastConfig = DEFAULT,
                eps_s: float | None = None) -> PlaneSigma | None:
    """The planes' sigmas at the solution (see the module's text); None where the
    planes stage's covariance is not determined."""
    got = covariance(p, sol, cfg)
    if got is None:
        return None
    cov, lin = got
    s_cov = float(np.sqrt(max(cov[0, 0], 0.0)))
    jk = jackknife(lin)
    s_jk = None if jk is None else jk[0]
    step = abs(_step(lin, lin.track >= 0, set())[lin.planes[0]])
    s_cam = with_cameras(p, sol, cfg, eps_s)
    return PlaneSigma(float(np.hypot(max(s_cov, s_jk or 0.0, s_cam or 0.0), step)), s_cov,
                      s_jk, step, cov, len(p.tracks), s_cam)


def _step(lin: _Linear, rows: np.ndarray, drop: set[int]) -> np.ndarray:
    """The Gauss-Newton step of ``rows`` over the columns not in ``drop``, placed in
    the full column order (0 in the dropped ones)."""
    cols = np.array([c for c in range(lin.J.shape[1]) if c not in drop])
    J = lin.J[rows][:, cols]
    scale = np.linalg.norm(J, axis=0)
    Js = J / scale
    out = np.zeros(lin.J.shape[1])
    out[cols] = -(_inverse(Js.T @ Js) @ (Js.T @ lin.r[rows])) / scale
    return out


# eigenvalues of a scaled normal matrix below this share of the largest are directions the
# wires do not determine: a nearly straight wire's vertex s0 (its a in the 1e5-1e9 m the
# bound allows; a span job of corridor-30 had cond 1e13 and got no sigma), not the
# planes' azimuth or offsets, which the pseudo-inverse then gives as the others determine them
RCOND = 1e-12


def _inverse(A: np.ndarray) -> np.ndarray:
    """The pseudo-inverse of a symmetric normal matrix, its undetermined directions out."""
    return np.linalg.pinv(A, rcond=RCOND, hermitian=True)
