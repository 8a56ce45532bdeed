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
  own mean reprojection error);
- every camera against its pose prior from the log (the prior's sigmas).

The wire residual is the paper's consistency requirement with the catenary as
the common curve, so a solution that fits it makes the photos' projections
coincide: eps_W is computed afterwards by :mod:`process.problem` for both
solvers alike.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from .catenary import Catenary
from .problem import Problem, State, apply_increments, cast, reprojection_px, retriangulate
from .wire_fit import parabola_catenary

GAUGE_RAD = 1e-5  # sigma of the mean rotation increment of the cameras


@dataclass(frozen=True)
class FastConfig:
    sigma_wire_px: float = 1.0
    sigma_point_px: float | None = None  # None: the SfM's mean reprojection error
    loss: str = "soft_l1"
    f_scale: float = 3.0  # residuals beyond 3 sigma count less and less
    max_nfev: int = 60
    refine_cameras: bool = True


@dataclass
class Solution:
    state: State
    catenaries: list[Catenary]  # per track, in its plane's (s, z)
    evaluations: int
    seconds: float
    optimizer: str
    lambda_: float | None
    message: str = ""


def initial_catenary(p: Problem, state: State, track_index: int) -> Catenary:
    """A parabola through the track's points on its plane, as a catenary."""
    track = p.tracks[track_index]
    idx = p.cam_index
    sz = np.vstack([cast(state, idx[c.seq], c.rays, track.plane)[0] for c in track.curves])
    return parabola_catenary(sz[:, 0], sz[:, 1])


class _Layout:
    """Where each unknown sits in the parameter vector."""

    def __init__(self, p: Problem, refine_cameras: bool) -> None:
        self.C = p.n_cams if refine_cameras else 0
        self.cam = 0
        self.phi = 6 * self.C
        self.off = self.phi + 1
        self.cat = self.off + p.n_planes
        self.n = self.cat + 3 * len(p.tracks)

    def unpack(self, p: Problem, x: np.ndarray) -> tuple[State, list[Catenary]]:
        if self.C:
            inc = x[:6 * self.C].reshape(-1, 6)
            dw, dc = inc[:, :3], inc[:, 3:]
        else:
            dw = dc = np.zeros((p.n_cams, 3))
        state = apply_increments(p, dw, dc, p.phi0 + x[self.phi],
                                 p.offsets0 + x[self.off:self.cat])
        cats = [Catenary(float(np.exp(x[self.cat + 3 * i + 2])), float(x[self.cat + 3 * i]),
                         float(x[self.cat + 3 * i + 1])) for i in range(len(p.tracks))]
        return state, cats


def solve_fast(p: Problem, cfg: FastConfig = FastConfig(), eps_s: float | None = None
               ) -> Solution:
    """Planes and catenaries on the fixed cameras first (well posed, fast), then
    everything together from there."""
    start = time.monotonic()
    first = _solve(p, replace(cfg, refine_cameras=False), eps_s, None)
    if not cfg.refine_cameras:
        return first
    second = _solve(p, cfg, eps_s, first)
    second.evaluations += first.evaluations
    second.seconds = time.monotonic() - start
    return second


def _solve(p: Problem, cfg: FastConfig, eps_s: float | None, warm: Solution | None
           ) -> Solution:
    start = time.monotonic()
    lay = _Layout(p, cfg.refine_cameras)
    state0 = apply_increments(p, np.zeros((p.n_cams, 3)), np.zeros((p.n_cams, 3)), p.phi0,
                              p.offsets0)
    x0 = np.zeros(lay.n)
    for i in range(len(p.tracks)):
        cat = warm.catenaries[i] if warm else initial_catenary(p, state0, i)
        x0[lay.cat + 3 * i: lay.cat + 3 * i + 3] = (cat.s0_m, cat.z0_m, np.log(cat.a_m))
    if warm:
        x0[lay.phi] = warm.state.phi - p.phi0
        x0[lay.off:lay.cat] = warm.state.offsets - p.offsets0
    sigma_p = cfg.sigma_point_px or max(eps_s or 0.5, 0.2)
    idx = p.cam_index
    use_points = p.points is not None and p.points.n_points > 0 and cfg.refine_cameras

    def residuals(x: np.ndarray) -> np.ndarray:
        state, cats = lay.unpack(p, x)
        out = []
        for ti, track in enumerate(p.tracks):
            cat = cats[ti]
            for cv in track.curves:
                sz, valid, delta = cast(state, idx[cv.seq], cv.rays, track.plane)
                u = np.clip((sz[:, 0] - cat.s0_m) / cat.a_m, -50, 50)
                dz = sz[:, 1] - cat.z(sz[:, 0])
                r = dz / np.cosh(u) * (p.camera.focal_px / max(delta, 1e-6))
                out.append(np.where(valid, r, 0.0) / cfg.sigma_wire_px)
        if use_points:
            out.append(reprojection_px(p, state, retriangulate(p, state)).ravel() / sigma_p)
        if lay.C:
            for i in range(p.n_cams):
                prior = p.priors[i] if i < len(p.priors) else None
                if prior is None:
                    continue
                sm = p.prior_sigma_m[i]
                out.append((state.c[i] - prior.position_enu_m) / sm)
                rv = Rotation.from_matrix(state.R[i] @ prior.R_enu_camera.T).as_rotvec()
                out.append(rv / p.prior_sigma_rad[i])
            # the global orientation was settled by the alignment to all the priors
            # (positions and gravity); here only the cameras' relative poses may change,
            # else the wires buy a fraction of a pixel with a roll of the whole survey
            out.append(np.mean(x[:6 * lay.C].reshape(-1, 6)[:, :3], axis=0) / GAUGE_RAD)
        return np.concatenate(out)

    sparsity = _sparsity(p, lay, use_points)
    res = least_squares(residuals, x0, jac_sparsity=sparsity, method="trf", loss=cfg.loss,
                        f_scale=cfg.f_scale, x_scale="jac", tr_solver="lsmr",
                        max_nfev=cfg.max_nfev)
    state, cats = lay.unpack(p, res.x)
    lam = (cfg.sigma_wire_px / sigma_p) ** 2 if use_points else None
    return Solution(state, cats, int(res.nfev + res.njev * _groups(sparsity)),
                    time.monotonic() - start, "scipy least_squares (trf, sparse)", lam,
                    str(res.message))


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
