"""The default segmentation: multi-scale ridge detection, then curve grouping.

1. Thin-line response from the Hessian of the Gaussian-smoothed photo at a
   few scales (dark and bright lines alike), with the line's normal and scale.
2. Non-maximum suppression across the line gives sub-pixel centre points.
3. Hysteresis thresholds relative to the photo's own response statistics.
4. Centre points link into segments only with neighbours of the same
   polarity and a similar direction (so crossing wires stay apart).
5. Segments grow into wires: a seed collects collinear segments along a
   smooth low-order curve across gaps and crossings, in any direction.
6. A wire must look like one: long, smooth, well covered along its extent.

Runs on the CPU with numpy, OpenCV and scipy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .wires2d import Wire2D, Wires2D, border_ends, normals_of

CANDIDATES_PER_WIRE = 2  # the classifier sees up to twice as many curves as are reported


@dataclass(frozen=True)
class RidgeConfig:
    sigmas_px: tuple[float, ...] = (1.0, 1.6, 2.6)
    polarity: str = "both"  # "both", "dark" (wire darker than background) or "bright"
    # hysteresis, over the candidate centre points: 85/97 was chosen by the nested
    # cross-validation of bench/segmentation.py --detector-cv (PLDM, mendeley-pl, TTPLA and
    # simulator renders of seeds < 1000): picked in 4 of 5 outer folds over 90/98 (the
    # earlier hand-set value) and 93/99, inner objective 0.843-0.865 vs 0.828-0.850
    low_percentile: float = 85.0
    high_percentile: float = 97.0
    link_angle_deg: float = 25.0  # neighbours link only if their directions agree
    min_segment_px: float = 12.0
    group_angle_deg: float = 8.0
    group_distance_px: float = 3.0  # a segment joins a curve within this distance (at 1000 px)
    max_gap_frac: float = 0.15  # of the photo's diagonal
    # a candidate spans at least this much of the diagonal: 0.15 found 42 of TTPLA's 53
    # development-fold cables against 34 at 0.25 (the classifier rejects what it adds)
    min_length_frac: float = 0.15
    # False: every candidate spans min_length_frac of the diagonal. True: a curve with an
    # end at the frame's border (within the widest ridge kernel's reach, 3 x its sigma,
    # where the response is cut by the frame) was cut by the frame, and spans
    # min_length_frac of its straight line's run across the frame instead (a vertical stub
    # from the top edge of a 16:9 photo: 0.15 x 0.49 of the diagonal). Measured, not
    # shipped: see bench/segmentation.py --ridge border_chord_length=True
    border_chord_length: bool = False
    # with border_chord_length: a curve shorter than min_length_frac of the diagonal is
    # kept only if its other end runs into something wider than it and at least its own
    # contrast off the background (an insulator, a pole: where a cable from the frame's
    # edge ends), not into background (a painted bay line ends on asphalt). Not shipped:
    # dev run (5-fold held back) TTPLA 50/66, 17 off (border_chord_length alone 52/66, 18
    # off; shipped 50/66, 16 off); of the 4 cables border_chord_length brings onto a
    # candidate it keeps 1 (TTPLA stubs stop short of their insulator at 1600 px)
    border_stub_at_obstacle: bool = False
    min_coverage: float = 0.35  # detected length over extent
    max_residual_px: float = 1.5
    max_wires: int = 40
    # reported curves: calibrated probability of a wire (the classifier's) at least this;
    # with no classifier file, the heuristic score at least this
    min_confidence: float = 0.5
    candidate_min_score: float = 0.01  # heuristic score a curve needs to be classified
    # the classical fallback (no classifier): the heuristic score and length it reports at
    fallback_min_score: float = 0.11
    fallback_min_length_frac: float = 0.25
    classify: bool = True  # False: the heuristic score only (the classical fallback)
    single_polarity: bool = False  # True: wires of a photo share one polarity, drop the other
    detect_max_px: int = 1600  # larger photos: detect on a reduced copy, refine at full size
    # a centre point is a candidate if its response is high for the photo (percentiles of
    # the raw response) *or* high for its neighbourhood: the response over the local mean
    # response (clutter: grass, gravel, canopy), each point's say in that mean capped at
    # `noise_clip` x the photo's median response so that a wire (or its neighbours in a
    # bundle) does not raise its own background. Window: `noise_window_frac` of the
    # detection photo's diagonal. A sunlit wire over grass (TTPLA 06_5355) had 1-8 % of its
    # length above the raw 90th percentile, 78-86 % above the local one.
    noise_norm: bool = True
    noise_clip: float = 3.0
    noise_window_frac: float = 0.009  # 16 px at 1600x900
    refine_radius_px: float = 4.0  # full-size search either side of the reduced-size curve


@dataclass
class _Segment:
    pts: np.ndarray  # (N, 2) sub-pixel centre points
    strength: np.ndarray  # (N,)
    sigma: np.ndarray  # (N,)
    polarity: int
    direction: np.ndarray  # unit vector along the segment
    centre: np.ndarray
    length: float


def ridge_response(gray: np.ndarray, cfg: RidgeConfig
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Best response over scales: (strength, normal_x, normal_y, sigma), signed polarity.

    ``strength`` > 0 for bright lines and < 0 for dark ones.
    """
    img = gray.astype(np.float32)
    best = np.zeros_like(img)
    nx = np.zeros_like(img)
    ny = np.zeros_like(img)
    sig = np.zeros_like(img)
    for s in cfg.sigmas_px:
        g = cv2.GaussianBlur(img, (0, 0), s)
        hxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3)
        hyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3)
        hxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3)
        # eigenvalues half +- root; the one of larger magnitude ("big", the curvature across
        # the line) has the sign of `half`, and |big| - |small| = 2 min(|half|, root)
        half = 0.5 * (hxx + hyy)
        root = cv2.sqrt(0.25 * (hxx - hyy) ** 2 + hxy * hxy)
        sign_half = np.where(half >= 0, np.float32(1), np.float32(-1))
        big = half + sign_half * root
        signed = (-2.0 * s ** 1.5) * sign_half * np.minimum(np.abs(half), root)
        if cfg.polarity == "dark":
            np.minimum(signed, 0, out=signed)
        elif cfg.polarity == "bright":
            np.maximum(signed, 0, out=signed)
        better = np.abs(signed) > np.abs(best)
        # eigenvector of `big`: (big - hyy, hxy) or (hxy, big - hxx)
        ax = big - hyy
        bx = big - hxx
        use_a = ax * ax >= bx * bx  # |(ax, hxy)| >= |(hxy, bx)|
        vx = np.where(use_a, ax, hxy)
        vy = np.where(use_a, hxy, bx)
        norm = cv2.sqrt(vx * vx + vy * vy) + np.float32(1e-12)
        np.copyto(best, signed, where=better)
        np.copyto(nx, vx / norm, where=better)
        np.copyto(ny, vy / norm, where=better)
        sig[better] = s
    return best, nx, ny, sig


