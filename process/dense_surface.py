"""A dense surface under the wires from the photos themselves: OpenCV semi-global
block matching (SGBM) on rectified pairs of photos, with the refined cameras, kept
only in the corridor under the wires.

The SfM points are sparse where the ground is uniform and on foliage (random-22,
forest: SfM points under 4 % of the wire metres); SGBM matches every pixel along the
epipolar lines of a rectified pair.

**Pairs.** Any two registered photos, not only consecutive ones, whose baseline B
over the depth Z of the corridor gives the depth precision the clearance needs
(``sigma_Z = Z^2 sigma_d / (f B)``, see ``MIN_BASE_RATIO``) and whose views are still
alike enough for block matching (``MAX_BASE_RATIO``, ``MAX_ROTATION_DEG``). They are
chosen greedily until every sample of the corridor under the wires (every wire metre,
on the ground under it: ``PAIR_LEVELS``) is seen by two pairs, or ``max_pairs`` are matched: first the
pair that sees most samples still short of two.

**Kept.** A point is kept where a second pair found the surface too (the same
``CHECK_VOXEL_M`` cell): a mismatch is one pair's. Each kept point carries how many
distinct photos its cell was found in: the clearance says per wire metre how many
photos saw the surface under it.

Photos are matched at ``MATCH_WIDTH_PX`` wide, and only where the corridor under the
wires lies in the rectified pair: its every metre (CORRIDOR_M to either side, from the
ground to the wire) projected, matched in bands of rows over the columns it covers
(``_bands``). Each band's disparity search runs from infinity to the band's nearest
corridor corner (-``NEAR_MARGIN``): what lies beyond the corridor is searched too
(else it is pulled into the search, made up nearer) and dropped. A pair whose corridor
spans more than ``MAX_DISPARITIES`` (farthest corridor point +30 % to the nearest) is
matched smaller.

**Crowns.** What a silhouette hides behind it (``hidden_depth_m``) goes with each point
(``behind_enu_m``): the clearance takes it as a possible top (``possibly below``), and
the half block SGBM loses at a silhouette's top goes into its sigma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from capture.flightlog import FlightLog

MATCH_WIDTH_PX = 1200  # SGBM cost grows with pixels x disparities: ~1-2 s a pair at this size
CORRIDOR_M = 6.0  # kept within this distance (horizontal) of a wire: the 2 m cell + swing
VOXEL_M = 0.25  # one point per voxel: the clearance's 2 m cell holds ~200 of them
DEPTH_MARGIN = 0.3  # the corridor's depths +- 30 %: whether a pair is matched smaller
# a band's search reaches this much nearer than its nearest corridor corner (the wire's
# height at the corridor's near side): the wires' and cameras' error (under 1 m at
# 25-40 m: 4 %) and SGBM's sub-pixel steps; what lies nearer is outside the corridor
NEAR_MARGIN = 0.1
# stereo points this close to a wire are the wire (SGBM's 5 px block at 30 m and 1000 px
# focal length smears it by ~0.15 m; its position sigma and the matching's: 1 m in all)
WIRE_TUBE_M = 1.0
SUPPORT_M = 3.0  # around a wire's end: the pole or tower it hangs from
MIN_NEIGHBOURS = 4  # a flat patch of 0.25 m voxels has ~12 within 0.5 m, a stray match ~0
CHECK_VOXEL_M = 0.5  # two pairs' points of one surface fall in one such cell (noise ~3 cm)
# depth precision: SGBM's disparity is good to ~0.3 px (1/16 px steps, noise of the
# photos); the clearance should reach 0.1 m sigma (a third of the 0.3 m p95), so
# B/Z >= Z sigma_d / (f sigma_Z): at Z = 30 m and f = 770 px (1200 px wide), 0.12
DISPARITY_SIGMA_PX = 0.3
TARGET_SIGMA_M = 0.1
# block matching needs the two views alike: a convergence under ~30 deg (B/Z <= 0.55) and
# little roll between them (the rectification then warps the images little)
MAX_BASE_RATIO = 0.55
MAX_ROTATION_DEG = 30.0
MAX_PAIRS = 40  # ~1-2 s each: a minute of stereo at most
# SGBM's cost is pixels x disparities: a pair whose depth range needs more is matched at
# a smaller size (its depth precision falls in proportion; drone-3wire's pairs: ~100-200)
MAX_DISPARITIES = 256
SGBM_MODE = cv2.STEREO_SGBM_MODE_SGBM
SGBM_BLOCK_PX = 5  # SGBM's matching block
# a conductor's own stereo points, where the reconstruction is off or missed it, are a
# line parallel to a wire (_on_wire_lines): over the clearance cell's 2 m either side
# along it, as thick as one voxel (each voxel keeps its first point) plus SGBM's block
# at the corridor's typical range (5 px at 30 m, 770 px focal length at 1200 px wide:
# 0.2 m); 12 of the line's 16 voxels found (two pairs agreeing keep ~85 % of what one
# pair sees: 13.6; 8, half, also took the top of a crown under a wire: random-22, true
# cameras, 53 -> 52 of 127 violation metres flagged); its shell (out to twice the
# thickness) empty but for noise: half-way between a line's (0) and a plane's (as many
# as the line itself)
LINE_HALF_LENGTH_M = 2.0
LINE_THICKNESS_M = VOXEL_M + SGBM_BLOCK_PX * 30.0 / 770.0
LINE_MIN_POINTS = 12
LINE_SHELL_NOISE = 0.5
# SGBM leaves the left image's first min_d + num_d columns unmatched; both images are
# padded on the left so that every column is searched (random-22, true cameras, 1 MP:
# 57 % of a rectified pair was lost). The search runs to infinity (disparity 0): with the
# far end at the corridor's farthest depth, what lies beyond (far ground, hills) was
# pulled into the search, made up nearer, inside the corridor above the ground
# (random-22 with the padding: made-up surface > 1 m over the truth on 3.8 % of the
# metres, 21 false flags; searched to infinity: 0.9 %, 2). A best match at either end
# of the search, EDGE_OF_SEARCH_PX, is none (the cost was still falling there).
EDGE_OF_SEARCH_PX = 1.0
# pairs wanted over every corridor sample: two must agree for a point to be kept, and a
# pair finds ~85 % of what it sees (drone-3wire, open ground, 2 pairs a sample: 85 % of
# the metres measured)
PAIRS_PER_SAMPLE = 2
IMAGE_MARGIN = 0.05  # a sample near the image border is cut by the rectification
# the corridor samples pairs are chosen on: every wire metre at this many heights from the
# ground up towards the wire (1: the ground only). A crown or a roof under the wire may
# be seen by photos that barely see the ground under it, but 3 levels (0, 1/3, 2/3 of the
# way up) measured worse with the true cameras at 1 MP: random-12 measured 111 -> 153 of
# 196 seen metres and flagged 10 -> 14 of 39 true violation metres, but p95 0.96 -> 1.92
# m, made-up surface > 1 m 0 -> 3.3 % of the metres, false flags > 1 m above 0 -> 7;
# random-22 unchanged (1609 -> 1611 measured, 53 flagged, 6 -> 7 false)
PAIR_LEVELS = 1


@dataclass
class DenseSurface:
    points_enu: np.ndarray  # (N, 3)
    pairs_used: int
    pairs_skipped: list[str]
    photos: np.ndarray = field(default_factory=lambda: np.zeros(0, int))  # (N,) per point
    pairs: list[tuple[int, int]] = field(default_factory=list)  # the photo seqs matched
    sigma_m: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (N,) vertical, 1 sigma
    # (N, 3) horizontal, away from the camera: how far the object seen at each point may
    # reach behind it unseen (hidden_depth_m)
    behind_enu_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    # with dense_surface(keep_pairs=True): every matched pair's own points, before the
    # two-pair check (what bench/clearance.py --causes looks for a missed top in)
    per_pair: list[PairPoints] = field(default_factory=list)


def _voxel(points: np.ndarray, size: float) -> np.ndarray:
    return points[_voxel_index(points, size)]


def _voxel_index(points: np.ndarray, size: float) -> np.ndarray:
    """The first point of every voxel of ``size``."""
    if not len(points):
        return np.zeros(0, int)
    keys = np.floor(points / size).astype(np.int64)
    keys -= keys.min(axis=0)
    span = keys.max(axis=0) + 1
    if float(np.prod(span.astype(float))) < 2.0**62:  # one integer a voxel: a 1D sort
        _, first = np.unique((keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2],
                             return_index=True)
    else:
        _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def _corridor(points: np.ndarray, wires: list[np.ndarray]) -> np.ndarray:
    """Points within CORRIDOR_M horizontally of a wire and below it."""
    from scipy.spatial import cKDTree

    if not len(points) or not wires:
        return np.zeros(len(points), bool)
    w = np.vstack([np.asarray(x, float) for x in wires])
    d, j = cKDTree(w[:, :2]).query(points[:, :2], distance_upper_bound=CORRIDOR_M)
    near = d < CORRIDOR_M
    near[near] &= points[near, 2] < w[j[near], 2]
    return near


def _not_wires_or_supports(points: np.ndarray, wires: list, sigma_m: np.ndarray | None = None,
                           cameras_enu_m: np.ndarray | None = None, focal_px: float = 0.0,
                           camera_px: float = 0.0, supports_xy_m: np.ndarray | None = None
                           ) -> np.ndarray:
    """Stereo also matches the wires themselves (smeared by the block) and the supports
    they hang from (drone-3wire: 179 of 26 k points, at the poles and along the wires):
    these points are not the surface under a wire. Removed:

    - points in a wire's tube: WIRE_TUBE_M, or more where the wire's own uncertainty
      reaches further (``wire_tube_m``: its catenary's sigma, its residual and the
      cameras' ``camera_px`` in metres at its distance);
    - points on a line parallel to a wire (``_on_wire_lines``): a conductor the stereo
      found where its reconstruction is off, or one not reconstructed at all;
    - points within SUPPORT_M horizontally of a wire's end, or within
      supports.COLUMN_RADIUS_M of a support supports.py found (``supports_xy_m``).

    ``wires``: WireResult (their uncertainty known) or (M, 3) point arrays."""
    from scipy.spatial import cKDTree

    keep = np.ones(len(points), bool)
    if not len(points) or not len(wires):
        return keep
    pts_w = [np.asarray(getattr(x, "points_enu", x), float) for x in wires]
    w = np.vstack(pts_w)
    radius = np.concatenate([wire_tube_m(x, p, cameras_enu_m, focal_px, camera_px)
                             for x, p in zip(wires, pts_w)])
    # the point's own depth sigma is not added: a crown top close under the wire with a
    # loose depth would vanish into the tube (random-22, true cameras: 1 of 53 flagged
    # violation metres lost that way)
    d, j = cKDTree(w).query(points, distance_upper_bound=float(radius.max()))
    near = np.isfinite(d)
    near[near] = d[near] <= radius[j[near]]
    keep &= ~near
    keep &= ~_on_wire_lines(points, wires, pts_w)
    ends = np.vstack([p[[0, -1], :2] for p in pts_w])
    keep &= ~np.isfinite(cKDTree(ends).query(points[:, :2], distance_upper_bound=SUPPORT_M)[0])
    if supports_xy_m is not None and len(supports_xy_m):
        from .supports import COLUMN_RADIUS_M

        keep &= ~np.isfinite(cKDTree(np.asarray(supports_xy_m, float)[:, :2]).query(
            points[:, :2], distance_upper_bound=COLUMN_RADIUS_M)[0])
    return keep


def wire_tube_m(wire, points_enu: np.ndarray, cameras_enu_m: np.ndarray | None,
                focal_px: float, camera_px: float) -> np.ndarray:
    """Per point of a wire: the radius (m) of its tube, what stereo points within it are
    the wire itself. WIRE_TUBE_M (the block's smear and the matching's), or wider by 3
    sigma of the wire's position: its catenary's height sigma (clearance.wire_metres),
    its reprojection residual and the cameras' reprojection error (``camera_px``, px at
    ``focal_px``) in metres at its distance from the nearest camera."""
    n = len(points_enu)
    if not hasattr(wire, "catenary") or cameras_enu_m is None or focal_px <= 0:
        return np.full(n, WIRE_TUBE_M)
    from scipy.spatial import cKDTree

    from .clearance import wire_metres

    s, _, sig = wire_metres(wire)
    sig_w = np.interp(points_enu @ wire.along, s, np.nan_to_num(sig))
    dist = cKDTree(np.asarray(cameras_enu_m, float)).query(points_enu)[0]
    px_m = dist / focal_px  # one pixel in metres at the wire
    sigma = np.sqrt(sig_w**2 + (wire.residual_px * px_m) ** 2 + (camera_px * px_m) ** 2)
    return np.maximum(WIRE_TUBE_M, 3.0 * sigma)


def _on_wire_lines(points: np.ndarray, wires: list, pts_w: list[np.ndarray]) -> np.ndarray:
    """Points on a thin line parallel to a wire: each point seen in the frame of its
    nearest wire (s along it, u across, z up), with LINE_HALF_LENGTH_M of that line
    either side along s. A conductor's stereo points are such a line: at least
    LINE_MIN_POINTS within LINE_THICKNESS_M across it, and none but noise in the
    shell out to 2 x LINE_THICKNESS_M (a surface through the point, the ground, a
    crown or a roof, fills that shell: a plane's shell holds as many points as its
    line, a crown's more)."""
    from scipy.spatial import cKDTree

    out = np.zeros(len(points), bool)
    if len(points) < LINE_MIN_POINTS:
        return out
    along = []
    for x, p in zip(wires, pts_w):
        a = getattr(x, "along", None)
        if a is None:
            a = p[-1] - p[0]
        a = np.asarray(a, float) * [1.0, 1.0, 0.0]
        along.append(a / max(float(np.linalg.norm(a)), 1e-9))
    w = np.vstack(pts_w)
    label = np.concatenate([np.full(len(p), i) for i, p in enumerate(pts_w)])
    nearest = label[cKDTree(w[:, :2]).query(points[:, :2])[1]]
    for i in np.unique(nearest):
        sel = np.nonzero(nearest == i)[0]
        ax = along[i]
        n = np.array([-ax[1], ax[0], 0.0])
        q = points[sel]
        local = np.column_stack([q @ ax, q @ n, q[:, 2]])
        on = cKDTree(local / [LINE_HALF_LENGTH_M, LINE_THICKNESS_M, LINE_THICKNESS_M]
                     ).query_ball_point(local / [LINE_HALF_LENGTH_M, LINE_THICKNESS_M,
                                                 LINE_THICKNESS_M], 1.0, return_length=True)
        shell_r = 2.0 * LINE_THICKNESS_M
        near = cKDTree(local / [LINE_HALF_LENGTH_M, shell_r, shell_r]).query_ball_point(
            local / [LINE_HALF_LENGTH_M, shell_r, shell_r], 1.0, return_length=True)
        out[sel] = (on >= LINE_MIN_POINTS) & (near - on <= LINE_SHELL_NOISE * on)
    return out


def _cell_keys(points: np.ndarray, size: float) -> np.ndarray:
    """One integer a cell of ``size`` (points within +-2^20 cells of the origin)."""
    k = np.floor(points / size).astype(np.int64) + (1 << 20)
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def _seen_by_two_pairs(per_pair: list[np.ndarray], pair_seqs: list[tuple[int, int]],
                       per_pair_attrs: list[np.ndarray]
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points of every pair whose CHECK_VOXEL_M cell another pair also found (the
    surface under a wire is seen by several pairs, a mismatch by one; drone-3wire: a
    patch 0.25 m under two wires, from one pair, read as an obstacle), for each the
    number of distinct photos of the pairs that found its cell, and its attributes (per
    pair, (N, k): sigma, what may hide behind it)."""
    k = per_pair_attrs[0].shape[1] if per_pair_attrs else 1
    if len(per_pair) < 2:
        return np.zeros((0, 3)), np.zeros(0, int), np.zeros((0, k))
    # (cell, photo) for every pair's cells: the pairs finding a cell, its photos
    per_cells = [np.unique(_cell_keys(pts, CHECK_VOXEL_M)) for pts in per_pair]
    cells, found = np.unique(np.concatenate(per_cells), return_counts=True)
    cell_photo = np.unique(np.concatenate(
        [np.column_stack([c, np.full(len(c), q)]) for c, seqs in zip(per_cells, pair_seqs)
         for q in seqs]), axis=0)
    photos_of = np.bincount(np.searchsorted(cells, cell_photo[:, 0]), minlength=len(cells))
    allp = np.vstack(per_pair)
    first = _voxel_index(allp, VOXEL_M)
    pts, attrs = allp[first], np.vstack(per_pair_attrs)[first]
    at = np.searchsorted(cells, _cell_keys(pts, CHECK_VOXEL_M))
    keep = found[at] >= 2
    return pts[keep], photos_of[at][keep], attrs[keep]


def _surface_only(points: np.ndarray) -> np.ndarray:
    """Voxel points with MIN_NEIGHBOURS others within 2 voxels: a surface, not a stray
    match."""
    from scipy.spatial import cKDTree

    if len(points) < MIN_NEIGHBOURS + 1:
        return np.zeros(len(points), bool)
    n = cKDTree(points).query_ball_point(points, 2 * VOXEL_M, return_length=True)
    return n > MIN_NEIGHBOURS


@dataclass
class Corridor:
    """The volume under the wires, every wire metre: the ground under it, the wire's
    height, the horizontal across it (CORRIDOR_M to either side), and which wire."""

    ground_enu_m: np.ndarray  # (n, 3)
    top_z_m: np.ndarray  # (n,) the wire's height there
    across: np.ndarray  # (n, 2) unit, horizontal, across the wire
    wire: np.ndarray  # (n,) the wire's index

    def sections(self) -> np.ndarray:
        """(n, 4, 3): every metre's cross-section, CORRIDOR_M to either side, at the
        ground and at the wire (the volume the points are kept in)."""
        g = self.ground_enu_m
        out = np.empty((len(g), 4, 3))
        for k, (side, z) in enumerate(((-1, g[:, 2]), (-1, self.top_z_m),
                                       (1, self.top_z_m), (1, g[:, 2]))):
            out[:, k, :2] = g[:, :2] + side * CORRIDOR_M * self.across
            out[:, k, 2] = z
        return out

    def levels(self, n: int) -> np.ndarray:
        """(n x metres, 3): the corridor's middle at ``n`` heights from the ground up,
        below the wire (what lies under a wire may be anywhere between: the ground, a
        crown, a roof)."""
        t = np.arange(n) / n
        z = self.ground_enu_m[:, 2][None] + t[:, None] * (self.top_z_m - self.ground_enu_m[:, 2])[None]
        xy = np.broadcast_to(self.ground_enu_m[:, :2], (n, len(self.top_z_m), 2))
        return np.concatenate([xy, z[..., None]], axis=2).reshape(-1, 3)


def corridor(wires: list[np.ndarray], ground: np.ndarray) -> Corridor:
    """Every wire metre, the ground under it: the 10th percentile of the SfM points
    within 15 m (the wire's own point 10 m lower where none are)."""
    from scipy.spatial import cKDTree

    g, top, across, which = [], [], [], []
    tree = cKDTree(ground[:, :2]) if len(ground) else None
    for k, w in enumerate(wires):
        w = np.asarray(w, float)
        step = max(1, int(np.rint(1.0 / max(np.median(np.linalg.norm(np.diff(w, axis=0),
                                                                     axis=1)), 1e-3))))
        pts = w[::step]
        if len(pts) > 1:  # CORRIDOR_M beyond either end too (what _corridor keeps)
            ends = pts[[0, -1]]
            out = ends - ends[::-1]
            out[:, 2] = 0.0
            out *= CORRIDOR_M / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-9)
            pts = np.vstack([ends[:1] + out[:1], pts, ends[1:] + out[1:]])
        d = np.gradient(pts[:, :2], axis=0) if len(pts) > 1 else np.array([[1.0, 0.0]])
        n = np.column_stack([-d[:, 1], d[:, 0]])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-9)
        for p in pts:
            near = tree.query_ball_point(p[:2], 15.0) if tree is not None else []
            z = np.percentile(ground[near, 2], 10) if len(near) >= 5 else p[2] - 10.0
            g.append([p[0], p[1], min(z, p[2])])
        top.append(pts[:, 2])
        across.append(n)
        which.append(np.full(len(pts), k))
    if not g:
        return Corridor(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)), np.zeros(0, int))
    return Corridor(np.asarray(g, float), np.concatenate(top), np.vstack(across),
                    np.concatenate(which))


