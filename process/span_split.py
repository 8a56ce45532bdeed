"""A corridor cut into span jobs along the flight path, and their wires joined again.

A corridor flight follows the line; its photos' pose priors, in time order, give the
path and an along-track coordinate (metres along it, :class:`AlongTrack`), which
follows the path round an angle pylon. The photos are cut into contiguous groups of
equal size along it (:func:`plan_cuts`); each job also gets ``overlap`` photos of
each neighbour, so the line near a cut is seen by as many photos in both jobs as in
one. A wire crossing a cut is then reconstructed in both jobs: the job whose side of
the cut a point lies on keeps it, and the two parts, found to be one wire where they
overlap, are joined and one catenary is fitted to the whole (:func:`join_wires`).

Why not cut at the supports: a support is where the conductors end, but the wire
detector rarely ends a curve there. On the simulated corridor (30 photos, 5 lattice
pylons) the rays through the curve ends met within 4 m of a pylon top only 0-4 times
per pylon, against hundreds of meetings elsewhere (fence and road ends, curves broken
by clutter); a vote over bearings from the path was no better. A cut anywhere and a
join works on any corridor, with or without supports in view.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

from . import wire_fit


@dataclass(frozen=True)
class AlongTrack:
    """The flight path (horizontal prior positions in time order) and the coordinate
    along it (metres)."""

    xy: np.ndarray  # (N, 2) path vertices, enu
    s_m: np.ndarray  # (N,) arc length at each vertex

    @classmethod
    def from_positions(cls, positions_enu_m: np.ndarray) -> AlongTrack:
        xy = np.asarray(positions_enu_m, float)[:, :2]
        keep = [0]  # a hover (photos at one place) adds no path
        for i in range(1, len(xy)):
            if np.linalg.norm(xy[i] - xy[keep[-1]]) > 0.5:
                keep.append(i)
        xy = xy[keep]
        if len(xy) < 2:
            raise ValueError("the photos were all taken at one place")
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        return cls(xy, s)

    @property
    def length_m(self) -> float:
        return float(self.s_m[-1])

    def locate(self, points_xy: np.ndarray) -> np.ndarray:
        """The along-track coordinate (m) of each point, from its nearest path segment;
        the first and last segments run on past the path's ends."""
        p = np.atleast_2d(np.asarray(points_xy, float))[:, :2]
        a, b = self.xy[:-1], self.xy[1:]
        seg = b - a
        seg_len = np.linalg.norm(seg, axis=1)
        t = np.einsum("nkd,kd->nk", p[:, None, :] - a[None], seg) / seg_len**2
        idx = np.arange(len(seg))
        t = np.clip(t, np.where(idx == 0, -np.inf, 0.0),
                    np.where(idx == len(seg) - 1, np.inf, 1.0))
        foot = a[None] + t[..., None] * seg[None]
        k = np.argmin(np.linalg.norm(p[:, None, :] - foot, axis=2), axis=1)
        n = np.arange(len(p))
        return self.s_m[k] + t[n, k] * seg_len[k]


@dataclass(frozen=True)
class Cuts:
    track: AlongTrack
    bounds: list[tuple[float, float]]  # each job's along-track interval (open ends: inf)
    photos: list[list[int]]  # each job's photos (its own and the overlap)
    own: list[list[int]]  # each job's own photos (not its neighbours')


def plan_cuts(positions_enu_m: dict[int, np.ndarray], jobs: int, overlap: int) -> Cuts:
    """``jobs`` contiguous groups of photos along the path, each with ``overlap``
    photos of each neighbour; the cut between two groups half-way between their
    nearest photos."""
    order = sorted(positions_enu_m)  # the log's seq: time order
    track = AlongTrack.from_positions(np.array([positions_enu_m[s] for s in order]))
    s = track.locate(np.array([positions_enu_m[q] for q in order]))
    by_s = [order[i] for i in np.argsort(s, kind="stable")]
    s_sorted = np.sort(s)
    jobs = max(1, min(jobs, len(order)))
    groups = np.array_split(np.arange(len(by_s)), jobs)
    cuts = [0.5 * (s_sorted[g[-1]] + s_sorted[g[-1] + 1]) for g in groups[:-1]]
    edges = [-np.inf, *cuts, np.inf]
    photos = [sorted(by_s[max(0, g[0] - overlap): g[-1] + 1 + overlap]) for g in groups]
    own = [sorted(by_s[g[0]: g[-1] + 1]) for g in groups]
    return Cuts(track, list(itertools.pairwise(edges)), photos, own)


