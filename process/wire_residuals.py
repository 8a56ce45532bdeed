"""The fast solver's wire and prior residuals for all samples at once, with their
analytic Jacobian.

A wire sample's residual (as :func:`process.problem.cast` and the catenary give it):
the sample's ray of camera ``i`` (``d = R_i ray``, ``R_i = Exp(dw_i) R0_i``, centre
``c_i = c0_i + dc_i``) meets its plane ``n . P = o_k`` (``n = (cos phi, sin phi, 0)``) at
``P = c + t d``, ``t = (o_k - n . c) / (d . n)``; in the plane ``s = P . a``
(``a = (-sin phi, cos phi, 0)``), ``z = P_z``; the residual is the height off the
catenary ``e = z - z0 - A (cosh((s - s0) / A) - 1)`` (``A = exp(log a)``) taken across
the curve (``/ cosh(u)``, ``u = (s - s0) / A`` held to +-50) and in pixels of the photo
(``* focal / |o_k - n . c|``), then a robust loss per kind and ``/ sigma``.

Differentiated by the chain rule through ``t``, ``P``, ``s`` and the catenary; a
rotation increment perturbs ``Exp(dw)`` on the left (``Exp(dw + h) = Exp(J_l(dw) h)
Exp(dw)``, ``J_l`` the left Jacobian of SO(3)), so the Jacobian is exact at any ``dw``.
Before this the solver took finite differences of the residuals: the planes stage one
evaluation of every residual per unknown (5 per track fit alone, 1 + planes + 3 x
tracks for a whole flight) per Jacobian; the camera stage one per column group.
tests/test_fast_solver.py checks every column against finite differences.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

from .problem import Problem

U_CLIP = 50.0  # cosh(u) held below cosh(50): a far sample's weight, not an overflow
DELTA_MIN_M = 1e-6  # the smallest camera-to-plane distance a pixel scale is taken at


def _skew(v: np.ndarray) -> np.ndarray:
    """(M, 3) -> (M, 3, 3) cross-product matrices: ``skew(v) @ w = v x w``."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1),
                     np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], 1)