def _visible(samples: np.ndarray, R: np.ndarray, c: np.ndarray, K: np.ndarray,
             size: tuple[int, int]) -> np.ndarray:
    pc = (samples - c) @ R
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = K[0, 0] * pc[:, 0] / z + K[0, 2]
        v = K[1, 1] * pc[:, 1] / z + K[1, 2]
    mw, mh = IMAGE_MARGIN * size[0], IMAGE_MARGIN * size[1]
    return (z > 0) & (u > mw) & (u < size[0] - mw) & (v > mh) & (v < size[1] - mh)


def choose_pairs(seqs: list[int], R: dict[int, np.ndarray], c: dict[int, np.ndarray],
                 K: np.ndarray, size: tuple[int, int], samples: np.ndarray,
                 max_pairs: int = MAX_PAIRS) -> list[tuple[int, int]]:
    """Pairs of photos (module docstring): B/Z in [MIN, MAX], alike views, chosen
    greedily until every corridor sample is in two pairs."""
    vis = {s: _visible(samples, R[s], c[s], K, size) for s in seqs}
    f = float(K[0, 0])
    cands = []
    for i, s1 in enumerate(seqs):
        for s2 in seqs[i + 1:]:
            both = vis[s1] & vis[s2]
            if not both.any():
                continue
            rays = samples[both] - c[s1]
            depth = float(np.median(rays @ R[s1][:, 2]))
            # the clearance feels the depth error's vertical share (the rays' slope):
            # a depth sigma of sigma_Z moves a point sigma_Z |dz| / |ray| up or down
            vshare = float(np.median(np.abs(rays[:, 2]) / np.linalg.norm(rays, axis=1)))
            base = float(np.linalg.norm(c[s1] - c[s2]))
            ratio = base / max(depth, 1e-6)
            need = depth * DISPARITY_SIGMA_PX * vshare / (f * TARGET_SIGMA_M)
            rot = math.degrees(math.acos(np.clip((np.trace(R[s1].T @ R[s2]) - 1) / 2, -1, 1)))
            if need <= ratio <= MAX_BASE_RATIO and rot <= MAX_ROTATION_DEG:
                cands.append(((s1, s2), both))
    cover = np.zeros(len(samples), int)
    chosen: list[tuple[int, int]] = []
    while cands and len(chosen) < max_pairs:
        gains = [int(np.sum(both & (cover < PAIRS_PER_SAMPLE))) for _, both in cands]
        k = int(np.argmax(gains))
        if gains[k] == 0:
            break
        pair, both = cands.pop(k)
        cover += both
        chosen.append(pair)
    return chosen


