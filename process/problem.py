"""The wire-plane problem both solvers work on, and the paper's two error terms.

Cameras move by small increments from their starting poses: a rotation
vector ``w`` (``R = exp(w) R0``, in ``enu``) and a shift of the centre. The
wires lie in vertical planes with one common horizontal normal (they run
parallel, Section IV-E): ``n = (cos phi, sin phi, 0)``, plane ``k`` is
``n . p = offset_k``. Each wire belongs to one plane (one plane per wire, or a
known configuration of k planes, the paper's Fig. 5).

``eps_W`` and ``eps_P`` are computed exactly as Section IV-A/B state them, so
that both solvers are scored by the same numbers:

- ``eps_W``: every sampled point of a wire seen in photo ``h`` is cast on its
  plane and compared to the closest point of the same wire cast from the
  *other* photos with ``Gamma = |pj - pt| + alpha (1 - nj.nt)^beta /
  (|pj - pt| + 1)``, scaled to pixels by ``focal / Delta(h)``; per wire the sum
  over photos is divided by the number of points, and the wires are summed.
- ``eps_P``: every SfM point is re-triangulated from the current cameras (the
  point nearest to its rays in the least-squares sense) and its mean
  reprojection error in pixels is averaged over the points.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from .camera_model import CameraModel, Pose


# eq=False (Curve, Track): compared and hashed by identity. The generated __eq__ compared
# their numpy arrays with ==, which raised "operands could not be broadcast" when two
# tracks held curves of different lengths (random-30, session 10); no caller compares
# them by value
@dataclass(eq=False)
class Curve:
    """One wire as one photo saw it: sampled pixels and their rays (camera frame)."""

    seq: int
    wire2d_id: int
    px: np.ndarray  # (N, 2) distorted pixels, ordered along the wire
    rays: np.ndarray  # (N, 3) rays in the camera frame, z = 1


@dataclass(eq=False)
class Track:
    """One 3D wire: the curves that show it, and the plane it lies in."""

    curves: list[Curve]
    plane: int
    group: int = 0  # its index in the association

    @property
    def photos(self) -> int:
        """How many photos show it (a photo may show it in several pieces)."""
        return len({c.seq for c in self.curves})


@dataclass
class PointObs:
    """SfM points and their observations (flattened)."""

    point: np.ndarray  # (M,) point index of each observation
    cam: np.ndarray  # (M,) camera index (into Problem.seqs)
    rays: np.ndarray  # (M, 3) camera-frame rays (z = 1) of the observed pixels
    px: np.ndarray  # (M, 2) observed pixels (undistorted, pinhole K)
    n_points: int


@dataclass
class Problem:
    camera: CameraModel
    seqs: list[int]  # the photos taking part, in camera-index order
    poses0: list[Pose]  # their starting poses
    tracks: list[Track]
    n_planes: int
    phi0: float  # starting azimuth of the common normal (rad, from east towards north)
    offsets0: np.ndarray  # (n_planes,) starting plane offsets (m)
    points: PointObs | None = None
    priors: list[Pose | None] = field(default_factory=list)
    prior_sigma_m: list[np.ndarray | None] = field(default_factory=list)
    prior_sigma_rad: list[float | None] = field(default_factory=list)

    @property
    def n_cams(self) -> int:
        return len(self.seqs)

    @property
    def cam_index(self) -> dict[int, int]:
        return {s: i for i, s in enumerate(self.seqs)}


@dataclass
class State:
    """Cameras, the common normal and the plane offsets."""

    R: np.ndarray  # (C, 3, 3) camera -> enu
    c: np.ndarray  # (C, 3) camera centres
    phi: float
    offsets: np.ndarray

    @property
    def normal(self) -> np.ndarray:
        return np.array([np.cos(self.phi), np.sin(self.phi), 0.0])

    @property
    def along(self) -> np.ndarray:
        """Horizontal unit vector in the planes (the ``s`` axis)."""
        return np.array([-np.sin(self.phi), np.cos(self.phi), 0.0])

    def pose(self, i: int) -> Pose:
        return Pose(self.R[i], self.c[i])


def initial_state(p: Problem) -> State:
    return State(np.array([q.R_enu_camera for q in p.poses0]),
                 np.array([q.position_enu_m for q in p.poses0]), p.phi0,
                 np.asarray(p.offsets0, float).copy())


def apply_increments(p: Problem, dw: np.ndarray, dc: np.ndarray, phi: float,
                     offsets: np.ndarray) -> State:
    """Cameras moved by rotation vectors ``dw`` (C, 3) and shifts ``dc`` (C, 3)."""
    R0 = np.array([q.R_enu_camera for q in p.poses0])
    c0 = np.array([q.position_enu_m for q in p.poses0])
    R = Rotation.from_rotvec(np.array(dw, float)).as_matrix() @ R0
    return State(R, c0 + dc, float(phi), np.asarray(offsets, float))


# ---------------------------------------------------------------------- wires on planes
def cast(state: State, cam: int, rays: np.ndarray, plane: int
         ) -> tuple[np.ndarray, np.ndarray, float]:
    """Rays of camera ``cam`` on plane ``plane`` -> (in-plane (s, z) (N, 2), valid, Delta)."""
    n = state.normal
    d_world = rays @ state.R[cam].T
    c = state.c[cam]
    delta = float(state.offsets[plane] - n @ c)
    denom = d_world @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = delta / denom
    valid = np.isfinite(t) & (t > 0)
    pts = c + np.where(valid, t, 0.0)[:, None] * d_world
    sz = np.column_stack([pts @ state.along, pts[:, 2]])
    return sz, valid, abs(delta)


def plane_normals(sz: np.ndarray) -> np.ndarray:
    """In-plane unit normals of an ordered curve, oriented upwards (the sign is the same
    for every photo, whatever direction its curve was traced in)."""
    if len(sz) < 2:
        return np.tile([0.0, 1.0], (len(sz), 1))
    t = np.gradient(sz, axis=0)
    nrm = np.column_stack([-t[:, 1], t[:, 0]])
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-12)
    flip = (nrm[:, 1] < 0) | ((nrm[:, 1] == 0) & (nrm[:, 0] < 0))
    nrm[flip] *= -1
    return nrm


def eps_w(p: Problem, state: State, alpha: float | None = None, beta: float = 2.0) -> float:
    """The paper's wire projection error (pixels, summed over the wires)."""
    total = 0.0
    idx = p.cam_index
    for track in p.tracks:
        cast_curves = []
        for cv in track.curves:
            sz, valid, delta = cast(state, idx[cv.seq], cv.rays, track.plane)
            sz = sz[valid]
            if len(sz) >= 2:
                cast_curves.append((cv.seq, sz, plane_normals(sz), delta))
        n_pts = sum(len(c[1]) for c in cast_curves)
        if n_pts == 0 or len({c[0] for c in cast_curves}) < 2:
            continue
        a = alpha if alpha is not None else float(np.mean(
            [np.mean(np.linalg.norm(np.diff(c[1], axis=0), axis=1)) for c in cast_curves]))
        err = 0.0
        for seq, sz, nrm, delta in cast_curves:
            others = [c for c in cast_curves if c[0] != seq]
            o_sz = np.vstack([c[1] for c in others])
            o_n = np.vstack([c[2] for c in others])
            dist, j = cKDTree(o_sz).query(sz)
            dot = np.clip(np.einsum("ij,ij->i", nrm, o_n[j]), -1.0, 1.0)
            gamma = dist + a * (1.0 - dot) ** beta / (dist + 1.0)
            err += p.camera.focal_px / max(delta, 1e-6) * float(np.sum(gamma))
        total += err / n_pts
    return total


