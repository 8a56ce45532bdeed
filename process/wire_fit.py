"""Per wire: its points on its plane, cleaned and merged, and the catenary fitted to them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from .catenary import Catenary
from .problem import Problem, State, Track, cast


@dataclass
class WireResult:
    track: int
    normal: np.ndarray  # (3,) horizontal unit normal of its plane
    offset_m: float  # n . p = offset
    along: np.ndarray  # (3,) the plane's horizontal axis s
    points_enu: np.ndarray  # (N, 3) ordered, <= spacing apart, where the photos saw it
    catenary: Catenary | None
    s_range: tuple[float, float]
    rms_m: float | None
    residual_px: float
    support: list[int]  # photo seqs
    inliers: int
    outliers: int

    def to_enu(self, s: np.ndarray, z: np.ndarray) -> np.ndarray:
        return (np.outer(s, self.along) + self.offset_m * self.normal
                + np.outer(z, [0.0, 0.0, 1.0]))

    @property
    def span_ends_enu(self) -> tuple[np.ndarray, np.ndarray]:
        s1, s2 = self.s_range
        z = self.catenary.z(np.array([s1, s2])) if self.catenary else np.array([np.nan] * 2)
        e = self.to_enu(np.array([s1, s2]), z)
        return e[0], e[1]

    @property
    def sag_m(self) -> float | None:
        return self.catenary.sag_m(*self.s_range) if self.catenary else None

    @property
    def vertex_enu(self) -> np.ndarray | None:
        if self.catenary is None:
            return None
        return self.to_enu(np.array([self.catenary.s0_m]), np.array([self.catenary.z0_m]))[0]


def parabola_catenary(s: np.ndarray, z: np.ndarray) -> Catenary:
    """A parabola through the points, read as a catenary (a start for the real fit); one
    straight or bent the wrong way becomes a very taut wire."""
    sm = float(np.mean(s))
    c2, c1, c0 = np.polyfit(s - sm, z, 2)
    c2 = max(c2, 1.0 / 4e4)
    return Catenary(float(1 / (2 * c2)), float(sm - c1 / (2 * c2)),
                    float(c0 - c1 ** 2 / (4 * c2)))


def fit_catenary(s: np.ndarray, z: np.ndarray, w: np.ndarray, start: Catenary | None = None
                 ) -> Catenary | None:
    """Robust least squares of ``z(s)`` (weights ``w`` turn metres into pixels)."""
    if len(s) < 6 or np.ptp(s) < 1e-3:
        return None
    if start is None:
        start = parabola_catenary(s, z)

    def f(x: np.ndarray) -> np.ndarray:
        a = np.exp(x[2])
        u = np.clip((s - x[0]) / a, -50, 50)
        return (z - (x[1] + a * (np.cosh(u) - 1))) / np.cosh(u) * w

    # A degenerate track (a lone straight edge: the lund photo set) runs a to 1e308 and
    # s0, z0 with it; numpy's overflow warnings from inside the solver reached the user's
    # terminal. Silenced here only: the result is judged below (a finite curve over the
    # seen stretch, not sharper than a > 0.05 x the stretch), so nothing is hidden.
    with np.errstate(all="ignore"):
        r = least_squares(f, [start.s0_m, start.z0_m, np.log(max(start.a_m, 1e-3))],
                          loss="soft_l1", f_scale=3.0)
        cat = Catenary(float(np.exp(r.x[2])), float(r.x[0]), float(r.x[1]))
        finite = bool(np.all(np.isfinite(cat.z(np.array([s.min(), s.max()])))))
    return cat if finite and cat.a_m > 0.05 * np.ptp(s) else None  # no wire hangs that way


def fit_wire(p: Problem, state: State, ti: int, start: Catenary | None = None,
             spacing_m: float = 0.5, outlier_px: float = 4.0) -> WireResult:
    track: Track = p.tracks[ti]
    idx = p.cam_index
    S, Z, W, who = [], [], [], []
    for cv in track.curves:
        sz, valid, delta = cast(state, idx[cv.seq], cv.rays, track.plane)
        S.append(sz[valid, 0])
        Z.append(sz[valid, 1])
        W.append(np.full(valid.sum(), p.camera.focal_px / max(delta, 1e-6)))
        who.append(np.full(valid.sum(), cv.seq))
    s, z, w, seq = (np.concatenate(v) for v in (S, Z, W, who))
    if len(s) < 2:  # no ray of it meets its plane
        return WireResult(ti, state.normal, float(state.offsets[track.plane]), state.along,
                          np.zeros((0, 3)), None, (0.0, 0.0), None, np.nan, [], 0, len(s))
    cat = fit_catenary(s, z, w, start)
    keep = np.ones(len(s), bool)
    if cat is not None:
        for _ in range(2):  # drop what lies off the curve, fit again
            res_px = np.abs(z - cat.z(s)) / np.cosh(np.clip((s - cat.s0_m) / cat.a_m, -50, 50)) * w
            keep = res_px < max(outlier_px, 3.0 * 1.4826 * float(np.median(res_px)))
            cat = fit_catenary(s[keep], z[keep], w[keep], cat) or cat
    if cat is None:
        keep = np.isfinite(z)
    ks, kz, kw = s[keep], z[keep], w[keep]
    lo, hi = (float(np.min(ks)), float(np.max(ks))) if len(ks) else (0.0, 0.0)
    n = max(2, int(np.ceil((hi - lo) / spacing_m)) + 1)
    grid = np.linspace(lo, hi, n)
    # each point: the median of the photos' points within half a spacing of it (centred,
    # or a sloping wire comes out shifted by half a bin), the catenary where none
    step = (hi - lo) / (n - 1) if hi > lo else 1.0
    bins = np.clip(np.rint((ks - lo) / step), 0, n - 1).astype(int)
    zg = cat.z(grid) if cat is not None else np.interp(grid, np.sort(ks), kz[np.argsort(ks)])
    order = np.argsort(bins)
    for b, grp in _groups(bins[order], order):
        zg[b] = np.median(kz[grp])
    rms_m = float(np.sqrt(np.mean((kz - cat.z(ks)) ** 2))) if cat is not None else None
    res_px = float(np.sqrt(np.mean(((kz - cat.z(ks)) * kw) ** 2))) if cat is not None else np.nan
    normal, along = state.normal, state.along
    off = float(state.offsets[track.plane])
    pts = np.outer(grid, along) + off * normal + np.outer(zg, [0.0, 0.0, 1.0])
    return WireResult(ti, normal, off, along, pts, cat, (lo, hi), rms_m, res_px,
                      sorted({int(v) for v in seq[keep]}), int(keep.sum()),
                      int((~keep).sum()))


def placed_wires(p: Problem, state: State, catenaries: list, warnings: list[str]
                 ) -> list[WireResult]:
    """Every track's wire on the solution (``fit_wire``); a track that places fewer than
    two points is left out and a wire without a catenary kept, each with a warning."""
    wires: list[WireResult] = []
    for ti in range(len(p.tracks)):
        wr = fit_wire(p, state, ti, catenaries[ti])
        if len(wr.points_enu) < 2:
            warnings.append(f"a wire seen in {p.tracks[ti].photos} photos could not "
                            f"be placed on its plane; left out")
            continue
        if wr.catenary is None:
            warnings.append(f"wire {len(wires)}: no catenary fits its points")
        wires.append(wr)
    return wires


def _groups(sorted_keys: np.ndarray, order: np.ndarray):
    if len(sorted_keys) == 0:
        return
    cuts = np.flatnonzero(np.diff(sorted_keys)) + 1
    for part in np.split(np.arange(len(sorted_keys)), cuts):
        yield int(sorted_keys[part[0]]), order[part]


def height_above_ground(points_enu: np.ndarray, ground_enu: np.ndarray | None,
                        radius_m: float = 15.0, nearest: int = 20) -> float | None:
    """Median height of a wire over the low SfM points near it; where none lie within
    ``radius_m``, over the ``nearest`` ones however far (a curve group placed 100 m
    beyond the photographed ground, 33 m under it, was kept for want of points near)."""
    if ground_enu is None or len(ground_enu) == 0 or len(points_enu) == 0:
        return None
    from scipy.spatial import cKDTree

    tree = cKDTree(ground_enu[:, :2])
    heights = []
    points_enu = points_enu[np.all(np.isfinite(points_enu), axis=1)]
    for pt in points_enu[:: max(1, len(points_enu) // 50)]:
        near = tree.query_ball_point(pt[:2], radius_m)
        if len(near) < 5:
            near = tree.query(pt[:2], min(nearest, len(ground_enu)))[1]
        heights.append(pt[2] - np.percentile(ground_enu[np.atleast_1d(near), 2], 10))
    return float(np.median(heights)) if heights else None
