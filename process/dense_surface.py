"""A dense surface under the wires from the photos themselves: OpenCV semi-global
block matching (SGBM) on rectified pairs of neighbouring photos, with the refined
cameras, kept only in the corridor under the wires.

The SfM points are sparse where the ground is uniform and on foliage (random-22,
forest: SfM points under 3.5% of the wire metres); SGBM matches every pixel
along the epipolar lines of a rectified pair; a point is kept where a second pair found the surface too. Pairs are
consecutive photos
(sorted by sequence, the left one first) whose baseline lies across the image
(horizontal stereo after rectification); a vertical pair is skipped. Photos are matched at
``MATCH_WIDTH_PX`` wide. The disparity range comes from the SfM points under the
wires (their depth in the pair, +- 30%).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np

from capture.flightlog import FlightLog

MATCH_WIDTH_PX = 1200  # SGBM cost grows with pixels x disparities: ~1-2 s a pair at this size
CORRIDOR_M = 6.0  # kept within this distance (horizontal) of a wire: the 2 m cell + swing
VOXEL_M = 0.25  # one point per voxel: the clearance's 2 m cell holds ~200 of them
DEPTH_MARGIN = 0.3  # the disparity search spans the SfM depths +- 30 %
# stereo points this close to a wire are the wire (SGBM's 5 px block at 30 m and 1000 px
# focal length smears it by ~0.15 m; its position sigma and the matching's: 1 m in all)
WIRE_TUBE_M = 1.0
SUPPORT_M = 3.0  # around a wire's end: the pole or tower it hangs from
MIN_NEIGHBOURS = 4  # a flat patch of 0.25 m voxels has ~12 within 0.5 m, a stray match ~0
CHECK_VOXEL_M = 0.5  # two pairs' points of one surface fall in one such cell (noise ~3 cm)


@dataclass
class DenseSurface:
    points_enu: np.ndarray  # (N, 3)
    pairs_used: int
    pairs_skipped: list[str]


def _voxel(points: np.ndarray, size: float) -> np.ndarray:
    if not len(points):
        return points
    keys = np.floor(points / size).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points[np.sort(first)]


def _corridor(points: np.ndarray, wires: list[np.ndarray]) -> np.ndarray:
    """Points within CORRIDOR_M horizontally of a wire and below it."""
    from scipy.spatial import cKDTree

    if not len(points) or not wires:
        return np.zeros(len(points), bool)
    w = np.vstack([np.asarray(x, float) for x in wires])
    d, j = cKDTree(w[:, :2]).query(points[:, :2])
    return (d < CORRIDOR_M) & (points[:, 2] < w[j, 2])


def _not_wires_or_supports(points: np.ndarray, wires: list[np.ndarray]) -> np.ndarray:
    """Stereo also matches the wires themselves (smeared by the block) and the supports
    they hang from (drone-3wire: 179 of 26 k points, at the poles and along the wires):
    points within WIRE_TUBE_M of a wire, or within SUPPORT_M horizontally of a wire's
    end, are not the surface under it."""
    from scipy.spatial import cKDTree

    keep = np.ones(len(points), bool)
    if not len(points):
        return keep
    w = np.vstack([np.asarray(x, float) for x in wires])
    keep &= cKDTree(w).query(points)[0] > WIRE_TUBE_M
    ends = np.vstack([np.asarray(x, float)[[0, -1], :2] for x in wires])
    keep &= cKDTree(ends).query(points[:, :2])[0] > SUPPORT_M
    return keep


def _seen_by_two_pairs(per_pair: list[np.ndarray]) -> np.ndarray:
    """The points of every pair whose CHECK_VOXEL_M cell another pair also found: the
    surface under a wire is seen by several neighbouring pairs, a mismatch by one
    (drone-3wire: a patch 0.25 m under two wires, from one pair, read as an obstacle)."""
    if len(per_pair) < 2:
        return np.zeros((0, 3))
    keys = [np.unique(np.floor(p / CHECK_VOXEL_M).astype(np.int64), axis=0) for p in per_pair]
    allk, counts = np.unique(np.vstack(keys), axis=0, return_counts=True)
    good = {tuple(k) for k in allk[counts >= 2]}
    pts = _voxel(np.vstack(per_pair), VOXEL_M)
    cell = np.floor(pts / CHECK_VOXEL_M).astype(np.int64)
    return pts[np.array([tuple(c) in good for c in cell], bool)]


def _surface_only(points: np.ndarray) -> np.ndarray:
    """Voxel points with MIN_NEIGHBOURS others within 2 voxels: a surface, not a stray
    match."""
    from scipy.spatial import cKDTree

    if len(points) < MIN_NEIGHBOURS + 1:
        return np.zeros(len(points), bool)
    n = cKDTree(points).query_ball_point(points, 2 * VOXEL_M, return_length=True)
    return n > MIN_NEIGHBOURS


def dense_surface(rec, max_pairs: int = 12) -> DenseSurface:
    st, prob, cam = rec.solution.state, rec.problem, rec.camera
    wires = [w.points_enu for w in rec.wires]
    seqs = sorted(prob.seqs)
    images = {p.seq: p.decode() for p in FlightLog.open(rec.log_path).iter_photos()
              if p.seq in set(seqs)}
    scale = min(1.0, MATCH_WIDTH_PX / cam.width)
    size = (round(cam.width * scale), round(cam.height * scale))
    K = cam.K.copy()
    K[:2] *= scale
    D = np.asarray(cam.D, float)
    sfm = rec.sfm_points if rec.sfm_points is not None else np.zeros((0, 3))
    sfm_under = sfm[_corridor(sfm, wires)]
    out, skipped, used = [], [], 0
    for s1, s2 in list(itertools.pairwise(seqs))[:max_pairs]:
        for _ in range(2):  # the first camera of the pair must be the left one
            i1, i2 = prob.cam_index[s1], prob.cam_index[s2]
            R1w, c1 = st.R[i1], st.c[i1]  # camera -> enu, centre
            R2w, c2 = st.R[i2], st.c[i2]
            R = R2w.T @ R1w
            T = R2w.T @ (c1 - c2)
            r1, r2, P1, P2, Q, _, _ = cv2.stereoRectify(K, D, K, D, size, R,
                                                        T.reshape(3, 1), alpha=0)
            if P2[0, 3] < 0 or abs(P2[1, 3]) > abs(P2[0, 3]):
                break
            s1, s2 = s2, s1
        if abs(P2[1, 3]) > abs(P2[0, 3]):
            skipped.append(f"photos {s1}/{s2}: their baseline runs along the image's height")
            continue
        f_rect, base = float(P1[0, 0]), float(np.linalg.norm(T))
        depth = (sfm_under - c1) @ R1w[:, 2] if len(sfm_under) else np.zeros(0)
        depth = depth[depth > 0]
        if len(depth) < 10:
            skipped.append(f"photos {s1}/{s2}: too few SfM points under the wires to bound "
                           f"the depth")
            continue
        d_lo = f_rect * base / (np.percentile(depth, 99) * (1 + DEPTH_MARGIN))
        d_hi = f_rect * base / (np.percentile(depth, 1) * (1 - DEPTH_MARGIN))
        min_d = math.floor(d_lo)
        num_d = math.ceil((d_hi - min_d) / 16.0) * 16
        if num_d > 512:
            skipped.append(f"photos {s1}/{s2}: the disparity range ({num_d} px) is too wide")
            continue
        # P2[0, 3] < 0 means the second camera is to the right: left = 1st
        left, right = (s1, s2) if P2[0, 3] < 0 else (s2, s1)
        maps = {}
        for s, rr, PP in ((s1, r1, P1), (s2, r2, P2)):
            img = cv2.resize(images[s], size, interpolation=cv2.INTER_AREA)
            m1, m2 = cv2.initUndistortRectifyMap(K, D, rr, PP, size, cv2.CV_32FC1)
            maps[s] = cv2.cvtColor(cv2.remap(img, m1, m2, cv2.INTER_LINEAR), cv2.COLOR_BGR2GRAY)
        if left != s1:  # disparities positive from the left image: swap the roles
            skipped.append(f"photos {s1}/{s2}: the later photo lies left of the earlier "
                           f"one (not handled)")
            continue
        sgbm = cv2.StereoSGBM_create(minDisparity=min_d, numDisparities=num_d, blockSize=5,
                                     P1=8 * 25, P2=32 * 25, uniquenessRatio=10,
                                     speckleWindowSize=100, speckleRange=2,
                                     disp12MaxDiff=1, mode=cv2.STEREO_SGBM_MODE_SGBM)
        disp = sgbm.compute(maps[left], maps[right]).astype(np.float32) / 16.0
        valid = disp > min_d
        xyz = cv2.reprojectImageTo3D(disp, Q)[valid]
        pts_cam1 = xyz @ r1  # rectified cam1 -> cam1 (r1 rotates cam1 into rectified)
        enu = pts_cam1 @ R1w.T + c1
        enu = enu[np.all(np.isfinite(enu), axis=1)]
        keep = _corridor(enu, wires)
        out.append(_voxel(enu[keep], VOXEL_M))
        used += 1
    pts = _seen_by_two_pairs(out)
    pts = pts[_not_wires_or_supports(pts, wires)]
    return DenseSurface(pts[_surface_only(pts)], used, skipped)