def left_jacobian(w: np.ndarray) -> np.ndarray:
    """(C, 3) rotation vectors -> (C, 3, 3) left Jacobians of SO(3)."""
    th = np.linalg.norm(w, axis=1)[:, None, None]
    K = _skew(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    a = np.where(small, 0.5, (1.0 - np.cos(ths)) / ths ** 2)
    b = np.where(small, 1.0 / 6.0, (ths - np.sin(ths)) / ths ** 3)
    return np.eye(3)[None] + a * K + b * K @ K


def left_jacobian_inverse(w: np.ndarray) -> np.ndarray:
    """(C, 3) rotation vectors -> (C, 3, 3) inverses of their left Jacobians."""
    th = np.linalg.norm(w, axis=1)[:, None, None]
    K = _skew(w)
    small = th < 1e-8
    ths = np.where(small, 1.0, th)
    c = np.where(small, 1.0 / 12.0,
                 1.0 / ths ** 2 - (1.0 + np.cos(ths)) / (2.0 * ths * np.sin(ths)))
    return np.eye(3)[None] - 0.5 * K + c * K @ K


def robust(r: np.ndarray, scale: float, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """Residuals rescaled so that their squares are the robust loss ``rho`` (what scipy's
    ``loss`` does, but per kind of residual): ``r * sqrt(rho(z) / z)``, and the
    derivative of that in ``r`` (``rho'(z) / sqrt(rho(z) / z)``)."""
    z = (np.clip(r, -1e9, 1e9) / scale) ** 2  # a ray almost parallel to its plane
    if kind == "soft_l1":
        rho, drho = 2.0 * (np.sqrt(1.0 + z) - 1.0), 1.0 / np.sqrt(1.0 + z)
    else:
        rho, drho = np.log1p(z), 1.0 / (1.0 + z)
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where(z > 1e-12, np.sqrt(rho / z), 1.0)
        slope = np.where(z > 1e-12, drho / f, 1.0)
    slope = np.where(np.abs(r) > 1e9, 0.0, slope)  # clipped: flat
    return r * f, slope


@dataclass
class Layout:
    """Where each unknown sits in the parameter vector (``C`` cameras refined or 0)."""

    C: int
    phi: int
    off: int
    cat: int
    n: int

    @staticmethod
    def of(p: Problem, refine_cameras: bool) -> Layout:
        C = p.n_cams if refine_cameras else 0
        phi = 6 * C
        cat = phi + 1 + p.n_planes
        return Layout(C, phi, phi + 1, cat, cat + 3 * len(p.tracks))


class WireRows:
    """Every wire sample of a problem (track by track, curve by curve, in their order),
    with the camera, plane and track it belongs to."""

    def __init__(self, p: Problem, lay: Layout, log_a_bounds: tuple[float, float]) -> None:
        idx = p.cam_index
        parts = [(cv.rays, idx[cv.seq], tr.plane, ti)
                 for ti, tr in enumerate(p.tracks) for cv in tr.curves]
        sizes = [len(r) for r, *_ in parts]
        self.rays = (np.vstack([r for r, *_ in parts]) if parts else np.zeros((0, 3)))
        self.cam = np.repeat([c for _, c, _, _ in parts], sizes).astype(int)
        self.plane = np.repeat([k for _, _, k, _ in parts], sizes).astype(int)
        self.track = np.repeat([t for *_, t in parts], sizes).astype(int)
        self.focal_px = p.camera.focal_px
        self.lay = lay
        self.log_a_bounds = log_a_bounds
        self.R0 = np.array([q.R_enu_camera for q in p.poses0])
        self.c0 = np.array([q.position_enu_m for q in p.poses0])
        self.phi0 = p.phi0
        self.offsets0 = np.asarray(p.offsets0, float)
        self.n_tracks = len(p.tracks)
        # the cameras fixed (the planes stage): every sample's ray in enu and its centre
        # once, not at every evaluation
        self.fixed = None
        if not lay.C:
            self.fixed = (np.einsum("nij,nj->ni", self.R0[self.cam], self.rays),
                          self.c0[self.cam])

    def _unknowns(self, x: np.ndarray):
        lay = self.lay
        if lay.C:
            inc = x[:6 * lay.C].reshape(-1, 6)
            dw, dc = inc[:, :3], inc[:, 3:]
            R = Rotation.from_rotvec(dw).as_matrix() @ self.R0
            c = self.c0 + dc
        else:
            dw, R, c = np.zeros((len(self.R0), 3)), self.R0, self.c0
        phi = self.phi0 + x[lay.phi]
        offsets = self.offsets0 + x[lay.off:lay.cat]
        cat = x[lay.cat:lay.n].reshape(-1, 3)
        lo, hi = self.log_a_bounds
        A = np.exp(np.clip(cat[:, 2], lo, hi))
        return dw, R, c, phi, offsets, cat[:, 0], cat[:, 1], A, (cat[:, 2] >= lo) & (
            cat[:, 2] <= hi)

    def _geometry(self, x: np.ndarray):
        dw, R, c_cam, phi, offsets, s0, z0, A, a_free = self._unknowns(x)
        n = np.array([np.cos(phi), np.sin(phi), 0.0])
        a = np.array([-np.sin(phi), np.cos(phi), 0.0])
        if self.fixed is not None:
            d, c = self.fixed
        else:
            d = np.einsum("nij,nj->ni", R[self.cam], self.rays)
            c = c_cam[self.cam]
        delta = offsets[self.plane] - c @ n
        denom = d @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = delta / denom
        valid = np.isfinite(t) & (t > 0)
        t = np.where(valid, t, 0.0)
        P = c + t[:, None] * d
        s, z = P @ a, P[:, 2]
        tk = self.track
        v = (s - s0[tk]) / A[tk]
        u = np.clip(v, -U_CLIP, U_CLIP)
        with np.errstate(over="ignore", invalid="ignore"):
            e = z - (z0[tk] + A[tk] * (np.cosh(v) - 1.0))
            absd = np.maximum(np.abs(delta), DELTA_MIN_M)
            g = self.focal_px / (np.cosh(u) * absd)
            r = np.where(valid, e * g, 0.0)
        return locals()

    def residuals_px(self, x: np.ndarray) -> np.ndarray:
        """Each sample across its catenary (px), before any loss; 0 where its ray misses
        the plane."""
        return self._geometry(x)["r"]

    def jacobian(self, x: np.ndarray, slope_of) -> coo_matrix:
        """The Jacobian in ``x`` of ``loss(residuals_px(x))``, ``slope_of(r)`` the loss's
        derivative at the residuals ``r`` (per sample)."""
        G = self._geometry(x)
        slope = slope_of(G["r"])
        lay = self.lay
        d, c, n, a, P, t, denom = G["d"], G["c"], G["n"], G["a"], G["P"], G["t"], G["denom"]
        v, e, g, absd, delta = G["v"], G["e"], G["g"], G["absd"], G["delta"]
        tk, A = self.track, G["A"][self.track]
        with np.errstate(over="ignore", invalid="ignore"):
            sh = np.sinh(v)
        tanh_u = np.where(np.abs(v) < U_CLIP, np.tanh(G["u"]), 0.0)  # clipped: flat
        inv_absd = np.where(np.abs(delta) > DELTA_MIN_M, np.sign(delta) / absd, 0.0)
        w = np.where(G["valid"], slope * g, 0.0)
        N = len(t)

        def geometric(ds, dz, ddelta):
            """d r / d theta from the sample's (s, z) and the plane distance moving."""
            du = ds / A[..., None] if ds.ndim > 1 else ds / A
            sh_, e_, tn_, ia_ = ((sh[:, None], e[:, None], tanh_u[:, None], inv_absd[:, None])
                                 if ds.ndim > 1 else (sh, e, tanh_u, inv_absd))
            return (dz - sh_ * ds) + e_ * (-tn_ * du - ia_ * ddelta)

        cols, vals = [], []
        with np.errstate(over="ignore", invalid="ignore"):
            # the common azimuth: n' = a, a' = -n
            dt = (-(c @ a) - t * (d @ a)) / denom
            dP = dt[:, None] * d
            cols.append(np.full(N, lay.phi))
            vals.append(geometric(dP @ a - P @ n, dP[:, 2], -(c @ a)))
            # the plane's offset
            dt = 1.0 / denom
            cols.append(lay.off + self.plane)
            vals.append(geometric(dt * (d @ a), dt * d[:, 2], np.ones(N)))
            # the catenary: s0, z0, log a
            cols += [lay.cat + 3 * tk + k for k in range(3)]
            vals.append(sh - e * tanh_u * (-1.0 / A))
            vals.append(-np.ones(N))
            la = -(A * (np.cosh(v) - 1.0) - (G["s"] - G["s0"][tk]) * sh) + e * tanh_u * v
            vals.append(np.where(G["a_free"][tk], la, 0.0))
            if lay.C:
                cam = self.cam
                # the centre: d delta / dc = -n, dt/dc = -n / denom
                dtc = -n[None, :] / denom[:, None]  # (N, 3)
                ds = a[None, :] + (d @ a)[:, None] * dtc
                dz = np.array([0.0, 0.0, 1.0])[None, :] + d[:, 2:3] * dtc
                dcv = geometric(ds, dz, np.broadcast_to(-n, (N, 3)))
                # the rotation: dd/dh = -[d]x J_l(dw)
                D = -_skew(d) @ left_jacobian(G["dw"])[cam]  # (N, 3, 3)
                dtw = -(t / denom)[:, None] * np.einsum("j,njk->nk", n, D)
                dPw = d[:, :, None] * dtw[:, None, :] + t[:, None, None] * D
                dwv = geometric(np.einsum("j,njk->nk", a, dPw), dPw[:, 2, :],
                                np.zeros((N, 3)))
                for k in range(3):
                    cols.append(6 * cam + k)
                    vals.append(dwv[:, k])
                for k in range(3):
                    cols.append(6 * cam + 3 + k)
                    vals.append(dcv[:, k])
        V = np.column_stack([w * np.nan_to_num(vv, nan=0.0, posinf=0.0, neginf=0.0)
                             for vv in vals]) if N else np.zeros((0, len(cols)))
        C = np.column_stack(cols) if N else np.zeros((0, len(cols)), int)
        rows = np.repeat(np.arange(N), C.shape[1])
        return coo_matrix((V.ravel(), (rows, C.ravel())), shape=(N, lay.n))


def prior_jacobian(dw: np.ndarray, rv: np.ndarray, cams: list[int], sigma_m: np.ndarray,
                   sigma_rad: np.ndarray, lay: Layout) -> coo_matrix:
    """The Jacobian of the prior rows (per camera with a prior: its shift off the prior
    over its sigmas (3), then its rotation vector off the prior ``rv`` over its sigma (3))
    in ``x``: ``d rv / d dw = J_l(rv)^-1 J_l(dw)``."""
    rows, cols, vals = [], [], []
    J = left_jacobian_inverse(rv) @ left_jacobian(dw[cams])
    for j, i in enumerate(cams):
        for k in range(3):
            rows.append(6 * j + k)
            cols.append(6 * i + 3 + k)
            vals.append(1.0 / sigma_m[j, k])
        for k in range(3):
            for m in range(3):
                rows.append(6 * j + 3 + k)
                cols.append(6 * i + m)
                vals.append(J[j, k, m] / sigma_rad[j, 0])
    return coo_matrix((vals, (rows, cols)), shape=(6 * len(cams), lay.n))