def _ordered(points: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    k = np.argsort(s)
    return points[k], s[k]


def _median_gap_m(a: np.ndarray, b: np.ndarray) -> float:
    """Median distance from each point of ``b`` to the nearest point of ``a``."""
    d = np.linalg.norm(b[:, None, :] - a[None], axis=2).min(axis=1)
    return float(np.median(d))


def same_wire_m(wires: list[np.ndarray]) -> float:
    """How close two parts must run to be one wire: half the closest two different
    wires of one job run (their median gap), at most 1 m (a circuit's conductors
    hang >= 0.6 m apart; drone-3wire's 3 m, the corridor's 3 m)."""
    gaps = [_median_gap_m(a, b) for i, a in enumerate(wires) for b in wires[i + 1:]]
    return min([1.0] + [0.5 * g for g in gaps if g > 0])


def fit_catenary(points_enu_m: np.ndarray) -> dict | None:
    """A wire's vertical plane (least squares through its points in plan view) and
    the catenary fitted to them in it, in the contract's form."""
    p = np.asarray(points_enu_m, float)
    if len(p) < 5:
        return None
    c = p[:, :2].mean(axis=0)
    _, _, vt = np.linalg.svd(p[:, :2] - c)
    t = vt[0]
    normal = np.array([-t[1], t[0]])
    s = (p[:, :2] - c) @ t
    z = p[:, 2]
    # the one catenary fit of the chain (robust, judged: None when no wire hangs so)
    cat = wire_fit.fit_catenary(s, z, np.ones_like(s))
    if cat is None:
        return None

    def at(si):
        return [float(v) for v in (*(c + si * t), cat.z(si))]

    s1, s2 = float(s.min()), float(s.max())
    return {"plane": {"normal_enu": [float(normal[0]), float(normal[1]), 0.0],
                      "offset_m": float(normal @ c)},
            "catenary": {"a_m": float(cat.a_m), "vertex_enu_m": at(cat.s0_m),
                         "span_start_enu_m": at(s1), "span_end_enu_m": at(s2),
                         "sag_m": float(cat.sag_m(s1, s2)),
                         "rms_m": float(np.sqrt(np.mean((cat.z(s) - z) ** 2)))}}


def join_wires(per_job: list[list[dict]], cuts: Cuts) -> list[dict]:
    """The jobs' wires (reconstruction.json wires, each job's list) as one list: each
    job keeps the points on its side of the cuts; parts of one wire on both sides of a
    cut (within :func:`same_wire_m` of each other where both jobs saw them) are joined
    (each part's points on its side, and those of a stretch only it saw) and fitted
    again. Each wire gains ``spans``: the jobs it came from."""
    pieces = []  # [job, full points, s of them, wire]
    for k, wires in enumerate(per_job):
        for w in wires:
            pts = np.asarray(w["points_enu_m"], float)
            pts, s = _ordered(pts, cuts.track.locate(pts[:, :2]))
            pieces.append([k, pts, s, w])
    joined: list[list] = []  # each: list of pieces
    open_ends: dict[int, list] = {}  # job -> chains whose last piece is that job's
    for k in range(len(per_job)):
        mine = [p for p in pieces if p[0] == k]
        tol = same_wire_m([p[1] for p in mine]) if mine else 1.0
        nxt = {}
        for p in mine:
            best = None
            for chain in open_ends.get(k - 1, []):
                q = chain[-1]  # where both parts were seen
                lo, hi = max(q[2][0], p[2][0]), min(q[2][-1], p[2][-1])
                a = q[1][(q[2] >= lo) & (q[2] <= hi)]
                b = p[1][(p[2] >= lo) & (p[2] <= hi)]
                if len(a) >= 2 and len(b) >= 2:
                    g = _median_gap_m(a, b)
                    if g <= tol and (best is None or g < best[0]):
                        best = (g, chain)
            if best is not None:  # taken: no other part of this job joins it
                chain = best[1]
                chain.append(p)
                open_ends[k - 1] = [c for c in open_ends[k - 1] if c is not chain]
            else:
                chain = [p]
                joined.append(chain)
            nxt.setdefault(k, []).append(chain)
        open_ends.update(nxt)
    out = []
    for chain in joined:
        parts = []
        for k, pts, s, _w in chain:  # on its side of the cuts, or seen by it alone
            lo, hi = cuts.bounds[k]
            others = [(q[2][0], q[2][-1]) for q in chain if q[0] != k]
            alone = np.all([(s < a) | (s > b) for a, b in others], axis=0) if others \
                else np.zeros(len(s), bool)
            parts.append(pts[((s >= lo) & (s < hi)) | alone])
        # a part that adds nothing (a neighbour's short view of the wire) is no part of it
        chain = [q for q, part in zip(chain, parts, strict=True) if len(part)]
        parts = [part for part in parts if len(part)]
        if len(chain) == 1:
            parts = [chain[0][1]]  # one job's wire as it gave it
        pts = np.vstack(parts) if parts else np.zeros((0, 3))
        if len(pts) < 2:
            continue  # all of it on the neighbour's side: the neighbour has it
        pts, _ = _ordered(pts, cuts.track.locate(pts[:, :2]))
        if not chain:
            continue
        base = max(chain, key=lambda p: len(p[1]))[3]
        w = dict(base, points_enu_m=[[round(float(v), 3) for v in q] for q in pts],
                 spans=[p[0] for p in chain],
                 support_images=sorted({s for p in chain for s in p[3]["support_images"]}))
        if len(chain) > 1:
            refit = fit_catenary(pts)
            w.update(refit or {"catenary": None})
            w["joined"] = (f"joined from span jobs {', '.join(str(p[0]) for p in chain)}; "
                           "plane and catenary fitted again to the joined points")
        out.append(w)
    return out
