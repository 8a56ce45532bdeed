"""The SfM points' hold on the cameras as a few rows: the points marginalised out.

The fast solver's eps_P term re-triangulates every SfM point from the current
cameras at every evaluation and differentiates that numerically: its cost grows
with points x observations x 6 columns per camera (the 27-photo corridor ran
more than 10 minutes). Subsampling the points instead let the refinement wander
(a random 1500 of drone-3wire's 13-19 k: 0.07-0.17 m from run to run).

Here the reprojection error of all the points is linearised once, at the SfM
cameras (where the wires move them by millimetres and millidegrees): with the
points free (bundle adjustment's Schur complement) it is a quadratic form in
the camera increments alone, ``|U [dx; 1]|^2`` with ``U`` of (6C+1) x (6C+1).
The solver takes ``U [dx; 1]`` as residuals with a constant Jacobian, so a
camera refinement costs what its wire residuals cost, whatever the points.

Per observation the residual is ``(project(R_cam^T (X - c)) - px) / sigma``
with the cameras moved as the solver moves them (``R = Exp(dw) R0``,
``c = c0 + dc``); a soft-L1 weight of the residual at the start (scale
``robust_scale`` sigmas) keeps a few bad points from pulling, as the soft L1 did.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix

from .problem import Problem, State, retriangulate


def _skew(v: np.ndarray) -> np.ndarray:
    """(M, 3) -> (M, 3, 3) cross-product matrices: ``skew(v) @ w = v x w``."""
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1),
                     np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], 1)


def point_jacobians(p: Problem, state: State, sigma_px: float, robust_scale: float | None,
                    X: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per observation: weighted residual (M, 2), its Jacobian in the camera increments
    ``(dw, dc)`` (M, 2, 6) and in the point (M, 2, 3), at the points ``X`` (by default
    re-triangulated from ``state``); no weights with ``robust_scale`` None."""
    obs = p.points
    assert obs is not None
    if X is None:
        X = retriangulate(p, state)
    R = state.R[obs.cam]  # camera -> enu
    v = X[obs.point] - state.c[obs.cam]
    Rt = np.transpose(R, (0, 2, 1))
    q = np.einsum("mij,mj->mi", Rt, v)
    z = np.where(np.abs(q[:, 2]) > 1e-9, q[:, 2], 1e-9)
    K = p.camera.K
    fx, fy = K[0, 0], K[1, 1]
    r = np.column_stack([fx * q[:, 0] / z + K[0, 2], fy * q[:, 1] / z + K[1, 2]]) - obs.px
    D = np.zeros((len(q), 2, 3))
    D[:, 0, 0] = fx / z
    D[:, 0, 2] = -fx * q[:, 0] / z ** 2
    D[:, 1, 1] = fy / z
    D[:, 1, 2] = -fy * q[:, 1] / z ** 2
    # q = R0^T Exp(-dw) (X - c): dq/ddw = R0^T [v]x, dq/ddc = -R0^T, dq/dX = R0^T
    J_dw = D @ Rt @ _skew(v)
    J_X = D @ Rt
    J_cam = np.concatenate([J_dw, -J_X], axis=2)
    rn = r / sigma_px
    # sqrt of the soft-L1 weight rho'(s) = (1 + s)^-1/2, s = (r / scale)^2, per residual
    w = np.ones_like(rn) if robust_scale is None else (1.0 + (rn / robust_scale) ** 2) ** -0.25
    return (rn * w, J_cam * (w / sigma_px)[:, :, None], J_X * (w / sigma_px)[:, :, None])


def marginal_rows(p: Problem, state: State, sigma_px: float,
                  robust_scale: float | None = 3.0) -> np.ndarray:
    """``U`` ((6C+1) x (6C+1)): ``|U [dx; 1]|^2`` is the points' linearised squared error
    with the points re-optimised for the camera increments ``dx`` (6 per camera:
    rotation vector, shift)."""
    obs = p.points
    assert obs is not None
    C, M, N = p.n_cams, len(obs.point), obs.n_points
    r, J_cam, J_X = point_jacobians(p, state, sigma_px, robust_scale)
    n = 6 * C + 1
    # F = [J_cam | r] per observation row, at its camera's columns and the last one
    cols = (6 * obs.cam[:, None] + np.arange(6)[None]).astype(np.int64)  # (M, 6)
    rows2 = np.arange(2 * M).reshape(M, 2)
    F = coo_matrix((np.concatenate([J_cam.ravel(), r.ravel()]),
                    (np.concatenate([np.repeat(rows2.ravel(), 6), rows2.ravel()]),
                     np.concatenate([np.repeat(cols[:, None, :], 2, 1).ravel(),
                                     np.full(2 * M, n - 1)]))), shape=(2 * M, n)).tocsr()
    # the points' own normal equations S_p and W_p = S_p^-1/2
    S = np.zeros((N, 3, 3))
    np.add.at(S, obs.point, np.einsum("mki,mkj->mij", J_X, J_X))
    lam, V = np.linalg.eigh(S)
    lam = np.maximum(lam, 1e-12 * np.maximum(lam[:, -1:], 1e-30))
    W = np.einsum("nij,nj,nkj->nik", V, lam ** -0.5, V)
    # T_p = W_p sum_m J_X,m^T [J_cam,m | r_m]: what the point absorbs of each camera's move
    A = np.einsum("mij,mkj->mik", W[obs.point], J_X)  # (M, 3, 2): W_p J_X,m^T
    T_cam = A @ J_cam  # (M, 3, 6)
    T_r = np.einsum("mik,mk->mi", A, r)  # (M, 3)
    prow = (3 * obs.point[:, None] + np.arange(3)[None]).astype(np.int64)  # (M, 3)
    T = coo_matrix((np.concatenate([T_cam.ravel(), T_r.ravel()]),
                    (np.concatenate([np.repeat(prow, 6, 1).ravel(), prow.ravel()]),
                     np.concatenate([np.repeat(cols[:, None, :], 3, 1).ravel(),
                                     np.full(3 * M, n - 1)]))), shape=(3 * N, n)).tocsr()
    G = (F.T @ F).toarray() - (T.T @ T).toarray()
    G = 0.5 * (G + G.T)
    lam_g, V_g = np.linalg.eigh(G)
    return np.sqrt(np.maximum(lam_g, 0.0))[:, None] * V_g.T