def _centre_points(resp: np.ndarray, nx: np.ndarray, ny: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Non-maximum suppression across the line; sub-pixel offset from a parabola fit."""
    h, w = resp.shape
    a = np.abs(resp)
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    plus = cv2.remap(a, xs + nx, ys + ny, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    minus = cv2.remap(a, xs - nx, ys - ny, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    keep = (a > plus) & (a >= minus) & (a > 0)
    iy, ix = np.nonzero(keep)
    c, p, m = a[iy, ix], plus[iy, ix], minus[iy, ix]
    denom = m - 2 * c + p
    delta = np.where(np.abs(denom) > 1e-12, 0.5 * (m - p) / denom, 0.0)
    delta = np.clip(delta, -0.5, 0.5)
    pts = np.column_stack([ix + delta * nx[iy, ix], iy + delta * ny[iy, ix]])
    return pts, iy, ix


def _link(iy: np.ndarray, ix: np.ndarray, nx: np.ndarray, ny: np.ndarray, sign: np.ndarray,
          shape: tuple[int, int], cos_max: float) -> np.ndarray:
    """Component label per centre point: 8-neighbours with the same sign and direction."""
    h, w = shape
    index = -np.ones(shape, np.int64)
    index[iy, ix] = np.arange(len(iy))
    rows, cols = [], []
    for dy, dx in ((0, 1), (1, -1), (1, 0), (1, 1)):
        y2, x2 = iy + dy, ix + dx
        ok = (y2 >= 0) & (y2 < h) & (x2 >= 0) & (x2 < w)
        j = np.full(len(iy), -1)
        j[ok] = index[y2[ok], x2[ok]]
        i = np.flatnonzero(j >= 0)
        j = j[i]
        same = (sign[i] == sign[j]) & (
            np.abs(nx[iy[i], ix[i]] * nx[iy[j], ix[j]] + ny[iy[i], ix[i]] * ny[iy[j], ix[j]])
            > cos_max)
        rows.append(i[same])
        cols.append(j[same])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r)), (r, c)), shape=(len(iy), len(iy)))
    return connected_components(graph, directed=False)[1]


def _segments(pts: np.ndarray, strength: np.ndarray, sigma: np.ndarray, sign: np.ndarray,
              labels: np.ndarray, cfg: RidgeConfig) -> list[_Segment]:
    order = np.argsort(labels, kind="stable")
    bounds = np.flatnonzero(np.diff(labels[order])) + 1
    out: list[_Segment] = []
    for group in np.split(order, bounds):
        _add_segment(group, pts, strength, sigma, sign, cfg, out, split=True)
    return out


def _add_segment(group: np.ndarray, pts: np.ndarray, strength: np.ndarray, sigma: np.ndarray,
                 sign: np.ndarray, cfg: RidgeConfig, out: list[_Segment], split: bool) -> None:
    """One linked component as a segment if it is thin and long. A long component too
    curved for one line (a clean sagging wire links end to end: 40 px of sag over 600 px
    is 140 px^2 of variance across it) is cut into pieces along its axis, each tested."""
    if len(group) < cfg.min_segment_px * 0.7:
        return
    p = pts[group]
    centre = p.mean(0)
    cov = np.cov((p - centre).T)
    vals, vecs = np.linalg.eigh(cov)
    direction = vecs[:, 1]
    along = (p - centre) @ direction
    length = float(along.max() - along.min())
    if length < cfg.min_segment_px:
        return
    if vals[0] > 4.0 + 0.02 * length:  # not thin and long
        pieces = int(length // (4 * cfg.min_segment_px))
        if split and pieces >= 2:
            cut = np.linspace(along.min(), along.max() + 1e-6, pieces + 1)
            for a, b in zip(cut[:-1], cut[1:]):
                _add_segment(group[(along >= a) & (along < b)], pts, strength, sigma, sign, cfg,
                             out, split=False)
        return
    out.append(_Segment(p, strength[group], sigma[group], int(np.sign(sign[group[0]])),
                        direction, centre, length))


def _median(a: np.ndarray) -> float:
    """``np.median`` of a short 1-D array, bit for bit, without its per-call overhead
    (``_grow`` takes ~10 000 of them per photo: 0.3-0.5 s of a 6000x4000 photo's ~1.5 s)."""
    s = np.sort(a)
    n = len(s)
    return float(s[n // 2]) if n % 2 else float(0.5 * (s[n // 2 - 1] + s[n // 2]))


def _fit(x: np.ndarray, y: np.ndarray, w: np.ndarray, deg: int) -> np.ndarray:
    deg = min(deg, max(0, len(np.unique(np.round(x))) - 1))
    return np.polyfit(x, y, deg, w=np.sqrt(w))


def _grow(segments: list[_Segment], diag: float, cfg: RidgeConfig) -> list[dict]:
    """Greedy curve growing: the longest free segment collects collinear ones."""
    order = sorted(range(len(segments)), key=lambda i: -segments[i].length)
    free = np.ones(len(segments), bool)
    cos_angle = np.cos(np.radians(cfg.group_angle_deg))
    dist_tol = cfg.group_distance_px * max(1.0, diag / 1000.0) ** 0.5
    max_gap = cfg.max_gap_frac * diag
    dirs = np.array([sg.direction for sg in segments]).reshape(-1, 2)
    pol = np.array([sg.polarity for sg in segments])
    # a quadratic over one photo turns the curve far less than this off its seed's direction:
    # segments beyond it are not even looked at (a speed-up only; the test below decides)
    cos_prefilter = np.cos(np.radians(40.0))
    curves = []
    for seed in order:
        if not free[seed]:
            continue
        free[seed] = False
        s0 = segments[seed]
        u = s0.direction
        v = np.array([-u[1], u[0]])
        origin = s0.centre
        members = [seed]
        changed = True
        while changed:
            changed = False
            pts = np.vstack([segments[i].pts for i in members])
            wts = np.concatenate([segments[i].strength for i in members])
            x = (pts - origin) @ u
            y = (pts - origin) @ v
            extent = x.max() - x.min()
            coef = _fit(x, y, np.abs(wts), 1 if extent < 0.1 * diag else 2)
            slope_dir = np.array([1.0, 0.0])
            near = np.flatnonzero(free & (pol == s0.polarity) & (np.abs(dirs @ u) >= cos_prefilter))
            for j in near:
                if not free[j]:
                    continue
                sj = segments[j]
                xj = (sj.pts - origin) @ u
                yj = (sj.pts - origin) @ v
                gap = max(0.0, xj.min() - x.max(), x.min() - xj.max())
                if gap > max_gap:
                    continue
                pred = np.polyval(coef, xj)
                if _median(np.abs(yj - pred)) > dist_tol + 0.03 * gap:
                    continue
                # direction of the curve where the segment is
                xm = _median(xj)
                slope = np.polyval(np.polyder(coef), xm) if len(coef) > 1 else 0.0
                slope_dir = np.array([1.0, slope]) / np.hypot(1.0, slope)
                dj = np.array([sj.direction @ u, sj.direction @ v])
                if abs(dj @ slope_dir) < cos_angle:
                    continue
                members.append(j)
                free[j] = False
                changed = True
        pts = np.vstack([segments[i].pts for i in members])
        curves.append({
            "pts": pts,
            "strength": np.concatenate([segments[i].strength for i in members]),
            "sigma": np.concatenate([segments[i].sigma for i in members]),
            "polarity": s0.polarity, "u": u, "v": v, "origin": origin,
        })
    return curves


def _curve_xy(curve: dict, u: np.ndarray, v: np.ndarray, origin: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    return (curve["pts"] - origin) @ u, (curve["pts"] - origin) @ v


def _merge_curves(curves: list[dict], diag: float, cfg: RidgeConfig) -> list[dict]:
    """Join pieces of one wire that growing left apart: same polarity, little overlap
    along the wire, and together still one smooth curve."""
    def extent(c: dict) -> float:
        x = (c["pts"] - c["origin"]) @ c["u"]
        return float(x.max() - x.min())

    curves = [c for c in curves if extent(c) >= 0.04 * diag]  # shorter ones never make a wire
    curves = sorted(curves, key=lambda c: -len(c["pts"]))
    merged = True
    while merged:
        merged = False
        for i in range(len(curves)):
            a = curves[i]
            xa, _ = _curve_xy(a, a["u"], a["v"], a["origin"])
            for j in range(i + 1, len(curves)):
                b = curves[j]
                if b["polarity"] != a["polarity"] or abs(b["u"] @ a["u"]) < 0.97:
                    continue
                xb, yb = _curve_xy(b, a["u"], a["v"], a["origin"])
                overlap = min(xa.max(), xb.max()) - max(xa.min(), xb.min())
                if overlap > 0.03 * min(xa.max() - xa.min(), xb.max() - xb.min()):
                    continue
                gap = -overlap
                if gap > cfg.max_gap_frac * diag * 2:
                    continue
                pts = np.vstack([a["pts"], b["pts"]])
                x = (pts - a["origin"]) @ a["u"]
                y = (pts - a["origin"]) @ a["v"]
                wts = np.abs(np.concatenate([a["strength"], b["strength"]]))
                coef = _fit(x, y, wts, 2)
                res = np.abs(y - np.polyval(coef, x))
                if np.sqrt(np.mean(res**2)) > cfg.max_residual_px or np.percentile(res, 95) > \
                        2 * cfg.max_residual_px:
                    continue
                curves[i] = {**a, "pts": pts,
                             "strength": np.concatenate([a["strength"], b["strength"]]),
                             "sigma": np.concatenate([a["sigma"], b["sigma"]])}
                del curves[j]
                merged = True
                break
            if merged:
                break
    return curves


def _to_wire(curve: dict, diag: float, thr: float, cfg: RidgeConfig, shape: tuple[int, int]
             ) -> Wire2D | None:
    u, v, origin = curve["u"], curve["v"], curve["origin"]
    x = (curve["pts"] - origin) @ u
    y = (curve["pts"] - origin) @ v
    strength = np.abs(curve["strength"])
    extent = float(x.max() - x.min())
    if extent < cfg.min_length_frac * _reach_px(x, origin, u, diag, cfg, shape):
        return None
    coef = _fit(x, y, strength, 2 if extent > 0.25 * diag else 1)
    resid = y - np.polyval(coef, x)
    for _ in range(2):  # drop points off the curve, refit
        keep = np.abs(resid) < max(2.5, 3 * np.median(np.abs(resid)) * 1.4826)
        x, y, strength = x[keep], y[keep], strength[keep]
        coef = _fit(x, y, strength, len(coef) - 1)
        resid = y - np.polyval(coef, x)
    rms = float(np.sqrt(np.mean(resid**2)))
    # coverage: distinct 1 px bins along the curve that have a centre point
    bins = np.unique(np.round(x).astype(int))
    coverage = len(bins) / max(1.0, extent)
    if coverage < cfg.min_coverage or rms > cfg.max_residual_px:
        return None
    extra = {"coverage": float(min(coverage, 1.0)), "rms_px": rms,
             "border_cut": bool(extent < cfg.min_length_frac * diag)}
    # ordered polyline: detected points averaged per 1 px bin, gaps filled by the fit
    xb = np.round(x).astype(int)
    lo, hi = xb.min(), xb.max()
    grid = np.arange(lo, hi + 1)
    sums = np.bincount(xb - lo, weights=y, minlength=len(grid))
    cnts = np.bincount(xb - lo, minlength=len(grid))
    ys = np.where(cnts > 0, sums / np.maximum(cnts, 1), np.polyval(coef, grid))
    pts = origin + np.outer(grid, u) + np.outer(ys, v)
    h, w = shape
    inside = (pts[:, 0] >= -0.5) & (pts[:, 0] <= w - 0.5) & (pts[:, 1] >= -0.5) & \
        (pts[:, 1] <= h - 0.5)
    pts = pts[inside]
    if len(pts) < 2:
        return None
    # how many of its two ends lie where the frame cuts the ridge kernel (3 x its widest
    # sigma from the border, as _reach_px): a cable crosses the frame or ends at its
    # support; a painted dash or a kerb's end lies inside the frame
    extra["border_ends"] = border_ends(pts, w, h, 3.0 * max(cfg.sigmas_px))
    contrast = float(np.median(strength) / max(thr, 1e-9))
    conf = float(np.clip(coverage, 0, 1) * min(1.0, extent / (0.5 * diag)) *
                 (1 - np.exp(-contrast / 2)) * np.exp(-rms / 2))
    width = float(max(1.0, 2 * np.sqrt(3) * np.median(curve["sigma"]) * 0.6))
    return Wire2D(0, pts, normals_of(pts), conf, width, int(curve["polarity"]), extra)


def _reach_px(x: np.ndarray, origin: np.ndarray, u: np.ndarray, diag: float,
              cfg: RidgeConfig, shape: tuple[int, int]) -> float:
    """The length a candidate's minimum is a fraction of: the diagonal, or (with
    ``border_chord_length``) for a curve with an end at the frame's border, its straight
    line's run across the frame (``seg_features._chord_in_image``)."""
    if not cfg.border_chord_length:
        return diag
    from .seg_features import _chord_in_image

    h, w = shape
    near = 3.0 * max(cfg.sigmas_px)
    ends = origin + np.outer([x.min(), x.max()], u)
    edge = np.minimum(np.minimum(ends[:, 0], w - 1 - ends[:, 0]),
                      np.minimum(ends[:, 1], h - 1 - ends[:, 1]))
    if edge.min() > near:
        return diag
    return min(diag, _chord_in_image(ends.mean(0), u, w, h))


def _ends_at_obstacle(gray: np.ndarray, wire: Wire2D, near_px: float) -> bool:
    """A curve with one end at the frame's border: does its other end run into an object
    wider than the curve that differs from the background at least as much as the curve
    does? Across the patch just beyond that end (5 offsets over the curve's two sides, the
    ``_two_sided`` reach) the median difference from the background beside the curve's
    last 4 widths, at its largest over the 2 reaches ahead, against the curve's own
    median contrast there. A cable that goes on unseen fills 1-2 of the 5 offsets only."""
    pts = wire.points_px
    h, w = gray.shape

    def edge(p: np.ndarray) -> float:
        return float(min(p[0], w - 1 - p[0], p[1], h - 1 - p[1]))

    e0, e1 = edge(pts[0]), edge(pts[-1])
    if min(e0, e1) > near_px or max(e0, e1) <= near_px:
        return False  # not cut by the frame at one end only
    seq = pts if e0 <= near_px else pts[::-1]  # from the border to the inner end
    wd = max(1.0, wire.width_px)
    off = wd / 2 + 2.5
    k = int(np.clip(4 * wd, 2, len(seq) - 1))
    t = seq[-1] - seq[-1 - k]
    t = t / max(float(np.linalg.norm(t)), 1e-9)
    n = np.array([-t[1], t[0]])
    g = gray.astype(np.float32)

    def at(q: np.ndarray) -> np.ndarray:
        q = q.astype(np.float32).reshape(1, -1, 2)
        return cv2.remap(g, q[..., 0], q[..., 1], cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).ravel()

    tail = seq[-1 - k:]
    left, right = at(tail - off * n), at(tail + off * n)
    background = 0.5 * (left + right)
    contrast = float(np.median(np.abs(at(tail) - background)))
    bg = float(np.median(background))
    steps = np.arange(1.0, 2 * off + 1.0)
    offsets = np.linspace(-off, off, 5)
    patch = seq[-1] + steps[:, None, None] * t + offsets[None, :, None] * n
    diff = np.abs(at(patch.reshape(-1, 2)) - bg).reshape(len(steps), len(offsets))
    return bool(np.median(diff, axis=1).max() >= max(contrast, 1e-3))


def _two_sided(gray: np.ndarray, wire: Wire2D) -> float:
    """How much the curve looks like a line rather than an edge: a wire differs from the
    background on *both* sides, an edge (a horizon, a field border) from one side only.
    1 for a symmetric line, towards 0 for a step."""
    off = wire.width_px / 2 + 2.5
    pts = wire.points_px[:: max(1, len(wire.points_px) // 400)]
    nrm = normals_of(pts, smooth=8)
    g = gray.astype(np.float32)

    def at(o: float) -> np.ndarray:
        q = (pts + o * nrm).astype(np.float32)
        return cv2.remap(g, q[:, 0].reshape(1, -1), q[:, 1].reshape(1, -1), cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_REPLICATE).ravel()

    c, left, right = at(0.0), at(-off), at(off)
    dl, dr = np.abs(c - left), np.abs(c - right)
    sym = np.minimum(dl, dr) / np.maximum(np.maximum(dl, dr), 1e-3)
    return float(np.clip(np.median(sym) * 1.5, 0.0, 1.0))


def _suppress_duplicates(wires: list[Wire2D], single_polarity: bool) -> list[Wire2D]:
    """Drop a wire that runs along a stronger one: a broken copy of it, or, of the other
    polarity, the dark gap between two bright wires (or the bright gap between dark ones).

    Curves of the photo's minority polarity lose against the majority.
    """
    from scipy.spatial import cKDTree

    weight = {1: 0.0, -1: 0.0}
    for wi in wires:
        weight[wi.polarity] += wi.confidence * wi.length_px
    major = 1 if weight[1] >= weight[-1] else -1
    if single_polarity:
        wires = [wi for wi in wires if wi.polarity == major]
    ranked = sorted(wires, key=lambda wi: (wi.polarity != major, -wi.confidence))
    kept: list[Wire2D] = []
    trees: list[cKDTree] = []
    for wi in ranked:
        dup = False
        for k, tree in zip(kept, trees):
            reach = max(wi.width_px, k.width_px) * (0.75 if k.polarity == wi.polarity else 3.0)
            d, _ = tree.query(wi.points_px, distance_upper_bound=50)
            if (d < max(2.0, reach)).mean() > 0.5:
                dup = True
                break
        if not dup:
            kept.append(wi)
            trees.append(cKDTree(wi.points_px))
    return sorted(kept, key=lambda wi: -wi.confidence)


def segment_ridge(gray: np.ndarray, cfg: RidgeConfig = RidgeConfig(),
                  color: np.ndarray | None = None) -> Wires2D:
    """Wires of one grey photo (``color``: the same photo in BGR, for the paint test).

    Photos larger than ``cfg.detect_max_px`` are searched on an area-reduced copy (which
    keeps a thin line's signal to noise) and each curve is then re-centred on the
    full-size photo. Each candidate curve is then measured (``seg_features``) and the
    classifier (``seg_confidence``) turns the measurements into the probability that
    it is a wire: its ``confidence``."""
    h, w = gray.shape
    scale = min(1.0, cfg.detect_max_px / max(h, w))
    if scale >= 1.0:
        wires = _detect(gray, cfg).wires
    else:
        small = cv2.resize(gray, (max(8, round(w * scale)), max(8, round(h * scale))),
                           interpolation=cv2.INTER_AREA)
        found = _detect(small, cfg)
        sx, sy = w / small.shape[1], h / small.shape[0]
        wires = []
        gray_f = gray.astype(np.float32) if found.wires else gray  # once, not per curve
        for wi in found.wires:
            pts = _resample((wi.points_px + 0.5) * [sx, sy] - 0.5, 2.0)
            pts, width = _refine(gray_f, pts, wi.polarity,
                                 cfg.refine_radius_px * 0.5 * (sx + sy) / 2 + 1.0)
            if len(pts) < 2:
                continue
            extra = {**wi.extra, "rms_px": wi.extra.get("rms_px", 0.0) * sx}
            wires.append(Wire2D(wi.id, pts, normals_of(pts), wi.confidence,
                                width if width > 0 else wi.width_px * sx, wi.polarity, extra))
    wires = _classify(gray, color, wires, cfg)
    wires.sort(key=lambda wi: float(np.median(wi.points_px[:, 1])))
    for i, wi in enumerate(wires):
        wi.id = i
    out = Wires2D(w, h, wires, len(wires), None, "default")
    out.strength = out.strength_map()
    return out


def _classify(gray: np.ndarray, color: np.ndarray | None, wires: list[Wire2D],
              cfg: RidgeConfig) -> list[Wire2D]:
    """Measure each candidate, set its confidence to the classifier's probability, keep
    those at ``cfg.min_confidence`` or more."""
    from .seg_confidence import load
    from .seg_features import curve_features

    model = load() if cfg.classify else None
    for wi in wires:
        wi.extra["heuristic"] = wi.confidence
        wi.extra["features"] = curve_features(gray, color, wi, wires, wi.extra)
    if model is not None and wires:
        prob = model.probability([wi.extra["features"] for wi in wires])
        for wi, p in zip(wires, prob):
            wi.confidence = float(p)
        kept = [wi for wi in wires if wi.confidence >= cfg.min_confidence]
    else:  # the classical fallback: the heuristic score, reported as before the classifier
        floor = min(cfg.min_confidence, cfg.fallback_min_score)
        min_len = cfg.fallback_min_length_frac * float(np.hypot(*gray.shape)) \
            if cfg.min_confidence > 0 else 0.0
        kept = [wi for wi in wires if wi.confidence >= floor and wi.length_px >= min_len]
    return _suppress_duplicates(sorted(kept, key=lambda wi: -wi.confidence),
                                cfg.single_polarity)[: cfg.max_wires]


def _resample(pts: np.ndarray, step: float) -> np.ndarray:
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= step:
        return pts
    t = np.arange(0.0, s[-1], step)
    return np.column_stack([np.interp(t, s, pts[:, 0]), np.interp(t, s, pts[:, 1])])


def _refine(gray: np.ndarray, pts: np.ndarray, polarity: int, radius: float
            ) -> tuple[np.ndarray, float]:
    """Re-centre a polyline on the full-size photo: the extremum of the smoothed intensity
    profile across the wire (sub-pixel), point by point; points with no clear extremum
    are dropped. Also returns the median width at half contrast."""
    normals = normals_of(pts, smooth=8)
    r = int(np.ceil(radius))
    offs = np.arange(-r - 3, r + 4, dtype=np.float32)
    xs = (pts[:, 0:1] + normals[:, 0:1] * offs[None, :]).astype(np.float32)
    ys = (pts[:, 1:2] + normals[:, 1:2] * offs[None, :]).astype(np.float32)
    prof = cv2.remap(gray if gray.dtype == np.float32 else gray.astype(np.float32), xs, ys,
                     cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)
    prof = cv2.GaussianBlur(prof, (0, 0), sigmaX=0.8, sigmaY=0.01)
    sig = prof * np.float32(1 if polarity > 0 else -1)  # the wire is the maximum of `sig`
    inner = slice(3, 3 + 2 * r + 1)
    k = np.argmax(sig[:, inner], axis=1) + 3
    rows = np.arange(len(pts))
    c, lft, rgt = sig[rows, k], sig[rows, k - 1], sig[rows, k + 1]
    denom = lft - 2 * c + rgt
    delta = np.divide(0.5 * (lft - rgt), denom, out=np.zeros_like(denom), where=denom < -1e-6)
    base = 0.5 * (sig[:, 0] + sig[:, -1])
    contrast = c - base
    noise = np.median(np.abs(np.diff(sig, axis=1)), axis=1) + 1e-3
    ok = (contrast > 3 * noise) & (np.abs(delta) <= 0.5)
    half = sig > (base + 0.5 * contrast)[:, None]
    width = float(np.median(half[ok].sum(axis=1))) if ok.any() else 0.0
    centre = offs[k] + delta
    out = pts + normals * centre[:, None]
    return out[ok], width


def _local_relative(abs_resp: np.ndarray, iy: np.ndarray, ix: np.ndarray, diag: float,
                    cfg: RidgeConfig) -> np.ndarray:
    """Each centre point's response over the mean response around it (see ``noise_norm``)."""
    med = float(np.median(abs_resp)) + 1e-9
    clipped = np.minimum(abs_resp, np.float32(cfg.noise_clip * med))
    local = cv2.GaussianBlur(clipped, (0, 0), max(1.0, cfg.noise_window_frac * diag))
    return abs_resp[iy, ix] / (local[iy, ix] + 0.5 * med)


def _detect(gray: np.ndarray, cfg: RidgeConfig) -> Wires2D:
    h, w = gray.shape
    diag = float(np.hypot(h, w))
    resp, nx, ny, sig = ridge_response(gray, cfg)
    pts, iy, ix = _centre_points(resp, nx, ny)
    strength = resp[iy, ix]
    mag = np.abs(strength)
    if len(mag) == 0:
        return Wires2D(w, h, [], 0, np.zeros((h, w), np.uint8), "default")
    low = np.percentile(mag, cfg.low_percentile)
    high = np.percentile(mag, cfg.high_percentile)
    cand = mag >= low
    is_strong = mag >= high
    if cfg.noise_norm:
        local = _local_relative(np.abs(resp), iy, ix, diag, cfg)
        cand |= local >= np.percentile(local, cfg.low_percentile)
        is_strong |= local >= np.percentile(local, cfg.high_percentile)
    is_strong = is_strong[cand]
    pts, iy, ix, strength, mag = pts[cand], iy[cand], ix[cand], strength[cand], mag[cand]
    labels = _link(iy, ix, nx, ny, np.sign(strength), (h, w),
                   np.cos(np.radians(cfg.link_angle_deg)))
    # hysteresis: a component needs at least one strong point
    strong = np.zeros(labels.max() + 1, bool)
    strong[labels[is_strong]] = True
    keep = strong[labels]
    segs = _segments(pts[keep], strength[keep], sig[iy[keep], ix[keep]], strength[keep],
                     labels[keep], cfg)
    curves = _merge_curves(_grow(segs, diag, cfg), diag, cfg)
    wires = [wi for c in curves if (wi := _to_wire(c, diag, high, cfg, (h, w))) is not None]
    for wi in wires:
        wi.confidence *= _two_sided(gray, wi)
    if cfg.border_stub_at_obstacle:
        near = 3.0 * max(cfg.sigmas_px)
        wires = [wi for wi in wires if not wi.extra.get("border_cut")
                 or _ends_at_obstacle(gray, wi, near)]
    wires = [wi for wi in wires if wi.confidence >= cfg.candidate_min_score]
    wires = _suppress_duplicates(sorted(wires, key=lambda wi: -wi.confidence),
                                 cfg.single_polarity)[: CANDIDATES_PER_WIRE * cfg.max_wires]
    # order top to bottom (perpendicular to their mean direction) for stable ids
    wires.sort(key=lambda wi: float(np.median(wi.points_px[:, 1])))
    for i, wi in enumerate(wires):
        wi.id = i
    out = Wires2D(w, h, wires, len(wires), None, "default")
    out.strength = out.strength_map()
    return out