def _rectify(a: int, b: int, Rw: dict, cw: dict, K: np.ndarray, D: np.ndarray,
             size: tuple[int, int]):
    """(left, right, r1, r2, P1, P2, Q, baseline) of photos a, b (the left one first), or
    None for a pair whose baseline runs along the images' height."""
    for _ in range(2):
        R = Rw[b].T @ Rw[a]
        T = Rw[b].T @ (cw[a] - cw[b])
        r1, r2, P1, P2, Q, _, _ = cv2.stereoRectify(K, D, K, D, size, R, T.reshape(3, 1),
                                                    alpha=0)
        if abs(P2[1, 3]) > abs(P2[0, 3]):
            return None
        if P2[0, 3] < 0:  # b to the right of a: a is the left image
            return a, b, r1, r2, P1, P2, Q, float(np.linalg.norm(T))
        a, b = b, a
    return None


@dataclass
class PairPoints:
    seqs: tuple[int, int]  # (left, right) as matched
    points_enu: np.ndarray  # (N, 3) in the corridor, one a VOXEL_M voxel
    sigma_m: np.ndarray  # (N,) vertical, 1 sigma
    disparity: np.ndarray | None = None  # the rectified left image's disparity (px)
    # (N, 3) horizontal, away from the camera: how far the object seen at the point may
    # reach behind it unseen (hidden_depth_m)
    behind_enu_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))


