"""Which curve in photo h is the same wire as which curve in photo k.

The paper associated wires across photos by hand. Here every curve is cast,
through the current camera poses, onto a sweep of vertical planes parallel to
the line (normal from Section IV-D: orthogonal to the line through the camera
centres). Two curves of one wire coincide on the plane that holds it; two
different wires coincide on no plane, because each lies on its own
interpretation plane through the camera path. For every pair of curves from
different photos the best agreement over the sweep (median distance in
pixels) is kept; curves are then grouped greedily, best pairs first, under two
rules: a group holds each photo once (or in pieces that do not overlap), and
every overlapping pair inside a group agrees. A group seen in one photo only
is not a wire we can place; a curve that would fit two groups nearly as well
is reported as ambiguous rather than guessed silently.

The plane offset of each group starts at the sweep's best agreement of its
pairs; the solvers refine it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from .camera_model import CameraModel, Pose
from .problem import Curve, State, cast
from .wires2d import Wires2D


@dataclass(frozen=True)
class AssociationConfig:
    sample_px: float = 6.0  # spacing of the sampled points of a curve (at 2400 px width)
    max_points: int = 250  # per curve
    sweep_steps: int = 48  # planes in the sweep (geometric spacing)
    sweep_near_m: float = 2.0
    agree_px: float = 6.0  # two curves of one wire agree within this at 2400 px (+ pose doubt)
    ambiguity_ratio: float = 1.5
    min_overlap: float = 0.15  # of the shorter curve, along the wire
    # a curve is cut where its points jump further than this (at 2400 px width): the
    # segmentation bridges gaps, and on handheld-6wire it bridged from one wire through
    # clutter onto the next (gaps of 130-230 px at 6000 px); each piece is associated alone
    split_gap_px: float = 40.0


@dataclass
class Association:
    groups: list[list[Curve]]
    offsets: list[float]  # starting plane offset per group (m)
    phi: float
    rejected: list[Curve] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    # (curve, its group, the other group, px to its own, px to the other)
    ambiguous: list[tuple[Curve, int, int, float, float]] = field(default_factory=list)

    def ambiguity_warnings(self, kept: set[int]) -> list[str]:
        """In words, for the groups that were kept as wires."""
        return [f"photo {cv.seq}: curve {cv.wire2d_id} fits wire {kept_index[g]} and wire "
                f"{kept_index[h]} almost equally ({own:.1f} px vs {other:.1f} px); "
                f"kept with the closer"
                for kept_index in [{g: i for i, g in enumerate(sorted(kept))}]
                for cv, g, h, own, other in self.ambiguous if g in kept and h in kept]


def sample_curves(segs: dict[int, Wires2D], camera: CameraModel, cfg: AssociationConfig
                  ) -> list[Curve]:
    step = cfg.sample_px * camera.width / 2400.0
    gap = cfg.split_gap_px * camera.width / 2400.0
    curves = []
    for seq, wires in sorted(segs.items()):
        for w in wires.wires:
            for pts in _pieces(np.asarray(w.points_px, float), gap):
                curves.append(_sampled(seq, w.id, pts, step, camera, cfg.max_points))
    return curves


def _pieces(pts: np.ndarray, gap: float) -> list[np.ndarray]:
    """The runs of a curve between jumps longer than ``gap`` (runs of one point dropped)."""
    cuts = np.flatnonzero(np.linalg.norm(np.diff(pts, axis=0), axis=1) > gap) + 1
    return [p for p in np.split(pts, cuts) if len(p) >= 2]


def _sampled(seq: int, wire_id: int, pts: np.ndarray, step: float, camera: CameraModel,
             max_points: int) -> Curve:
    """Points every ``step`` px along the curve, and their rays."""
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    at = np.linspace(0.0, arc[-1], int(np.clip(arc[-1] / step, 2, max_points)))
    px = np.column_stack([np.interp(at, arc, pts[:, 0]), np.interp(at, arc, pts[:, 1])])
    xy = camera.undistort_pixels(px)
    return Curve(seq, wire_id, px, np.column_stack([xy, np.ones(len(xy))]))


def initial_normal(poses: list[Pose]) -> float:
    """Azimuth (rad) of the planes' normal: orthogonal to the line through the camera
    centres (Section IV-D), pointing the way the cameras look."""
    c = np.array([p.position_enu_m[:2] for p in poses])
    look = np.mean([p.R_enu_camera[:2, 2] for p in poses], axis=0)
    if len(c) >= 2 and np.ptp(c, axis=0).max() > 1.0:
        _, _, vt = np.linalg.svd(c - c.mean(axis=0))
        n = np.array([-vt[0, 1], vt[0, 0]])
    else:  # the photos were taken from one spot: face the way they look
        n = look / max(np.linalg.norm(look), 1e-9)
    if n @ look < 0:
        n = -n
    return float(np.arctan2(n[1], n[0]))


def reference_distance(poses: list[Pose], points_enu: np.ndarray | None) -> float:
    """Half the mean distance of the SfM points from the cameras (Section IV-D)."""
    if points_enu is None or len(points_enu) == 0:
        return 30.0
    c = np.array([p.position_enu_m for p in poses])
    sub = points_enu[:: max(1, len(points_enu) // 2000)]
    d = np.linalg.norm(sub[None, :, :] - c[:, None, :], axis=2)
    return 0.5 * float(np.mean(d))


def associate(curves: list[Curve], poses: dict[int, Pose], camera: CameraModel,
              points_enu: np.ndarray | None, cfg: AssociationConfig = AssociationConfig(),
              pose_doubt_px: float = 0.0) -> Association:
    seqs = sorted({cv.seq for cv in curves})
    pose_list = [poses[s] for s in seqs]
    phi = initial_normal(list(poses.values()))
    state = State(np.array([p.R_enu_camera for p in pose_list]),
                  np.array([p.position_enu_m for p in pose_list]), phi, np.zeros(1))
    cam_of = {s: i for i, s in enumerate(seqs)}
    base = float(np.mean(state.c @ state.normal))
    far = max(4.0 * reference_distance(pose_list, points_enu), 4.0 * cfg.sweep_near_m)
    dists = np.geomspace(cfg.sweep_near_m, far, cfg.sweep_steps)
    tol = cfg.agree_px * max(1.0, camera.width / 2400.0) + pose_doubt_px

    # cast every curve on every plane of the sweep
    cast_sz: list[list[np.ndarray | None]] = []
    scale = []  # px per metre per curve and plane
    for cv in curves:
        row, sc = [], []
        for d in dists:
            state.offsets = np.array([base + d])
            sz, valid, delta = cast(state, cam_of[cv.seq], cv.rays, 0)
            row.append(sz[valid] if valid.sum() >= 2 else None)
            sc.append(camera.focal_px / max(delta, 1e-6))
        cast_sz.append(row)
        scale.append(sc)
    trees = [[cKDTree(sz) if sz is not None else None for sz in row] for row in cast_sz]

    n = len(curves)
    cost = np.full((n, n, len(dists)), np.inf)
    for a in range(n):
        for b in range(a + 1, n):
            if curves[a].seq == curves[b].seq:
                continue
            for k in range(len(dists)):
                c = _pair_cost(cast_sz[a][k], trees[b][k], cast_sz[b][k], trees[a][k], cfg)
                if np.isfinite(c):
                    cost[a, b, k] = cost[b, a, k] = c * 0.5 * (scale[a][k] + scale[b][k])
    best = cost.min(axis=2)

    groups = _group(curves, cost, cast_sz, tol)
    out = Association([], [], phi)
    kept = []
    for g in groups:
        if len({curves[i].seq for i in g}) < 2:
            for i in g:
                out.rejected.append(curves[i])
            continue
        out.groups.append([curves[i] for i in g])
        kept.append(g)
        pairs = [cost[a, b] for a in g for b in g if a < b and np.isfinite(best[a, b])]
        P = np.array(pairs)
        profile = _mean_finite(P)
        out.offsets.append(base + _refine_min(dists, profile))
    for cv in out.rejected:
        out.warnings.append(f"photo {cv.seq}: curve {cv.wire2d_id} matches no curve of another "
                            f"photo (not a wire, or seen once); left out")
    _find_ambiguity(curves, kept, best, tol, cfg, out)
    return out


def _pair_cost(sz_a, tree_b, sz_b, tree_a, cfg: AssociationConfig) -> float:
    """Median distance (m) between two cast curves over the part where both exist."""
    if sz_a is None or sz_b is None or _overlap(sz_a, sz_b) < max(cfg.min_overlap, 1e-12):
        return np.inf
    lo, hi = max(sz_a[:, 0].min(), sz_b[:, 0].min()), min(sz_a[:, 0].max(), sz_b[:, 0].max())
    ina = sz_a[(sz_a[:, 0] >= lo) & (sz_a[:, 0] <= hi)]
    inb = sz_b[(sz_b[:, 0] >= lo) & (sz_b[:, 0] <= hi)]
    if len(ina) < 3 or len(inb) < 3:
        return np.inf
    da, _ = tree_b.query(ina)
    db, _ = tree_a.query(inb)
    return float(np.median(np.concatenate([da, db])))


def _group(curves: list[Curve], cost: np.ndarray, cast_sz, tol: float
           ) -> list[list[int]]:
    """Greedy grouping, best pairs first; a group must agree on one common plane."""
    n = len(curves)
    best = cost.min(axis=2)
    group_of = list(range(n))
    members: dict[int, list[int]] = {i: [i] for i in range(n)}
    order = sorted((best[a, b], a, b) for a in range(n) for b in range(a + 1, n)
                    if best[a, b] < tol)
    mid = cost.shape[2] // 2
    for _, a, b in order:
        ga, gb = group_of[a], group_of[b]
        if ga == gb:
            continue
        A, B = members[ga], members[gb]
        if not _compatible(A + B, curves, cost, cast_sz, tol, mid):
            continue
        for i in B:
            group_of[i] = ga
        members[ga] = A + B
        del members[gb]
    return list(members.values())


def _compatible(G: list[int], curves, cost, cast_sz, tol, mid) -> bool:
    """One photo at most once (or in pieces side by side), and one plane on which every
    overlapping pair agrees."""
    pairs = []
    for i, a in enumerate(G):
        for b in G[i + 1:]:
            if curves[a].seq == curves[b].seq:
                if _overlap(cast_sz[a][mid], cast_sz[b][mid]) > 0.1:
                    return False  # one photo, two curves side by side: two wires
            elif np.isfinite(cost[a, b]).any():
                pairs.append(cost[a, b])
    if not pairs:
        return True
    P = np.array(pairs)  # (pairs, sweep)
    worst = np.where(np.isfinite(P), P, 0.0).max(axis=0)
    mean = _mean_finite(P)
    ok = (worst < 2 * tol) & (mean < tol)
    return bool(ok.any())


def _overlap(sz_a, sz_b) -> float:
    if sz_a is None or sz_b is None:
        return 0.0
    lo, hi = max(sz_a[:, 0].min(), sz_b[:, 0].min()), min(sz_a[:, 0].max(), sz_b[:, 0].max())
    shorter = max(min(np.ptp(sz_a[:, 0]), np.ptp(sz_b[:, 0])), 1e-9)
    return max(0.0, hi - lo) / shorter


def _refine_min(x: np.ndarray, y: np.ndarray) -> float:
    """The minimum of a sampled profile, refined by a parabola through its neighbours."""
    finite = np.isfinite(y)
    if not finite.any():
        return float(np.median(x))
    k = int(np.nanargmin(np.where(finite, y, np.nan)))
    if 0 < k < len(x) - 1 and np.all(np.isfinite(y[k - 1:k + 2])):
        lx = np.log(x[k - 1:k + 2])
        c = np.polyfit(lx, y[k - 1:k + 2], 2)
        if c[0] > 0:
            return float(np.exp(np.clip(-c[1] / (2 * c[0]), lx[0], lx[2])))
    return float(x[k])


def _mean_finite(P: np.ndarray) -> np.ndarray:
    """Column means over the finite entries (inf where a column has none)."""
    fin = np.isfinite(P)
    n = fin.sum(axis=0)
    total = np.where(fin, P, 0.0).sum(axis=0)
    return np.where(n > 0, total / np.maximum(n, 1), np.inf)


def _find_ambiguity(curves, groups, best, tol, cfg, out: Association) -> None:
    for g_idx, g in enumerate(groups):
        for i in g:
            own = min((best[i, j] for j in g if j != i), default=np.inf)
            if not np.isfinite(own):
                continue
            for h_idx, h in enumerate(groups):
                if h_idx == g_idx:
                    continue
                other = min(best[i, j] for j in h)
                if other < tol and other < cfg.ambiguity_ratio * own:
                    out.ambiguous.append((curves[i], g_idx, h_idx, float(own), float(other)))
                    break