# ---------------------------------------------------------------------- points
def retriangulate(p: Problem, state: State) -> np.ndarray:
    """Every SfM point as the least-squares nearest point to its current rays."""
    obs = p.points
    assert obs is not None
    d = np.einsum("mij,mj->mi", state.R[obs.cam], obs.rays)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    M = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
    b = np.einsum("mij,mj->mi", M, state.c[obs.cam])
    A = np.zeros((obs.n_points, 3, 3))
    B = np.zeros((obs.n_points, 3))
    np.add.at(A, obs.point, M)
    np.add.at(B, obs.point, b)
    A += 1e-9 * np.eye(3)[None]
    return np.linalg.solve(A, B[:, :, None])[:, :, 0]


def reprojection_px(p: Problem, state: State, X: np.ndarray | None = None) -> np.ndarray:
    """Per observation, the pixel residual (M, 2) of the (re-triangulated) points."""
    obs = p.points
    assert obs is not None
    if X is None:
        X = retriangulate(p, state)
    cam_pts = np.einsum("mji,mj->mi", state.R[obs.cam], X[obs.point] - state.c[obs.cam])
    z = np.where(np.abs(cam_pts[:, 2]) > 1e-9, cam_pts[:, 2], 1e-9)
    K = p.camera.K
    uv = np.column_stack([K[0, 0] * cam_pts[:, 0] / z + K[0, 2],
                          K[1, 1] * cam_pts[:, 1] / z + K[1, 2]])
    return uv - obs.px


def eps_p(p: Problem, state: State) -> float:
    """The paper's point reprojection error: per point the mean over its images, then the
    mean over the points (pixels)."""
    if p.points is None or p.points.n_points == 0:
        return 0.0
    r = np.linalg.norm(reprojection_px(p, state), axis=1)
    obs = p.points
    per_point = np.bincount(obs.point, r, obs.n_points) / np.maximum(
        np.bincount(obs.point, minlength=obs.n_points), 1)
    return float(np.mean(per_point))