# an object's silhouette seen against what lies farther behind it hides how far the
# object reaches back: a crown seen from one side may reach behind its visible face by
# its own half-width (random-22, true cameras, 1 MP: the crown tops stereo found were
# 0.3-0.6 m under the true tops, but 1.5-3 m nearer the camera than the top within the
# wire's cell, which the front of the crown hid). A pixel's hidden depth: the depth
# step to the farthest thing seen just above it (SILHOUETTE_PX rows: SGBM's block),
# at most half the object's width in that row (pixels of one object: disparities within
# SAME_OBJECT_PX, a few times SGBM's 0.3 px noise)
SILHOUETTE_PX = 5
SAME_OBJECT_PX = 1.0


def hidden_depth_m(disp: np.ndarray, min_d: float, focal_px: float, base_m: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel of a rectified disparity map (px; <= min_d: unmatched), how far (m)
    the surface seen there may reach behind itself unseen: the depth step to the
    farthest surface within SILHOUETTE_PX rows above (unmatched: the search's farthest
    depth), at most half the width of the run of like disparities in its row (and the
    rows just below it: a round top is narrow in its first row); and where a silhouette
    lies within SILHOUETTE_PX rows above (bool)."""
    fb_px_m = focal_px * base_m
    valid = disp > min_d
    d = np.where(valid, disp, float(min_d)).astype(np.float32)
    kernel = np.ones((2 * SILHOUETTE_PX + 1, 1), np.uint8)
    kernel[SILHOUETTE_PX + 1:] = 0  # the rows above and the pixel itself
    far = cv2.erode(d, kernel, borderType=cv2.BORDER_REPLICATE)  # the smallest disparity
    # a silhouette: within those rows, one row to the next jumps farther by more than
    # one object's disparities do (a surface running on, like the ground, does not)
    rise = np.zeros_like(d)
    rise[1:] = d[1:] - d[:-1]  # this row's disparity over the row above's
    rise[1:][~(valid[1:] & valid[:-1])] = 0.0  # a hole in the matching is no silhouette
    edge = cv2.dilate(rise, kernel, borderType=cv2.BORDER_REPLICATE) >= SAME_OBJECT_PX
    with np.errstate(divide="ignore", invalid="ignore"):
        z = fb_px_m / np.maximum(d, 1e-3)
        step = np.where(edge, np.clip(fb_px_m / np.maximum(far, 1e-3) - z, 0.0, None), 0.0)
    # the run of like disparities along each row through the pixel: its width in metres
    jump = np.abs(np.diff(d, axis=1)) >= SAME_OBJECT_PX
    brk = np.zeros_like(valid)
    brk[:, 1:] = jump | ~valid[:, 1:] | ~valid[:, :-1]
    brk[:, 0] = True
    run_id = np.cumsum(brk.ravel()).reshape(d.shape)
    length = np.bincount(run_id.ravel())[run_id].astype(np.float32)
    below = np.ones((2 * SILHOUETTE_PX + 1, 1), np.uint8)
    below[:SILHOUETTE_PX] = 0  # the pixel and the rows below it
    length = cv2.dilate(length, below, borderType=cv2.BORDER_REPLICATE)
    half_width_m = 0.5 * length * z / focal_px
    return np.where(valid, np.minimum(step, half_width_m), 0.0), valid & edge


# The corridor's projection in a rectified pair is what is matched (the rest of the
# photo is sky, far ground, the line beyond: drone-3wire 1.1 MP, the whole rectified
# image 45 s wall for 7 pairs at load ~5, 20 CPU s). It is matched in bands of
# BAND_ROWS rectified rows, each over the columns the corridor covers in it and the
# disparities its nearest part needs; SGBM's paths start afresh at a band's first row,
# so each band is matched with BAND_MARGIN_PX rows more on either side (their costs
# settle within a few blocks' rows). The projection is widened by MASK_MARGIN_PX: the
# block, and the rows above a silhouette that hidden_depth_m looks at.
BAND_ROWS = 64
BAND_MARGIN_PX = 16
MASK_MARGIN_PX = SGBM_BLOCK_PX + SILHOUETTE_PX
MIN_DEPTH_M = 0.5  # a corridor corner nearer the camera than this: none of its metre drawn


def _to_rectified(points: np.ndarray, R: np.ndarray, c: np.ndarray, r1: np.ndarray,
                  P1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, z) of enu ``points`` (..., 3) in the rectified image of the camera (R, c)
    (camera -> enu) whose rectification is r1, P1."""
    x = (points - c) @ R @ r1.T
    z = x[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return P1[0, 0] * x[..., 0] / z + P1[0, 2], P1[1, 1] * x[..., 1] / z + P1[1, 2], z


def corridor_in_image(corr: Corridor, R: np.ndarray, c: np.ndarray, r1: np.ndarray,
                      P1: np.ndarray, size: tuple[int, int]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """The corridor's projection in a rectified image (uint8 mask, 255 inside: the
    convex hull of every two consecutive metres' cross-sections of a wire) and, per
    drawn stretch, (row min, row max, nearest depth)."""
    w, h = size
    mask = np.zeros((h, w), np.uint8)
    sec = corr.sections()
    if not len(sec):
        return mask, np.zeros((0, 3))
    u, v, z = _to_rectified(sec, R, c, r1, P1)
    same = np.nonzero(corr.wire[1:] == corr.wire[:-1])[0]
    if not len(same):  # single metres: each cross-section on its own
        same = np.arange(len(sec)) - 1
    lo = np.maximum(same, 0)
    uu = np.concatenate([u[lo], u[same + 1]], axis=1)  # (m, 8)
    vv = np.concatenate([v[lo], v[same + 1]], axis=1)
    zz = np.concatenate([z[lo], z[same + 1]], axis=1)
    big = 4.0 * (w + h)  # far outside the image (a corner nearly level with the camera)
    ok = (np.all(zz > MIN_DEPTH_M, axis=1) & np.all(np.abs(uu) < big, axis=1)
          & np.all(np.abs(vv) < big, axis=1) & (uu.max(axis=1) >= 0) & (uu.min(axis=1) < w)
          & (vv.max(axis=1) >= 0) & (vv.min(axis=1) < h))
    uu, vv, zz = uu[ok], vv[ok], zz[ok]
    for pu, pv in zip(np.rint(uu).astype(np.int32), np.rint(vv).astype(np.int32)):
        cv2.fillConvexPoly(mask, cv2.convexHull(np.column_stack([pu, pv])), 255)
    return mask, np.column_stack([vv.min(axis=1), vv.max(axis=1), zz.min(axis=1)])


def _rectified_window(image_gray: np.ndarray, m1: np.ndarray, m2: np.ndarray,
                      rows: slice, x0: int, x1: int) -> tuple[np.ndarray, np.ndarray]:
    """The rectified image's rows ``rows``, columns x0..x1 (x0 may be negative: zeros
    there), and where its pixels' blocks lie inside the photo (not its black border)."""
    lo = max(0, x0)
    a1 = np.ascontiguousarray(m1[rows, lo:x1])
    a2 = np.ascontiguousarray(m2[rows, lo:x1])
    img = cv2.remap(image_gray, a1, a2, cv2.INTER_LINEAR)
    ones = np.full(image_gray.shape[:2], 255, np.uint8)
    inside = cv2.remap(ones, a1, a2, cv2.INTER_NEAREST)
    if x0 < 0:
        img = cv2.copyMakeBorder(img, 0, 0, -x0, 0, cv2.BORDER_CONSTANT, value=0)
        inside = cv2.copyMakeBorder(inside, 0, 0, -x0, 0, cv2.BORDER_CONSTANT, value=0)
    block = np.ones((SGBM_BLOCK_PX, SGBM_BLOCK_PX), np.uint8)
    return img, cv2.erode(inside, block, borderValue=0) > 0


def _bands(grown: np.ndarray, stretches: np.ndarray, fb_px_m: float, z_min_m: float
           ) -> list[tuple[int, int, int, int, int]]:
    """The bands (row from, row to, column from, column to, disparities) the corridor's
    projection ``grown`` is matched in: rows in units of BAND_ROWS // 4, joined into
    bands where one band costs less than two (SGBM's cost: its window's pixels, with
    BAND_MARGIN_PX rows on either side and the search's columns on the left, times its
    disparities). A band's disparities reach its nearest corridor stretch's (no nearer
    than ``z_min_m``) less NEAR_MARGIN, from infinity."""
    h = grown.shape[0]
    unit = max(1, BAND_ROWS // 4)
    units = []
    for r0 in range(0, h, unit):
        r1 = min(r0 + unit, h)
        cols = np.nonzero(grown[r0:r1].any(axis=0))[0]
        if not len(cols):
            continue
        near = ((stretches[:, 1] >= r0 - MASK_MARGIN_PX)
                & (stretches[:, 0] < r1 + MASK_MARGIN_PX))
        z = float(stretches[near, 2].min()) if near.any() else float(stretches[:, 2].min())
        z = max(z, z_min_m) * (1 - NEAR_MARGIN)
        units.append((r0, r1, int(cols[0]), int(cols[-1]) + 1,
                      max(16, math.ceil(fb_px_m / z / 16.0) * 16)))
    if not units:
        return []

    def cost(i: int, j: int) -> float:  # units i..j-1 as one band (contiguous rows only)
        r0, r1 = units[i][0], units[j - 1][1]
        if r1 - r0 != sum(u[1] - u[0] for u in units[i:j]):
            return math.inf
        c0 = min(u[2] for u in units[i:j])
        c1 = max(u[3] for u in units[i:j])
        nd = max(u[4] for u in units[i:j])
        rows = min(h, r1 + BAND_MARGIN_PX) - max(0, r0 - BAND_MARGIN_PX)
        return float(rows * (c1 - c0 + nd) * nd)

    n = len(units)
    best, cut = [0.0] + [math.inf] * n, [0] * (n + 1)
    for j in range(1, n + 1):
        for i in range(j - 1, -1, -1):
            c = best[i] + cost(i, j)
            if c < best[j]:
                best[j], cut[j] = c, i
            if not math.isfinite(cost(i, j)):
                break
    out, j = [], n
    while j > 0:
        i = cut[j]
        out.append((units[i][0], units[j - 1][1], min(u[2] for u in units[i:j]),
                    max(u[3] for u in units[i:j]), max(u[4] for u in units[i:j])))
        j = i
    return out[::-1]


def match_pair(a: int, b: int, images: dict, Rw: dict, cw: dict, K: np.ndarray,
               D: np.ndarray, size: tuple[int, int], corr: Corridor,
               wires: list[np.ndarray], camera_px: float = 0.0) -> PairPoints | str:
    """SGBM on the rectified pair (a, b) over the corridor under the wires (its bands,
    above): its points in the corridor, or why the pair was skipped. ``images``: the
    photos in grey. ``camera_px``: the cameras' part of the disparity's sigma at ``size``
    (their poses' error, as the SfM's reprojection error: ``cameras_disparity_px``)."""
    rect = _rectify(a, b, Rw, cw, K, D, size)
    if rect is None:  # a vertical pair: the images' columns
        return f"photos {a}/{b}: their baseline runs along the image's height"
    a, b, r1, r2, P1, P2, Q, base = rect
    box = corr.sections().reshape(-1, 3)
    corners = box[_visible(box, Rw[a], cw[a], K, size)]
    depth = (corners - cw[a]) @ Rw[a][:, 2]
    depth = depth[depth > 0]
    if len(depth) < 10:
        return f"photos {a}/{b}: the corridor under the wires is out of view"
    # the corridor's volume in view (its nearest corner at the wires' height -30 %, its
    # farthest on the ground +30 %), within the depths this pair measures: nearer
    # than B / MAX_BASE_RATIO the views differ too much, beyond Z_far = sqrt(B f
    # sigma_Z / sigma_d) its depth sigma exceeds TARGET_SIGMA_M (other pairs serve)
    f0 = float(K[0, 0])
    z_far = math.sqrt(base * f0 * TARGET_SIGMA_M / DISPARITY_SIGMA_PX)
    z_near = base / MAX_BASE_RATIO
    nearest = max(np.percentile(depth, 1), z_near) * (1 - DEPTH_MARGIN)
    farthest = min(np.percentile(depth, 99), z_far) * (1 + DEPTH_MARGIN)
    if farthest <= nearest:
        return f"photos {a}/{b}: no part of the corridor at depths it measures"
    # the corridor's own span decides the size
    span_px = float(P1[0, 0]) * base * (1 / nearest - 1 / farthest)
    Kp, sizep = K, size
    if span_px > MAX_DISPARITIES:  # a wide baseline over deep ground: match smaller
        k = MAX_DISPARITIES / span_px
        Kp = K.copy()
        Kp[:2] *= k
        sizep = (round(size[0] * k), round(size[1] * k))
        a, b, r1, r2, P1, P2, Q, base = _rectify(a, b, Rw, cw, Kp, D, sizep)
    f_rect = float(P1[0, 0])
    core, stretches = corridor_in_image(corr, Rw[a], cw[a], r1, P1, sizep)
    if not core.any():
        return f"photos {a}/{b}: the corridor under the wires is out of view"
    grown = cv2.dilate(core, np.ones((2 * MASK_MARGIN_PX + 1,) * 2, np.uint8))
    gray, maps = {}, {}
    for s, rr, PP in ((a, r1, P1), (b, r2, P2)):
        img = images[s]
        if img.shape[1] != sizep[0]:
            img = cv2.resize(img, sizep, interpolation=cv2.INTER_AREA)
        gray[s] = img
        maps[s] = cv2.initUndistortRectifyMap(Kp, D, rr, PP, sizep, cv2.CV_32FC1)
    h, w = core.shape
    disp = np.full((h, w), -1.0, np.float32)
    searched = np.zeros((h, w), np.float32)  # each pixel's search's near end (disparity)
    for r0, r1_, c0, c1, num_d in _bands(grown, stretches, f_rect * base,
                                         base / MAX_BASE_RATIO):
        y0, y1 = max(0, r0 - BAND_MARGIN_PX), min(h, r1_ + BAND_MARGIN_PX)
        x0 = c0 - num_d
        left, in_l = _rectified_window(gray[a], *maps[a], slice(y0, y1), x0, c1)
        right, in_r = _rectified_window(gray[b], *maps[b], slice(y0, y1), x0, c1)
        sgbm = cv2.StereoSGBM_create(minDisparity=0, numDisparities=num_d,
                                     blockSize=SGBM_BLOCK_PX,
                                     P1=8 * 25, P2=32 * 25, uniquenessRatio=10,
                                     speckleWindowSize=100, speckleRange=2,
                                     disp12MaxDiff=1, mode=SGBM_MODE)
        d = sgbm.compute(left, right).astype(np.float32) / 16.0
        # a match is none where either block is off its photo: the left pixel's, or
        # the right one's it matched (the rectification's black border, whose edges
        # match one another: random-22, a stripe of made-up points in every pair)
        xr = np.rint(np.arange(d.shape[1], dtype=np.float32)[None, :] - d).astype(np.int32)
        ok = in_l & (xr >= 0) & (xr < d.shape[1])
        ok &= np.take_along_axis(in_r, np.clip(xr, 0, d.shape[1] - 1), axis=1)
        d[~ok] = -1.0
        disp[r0:r1_, c0:c1] = d[r0 - y0:r1_ - y0, num_d:]
        searched[r0:r1_, c0:c1] = num_d
    # the points: only the pixels the corridor covers (its projection), in the box the
    # bands span
    rows_in = np.nonzero(grown.any(axis=1))[0]
    R0, R1 = int(rows_in[0]), int(rows_in[-1]) + 1
    cols_in = np.nonzero(grown.any(axis=0))[0]
    C0, C1 = int(cols_in[0]), int(cols_in[-1]) + 1
    dc = disp[R0:R1, C0:C1]
    hidden, silhouette = hidden_depth_m(dc, 0.0, f_rect, base)
    # a best match at either end of the search is where the cost was still falling:
    # what lies beyond the search pulled into it, made up nearer
    valid = ((dc > EDGE_OF_SEARCH_PX) & (dc < searched[R0:R1, C0:C1] - 1 - EDGE_OF_SEARCH_PX)
             & (core[R0:R1, C0:C1] > 0))
    vv, uu = np.nonzero(valid)
    dd = dc[vv, uu].astype(np.float64)
    # Q (stereoRectify's, zero disparity at infinity): x = (u + Q03) / W, y = (v +
    # Q13) / W, z = Q23 / W with W = Q32 d + Q33
    inv_w = 1.0 / (Q[3, 2] * dd + Q[3, 3])
    xyz = np.empty((len(dd), 3))
    xyz[:, 0] = (uu + (C0 + Q[0, 3])) * inv_w
    xyz[:, 1] = (vv + (R0 + Q[1, 3])) * inv_w
    xyz[:, 2] = Q[2, 3] * inv_w
    to_enu = r1 @ Rw[a].T  # rectified camera -> enu (rows)
    enu = xyz @ to_enu + cw[a]
    fin = np.all(np.isfinite(enu), axis=1)
    # one point a VOXEL_M voxel (the first: the highest row's), in the corridor: the
    # rest only for these (a voxel holds ~50 pixels at 35 m and 1000 px focal length)
    first = np.nonzero(fin)[0][_voxel_index(enu[fin], VOXEL_M)]
    first = first[_corridor(enu[first], wires)]
    xyz, enu = xyz[first], enu[first]
    hidden, silhouette = hidden[vv[first], uu[first]], silhouette[vv[first], uu[first]]
    # the depth's sigma from the disparity's: Z^2 sigma_d / (f B); its vertical part
    # is what the clearance feels (the ray's vertical share)
    ray = enu - cw[a]
    rng = np.linalg.norm(xyz, axis=1)
    # the disparity's sigma: SGBM's own and the cameras' (their poses' error moves the
    # epipolar geometry: a pair's relative error in px, at this pair's matching size)
    sigma_d = math.hypot(DISPARITY_SIGMA_PX, camera_px * sizep[0] / size[0])
    sig_z = xyz[:, 2] ** 2 * sigma_d / (f_rect * base)
    sig_v = sig_z * np.abs(ray[:, 2]) / np.maximum(rng, 1e-9) * rng / np.maximum(
        xyz[:, 2], 1e-9)
    # under a silhouette SGBM's block straddles the object and what lies behind it: the
    # top found may be up to half a block under the true one (random-22: crown tops
    # 0.3-0.6 m low), its vertical sigma at least that
    sig_v = np.where(silhouette, np.hypot(sig_v, 0.5 * SGBM_BLOCK_PX * xyz[:, 2] / f_rect),
                     sig_v)
    # what may hide behind the point, away from the camera (horizontal)
    away = ray * [1.0, 1.0, 0.0]
    away /= np.maximum(np.linalg.norm(away, axis=1, keepdims=True), 1e-9)
    behind = away * hidden[:, None]
    return PairPoints((a, b), enu, sig_v, disp, behind)


def cameras_disparity_px(rec, scale: float) -> float:
    """The cameras' part of a pair's disparity sigma (px, at the matching ``scale``): the
    refined cameras' reprojection error (rms of each photo's observations,
    ``metrics["eps_P_final_px"]``) in both photos of the pair, sqrt(2) of it. 0 where
    the run has none (the true cameras of a test)."""
    eps = (getattr(rec, "metrics", None) or {}).get("eps_P_final_px")
    return math.sqrt(2.0) * float(eps) * scale if eps is not None and np.isfinite(eps) else 0.0


def dense_surface(rec, max_pairs: int = MAX_PAIRS, keep_pairs: bool = False) -> DenseSurface:
    st, prob, cam = rec.solution.state, rec.problem, rec.camera
    wires = [w.points_enu for w in rec.wires]
    seqs = sorted(prob.seqs)
    scale = min(1.0, MATCH_WIDTH_PX / cam.width)
    size = (round(cam.width * scale), round(cam.height * scale))
    K = cam.K.copy()
    K[:2] *= scale
    D = np.asarray(cam.D, float)
    Rw = {s: st.R[prob.cam_index[s]] for s in seqs}  # camera -> enu
    cw = {s: st.c[prob.cam_index[s]] for s in seqs}
    sfm = rec.sfm_points if rec.sfm_points is not None else np.zeros((0, 3))
    corr = corridor(wires, sfm)
    pairs = choose_pairs(seqs, Rw, cw, K, size, corr.levels(PAIR_LEVELS), max_pairs)
    wanted = {s for p in pairs for s in p}
    images = {}  # in grey at the matching size (a pair matched smaller resizes it)
    for p in FlightLog.open(rec.log_path).iter_photos():
        if p.seq in wanted:
            img = cv2.cvtColor(p.decode(), cv2.COLOR_BGR2GRAY)
            images[p.seq] = cv2.resize(img, size, interpolation=cv2.INTER_AREA) if (
                img.shape[1] != size[0]) else img
    camera_px = cameras_disparity_px(rec, scale)
    out, out_seqs, out_attrs, skipped, kept = [], [], [], [], []
    for a, b in pairs:
        got = match_pair(a, b, images, Rw, cw, K, D, size, corr, wires, camera_px)
        if isinstance(got, str):
            skipped.append(got)
            continue
        if keep_pairs:
            kept.append(PairPoints(got.seqs, got.points_enu, got.sigma_m, None,
                                   got.behind_enu_m))
        out.append(got.points_enu)
        out_attrs.append(np.column_stack([got.sigma_m, got.behind_enu_m]))
        out_seqs.append(got.seqs)
    pts, photos, attrs = _seen_by_two_pairs(out, out_seqs, out_attrs)
    from .supports import line_model

    # the supports the wires' ends and the points show (supports.py), their columns out
    sup = line_model(list(rec.wires), np.vstack([sfm, pts])).supports
    keep = _not_wires_or_supports(
        pts, list(rec.wires), attrs[:, 0], np.array([cw[s] for s in seqs]), float(K[0, 0]),
        camera_px / math.sqrt(2.0), np.array([x.position_enu_m for x in sup]).reshape(-1, 3))
    pts, photos, attrs = pts[keep], photos[keep], attrs[keep]
    keep = _surface_only(pts)
    return DenseSurface(pts[keep], len(out), skipped, photos[keep], out_seqs,
                        attrs[keep, 0], attrs[keep, 1:4], kept)
