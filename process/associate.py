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

from .camera_model import CameraModel, Pose
from .group_moves import move_to_better_groups
from .pass_regroup import Depths, reassign_on_planes, regroup_across_passes, viewpoint_passes
from .problem import Curve, State
from .sorted_nearest import CurveRays, SortedCasts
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
    # the work done: (curve pair, plane) medians measured of all the sweep could measure
    pairs_measured: int = 0
    pairs_possible: int = 0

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


def _plane_normal(curves: list[Curve], poses: dict[int, Pose]) -> float:
    """The paper's normal (across the camera path), unless the curves say the wires run
    more than 45 deg off the path, halfway between a pass along the line and a flight
    across it: then the curves' own. Along a pass the curves' estimate is the rougher
    (random-3, -5, -14, -16: 10-17 deg off, the camera path 0-3.5 deg: a sagging wire's
    interpretation plane tilts with its chord); across the span it is the only one
    (random-12, -13, -19: 0.0-0.2 deg, the camera path 90 deg)."""
    path = initial_normal(list(poses.values()))
    own = normal_from_curves(curves, poses)
    if own is None:
        return path
    off = abs(np.degrees(np.angle(np.exp(1j * (own - path)))))
    return own if min(off, 180.0 - off) > 45.0 else path


def normal_from_curves(curves: list[Curve], poses: dict[int, Pose]) -> float | None:
    """Azimuth (rad) of the planes' normal from the curves themselves: each curve and its
    camera centre span an interpretation plane that holds the wire's direction, and the
    wires of a line run one horizontal way, the one closest to lying in all those planes
    (least squares over the planes' normals, each weighted by its curve's length; then
    again without the curves more than 3 times the median off it, clutter that runs
    elsewhere). The camera path says nothing when the flight crosses the line (random-12,
    -13, -19, flights across the span: from the path the planes' normal came out 90 deg
    off, along the wires). None when no curve gives a plane."""
    ms, ws = [], []
    for cv in curves:
        if cv.seq not in poses or len(cv.rays) < 3:
            continue
        r = cv.rays @ poses[cv.seq].R_enu_camera.T
        r /= np.linalg.norm(r, axis=1, keepdims=True)
        _, sv, vt = np.linalg.svd(r, full_matrices=False)
        if sv[1] < 1e-3 * sv[0]:  # the curve is a point
            continue
        ms.append(vt[2])
        ws.append(float(len(cv.rays)))
    if not ms:
        return None
    m, w = np.array(ms)[:, :2], np.array(ws)
    keep = np.ones(len(m), bool)
    d = None
    for _ in range(3):
        if not keep.any():
            break
        M = (m[keep] * w[keep, None]).T @ m[keep]
        evals, evecs = np.linalg.eigh(M)
        if evals[1] <= 0:
            return None
        d = evecs[:, 0]  # the horizontal direction closest to every plane
        off = np.abs(m @ d)
        keep = off <= 3.0 * float(np.median(off[keep])) + 1e-9
    if d is None:
        return None
    n = np.array([-d[1], d[0]])
    look = np.mean([poses[cv.seq].R_enu_camera[:2, 2] for cv in curves if cv.seq in poses],
                   axis=0)
    if n @ look < 0:
        n = -n
    return float(np.arctan2(n[1], n[0]))


def agree_tol_px(cfg: AssociationConfig, camera: CameraModel, pose_doubt_px: float) -> float:
    """What two curves of one wire differ by (px): ``agree_px`` at 2400 px wide, scaled
    with the photos' width, plus the poses' doubt."""
    return cfg.agree_px * max(1.0, camera.width / 2400.0) + pose_doubt_px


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
              pose_doubt_px: float = 0.0, phi: float | None = None) -> Association:
    """``phi``: the planes' normal azimuth (rad); by default from the camera path or the
    curves (``_plane_normal``).

    The groups do not depend on the order of ``curves``: they are taken in
    ``canonical_order`` first, so every tie that the steps below break by a curve's index
    (equal pair costs in ``_group``, equal hypotheses in ``_group_by_support``, the visits
    of ``reassign_on_planes``) is broken by the curve's photo, its wire's id and where it
    lies in the image, and each pair is measured with the same curve first (a pair's
    golden-section search with its curves swapped differs in the last bits: on
    /tmp/lead10/order.py's layout C 374 of the pair costs did, and the groups with them)."""
    curves = [curves[i] for i in canonical_order(curves)]
    seqs = sorted({cv.seq for cv in curves})
    pose_list = [poses[s] for s in seqs]
    phi = _plane_normal(curves, poses) if phi is None else float(phi)
    state = State(np.array([p.R_enu_camera for p in pose_list]),
                  np.array([p.position_enu_m for p in pose_list]), phi, np.zeros(1))
    cam_of = {s: i for i, s in enumerate(seqs)}
    base = float(np.mean(state.c @ state.normal))
    far = max(4.0 * reference_distance(pose_list, points_enu), 4.0 * cfg.sweep_near_m)
    dists = sweep_offsets(state.c @ state.normal - base, cfg.sweep_near_m, far,
                          cfg.sweep_steps)
    tol = agree_tol_px(cfg, camera, pose_doubt_px)

    # cast every curve on every plane of the sweep
    rays = [_WorldRays(state, cam_of[cv.seq], cv.rays) for cv in curves]
    # a flight that crosses the planes looks along them: its rays graze them
    grazing = bool(dists[0] < 0)
    cast_all = [[r.on(base + d, camera.focal_px, grazing) for d in dists] for r in rays]
    cast_sz = [[None if cc is None else cc.sz for cc in row] for row in cast_all]

    cost, evaluated = _sweep_costs(curves, cast_all, tol, cfg)
    # the sweep's planes lie ~10 % of the depth apart: a pair of one wire seen over a long
    # baseline agrees only near its own plane and scores several px on the planes either
    # side of it, while two different wires seen from neighbouring photos can agree on some
    # plane within a px (random-5: true pairs 3.1 px on the sweep, pairs of two wires
    # crossing in the image 1.1 px). Each pair that could be grouped gets its agreement
    # between the sweep's planes, so the grouping takes the pairs in the order they agree.
    pair_px = _pair_px_on_planes(rays, camera, cfg, grazing)
    planes = np.full((len(curves), len(curves)), np.nan) if grazing else None
    best = _refined_best(curves, cost, dists, lambda side, x: base + side * np.exp(x),
                         pair_px, 2.0 * tol, planes)

    mid = cost.shape[2] // 2
    depths = Depths(curves, cost, dists, base, pair_px)

    def compatible(G: list[int]) -> bool:
        return _compatible(G, curves, cost, cast_sz, tol, mid)

    # a flight across the span (its cameras spread further across the line than along it:
    # random-12, -13, -19, -21) looks along the wires: ghost planes agree as well as the
    # wires' own. Not two passes that merely straddle the middle planes (random-9: 6.4 m
    # apart across, 100+ m along; its groups as before)
    across = bool(grazing and np.ptp(state.c @ state.normal) > np.ptp(state.c @ state.along))
    if across:
        groups = _group_by_support(curves, rays, cost, cast_sz, best, planes, tol, camera,
                                   poses, cfg)
        # and each pair's own best plane may be a ghost's: each curve judged on the
        # groups' own planes, not by its pairs' best agreements (_reassign's), which
        # mixed the support groups again (seed 13, support groups from every curve under
        # 2 tol on the sweep: 7 pure groups of >= 3 photos and 1 mixed; after _reassign
        # 3 pure, 5 mixed; after this 6 pure, 2 mixed)
        groups = reassign_on_planes(curves, groups, depths, compatible)
    else:
        groups = _reassign(curves, _group(curves, cost, cast_sz, tol, best), best, cost,
                           cast_sz, tol, cfg)
    # a flight of two passes: each group's parts from the two must agree in depth
    pass_of_cam = viewpoint_passes(state.c)
    if pass_of_cam.any():
        groups = regroup_across_passes(curves, groups, {s: int(pass_of_cam[cam_of[s]])
                                                        for s in seqs}, depths, compatible,
                                       tol)
        # one pass's near and far wire look alike in its photos: each curve judged on the
        # groups' own planes (random-9 on its SfM cameras: 10 of 14 groups mixed -> 6)
        groups = reassign_on_planes(curves, groups, depths, compatible)
    out = Association([], [], phi)
    out.pairs_measured = evaluated
    out.pairs_possible = len(dists) * sum(
        1 for a in range(len(curves)) for b in range(a + 1, len(curves))
        if curves[a].seq != curves[b].seq)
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


def canonical_order(curves: list[Curve]) -> list[int]:
    """The curves' indices sorted by what they show, not by where they stand in the list:
    photo, wire id, then the pieces of one wire (``_pieces``) along that wire: by their
    first pixel's place along the pieces' common direction of travel (their points run
    along the wire, and a piece's next starts past its end), then by their pixels. This is
    the order ``sample_curves`` gives (photos in turn, each photo's wires by id, a wire's
    pieces as it runs): on tuning seeds 3, 4, 7, 9, 16, 22 and corridor-30 (85 pieces) no
    curve moves."""
    pieces: dict[tuple[int, int], list[int]] = {}
    for i, c in enumerate(curves):
        pieces.setdefault((int(c.seq), int(c.wire2d_id)), []).append(i)
    out = []
    for key in sorted(pieces):
        idx = pieces[key]
        if len(idx) > 1:
            px = [np.asarray(curves[i].px, float) for i in idx]
            # the sum of sorted terms: the same bits in any order (identical pieces
            # tie to the last key, their index: either order gives the same data)
            travel = np.sum(sorted((p[-1] - p[0]).tolist() for p in px), axis=0)
            keyed = sorted((float(p[0] @ travel), *p[0].tolist(), *p[-1].tolist(), len(p), i)
                           for p, i in zip(px, idx))
            idx = [k[-1] for k in keyed]
        out += idx
    return out


def _sweep_costs(curves: list[Curve], cast_all, tol: float, cfg: AssociationConfig
                 ) -> tuple[np.ndarray, int]:
    """Every pair's agreement (px) on every plane of the sweep, and how many (pair, plane)
    medians were measured. A pair is measured on a plane only where its two cast curves
    could agree there: they overlap along the wire by ``min_overlap`` (else inf, as the
    median would be), and the gap between their heights on the plane is, in px, within
    ``2 tol`` (the loosest test any agreement meets: ``_compatible``'s worst pair); else
    that gap in px (``_Cast.px_per_m_min``), a lower bound of the median that fails every
    test as the median would. So a curve is measured only against the curves its photos
    share a view of, at the depths where they share it: on a pass the work grows with the
    photos, not their square."""
    n, K = len(curves), len(cast_all[0]) if cast_all else 0
    box = np.full((n, K, 4), np.nan)  # s_min, s_max, z_min, z_max per curve and plane
    kmin = np.zeros((n, K))
    for i, row in enumerate(cast_all):
        for k, cc in enumerate(row):
            if cc is not None:
                box[i, k] = (cc.sz[:, 0].min(), cc.sz[:, 0].max(), cc.sz[:, 1].min(),
                             cc.sz[:, 1].max())
                kmin[i, k] = cc.px_per_m_min
    seq = np.array([cv.seq for cv in curves])
    cost = np.full((n, n, K), np.inf)
    need = max(cfg.min_overlap, 1e-12)
    grazing = any(cc is not None and cc.at_depth is None for row in cast_all for cc in row)
    to_measure = []  # (a, b, plane) of the pairs measured
    with np.errstate(invalid="ignore"):
        for a in range(n - 1):
            bs = np.arange(a + 1, n)
            bs = bs[seq[bs] != seq[a]]
            if not len(bs):
                continue
            A, B = box[a][None], box[bs]
            shorter = np.maximum(np.minimum(A[..., 1] - A[..., 0], B[..., 1] - B[..., 0]),
                                 1e-9)
            over = np.maximum(0.0, np.minimum(A[..., 1], B[..., 1])
                              - np.maximum(A[..., 0], B[..., 0])) / shorter
            gap_m = np.maximum(0.0, np.maximum(B[..., 2] - A[..., 3], A[..., 2] - B[..., 3]))
            gap_px = gap_m * np.minimum(kmin[a][None], kmin[bs])
            overlaps = over >= need  # False where either curve misses the plane (nan)
            far = overlaps & (gap_px > 2.0 * tol)
            bi, ki = np.nonzero(far)
            cost[a, bs[bi], ki] = cost[bs[bi], a, ki] = gap_px[bi, ki]
            bi, ki = np.nonzero(overlaps & ~far)
            to_measure.append((np.full(len(bi), a), bs[bi], ki))
    if not to_measure:
        return cost, 0
    A_, B_, K_ = (np.concatenate(v) for v in zip(*to_measure))
    evaluated = len(A_)
    # every pair of a plane in one batch
    for k in np.unique(K_).tolist():
        sel = np.flatnonzero(K_ == k)
        a, b = A_[sel], B_[sel]
        on_k = np.unique(np.concatenate([a, b]))
        entry = np.full(n, -1)
        entry[on_k] = np.arange(len(on_k))
        casts = [cast_all[i][k] for i in on_k.tolist()]
        if grazing:  # px across each ray over its range
            cost[a, b, k] = cost[b, a, k] = SortedCasts(
                [c.sz for c in casts], [(c.u, c.k) for c in casts], casts[0].along
            ).medians(entry[a], entry[b], need)
            continue
        med = SortedCasts([c.sz for c in casts]).medians(entry[a], entry[b], need)
        at = np.array([c.at_depth for c in casts])
        # a pass: the median, halved, times the two photos' px per m summed
        cost[a, b, k] = cost[b, a, k] = med * 0.5 * (at[entry[a]] + at[entry[b]])
    return cost, evaluated


class _Cast:
    """A curve's rays on one plane: in-plane points (s, z) in m, and what turns an in-plane
    displacement into px in its photo (``sorted_nearest``: px per m at the plane's
    distance on a pass, else across each ray)."""

    def __init__(self, sz: np.ndarray, unit_rays: np.ndarray, px_per_m: np.ndarray,
                 along: np.ndarray, at_depth_px_per_m: float | None = None) -> None:
        self.sz, self.u, self.k, self.along = sz, unit_rays, px_per_m, along
        # a pass (the cameras on one side of the planes): px per m at the plane's distance,
        # as every threshold here was measured with (drone-3wire, handheld-6wire, random-5)
        self.at_depth = at_depth_px_per_m
        if at_depth_px_per_m is not None:
            self.px_per_m_min = at_depth_px_per_m
            return
        # the fewest px a height difference of 1 m on the plane can make, whatever the
        # difference along the wire: the in-plane up direction's component normal to the
        # plane spanned by the ray and the wire's direction
        m = np.cross(along, unit_rays)
        m_len = np.linalg.norm(m, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            w = np.where(m_len > 1e-9, np.abs(m[:, 2]) / m_len, 0.0) * px_per_m
        self.px_per_m_min = float(w.min()) if len(w) else 0.0


class _WorldRays:
    """One curve's rays in the world, cast on any plane of the common normal."""

    def __init__(self, state: State, cam: int, rays: np.ndarray) -> None:
        self.d = rays @ state.R[cam].T
        self.d_len = np.linalg.norm(self.d, axis=1)
        self.u = self.d / self.d_len[:, None]
        self.dn = self.d @ state.normal
        self.c = state.c[cam]
        self.c_sz = np.array([self.c @ state.along, self.c[2]])
        self.c_n = float(state.normal @ self.c)
        self.along = state.along

    def on(self, offset: float, focal_px: float, grazing: bool = False) -> _Cast | None:
        """``grazing``: px from the displacement across each ray over its range (a flight
        that crosses the planes); else px per m at the plane's distance (a pass)."""
        delta = offset - self.c_n
        with np.errstate(divide="ignore", invalid="ignore"):
            t = delta / self.dn
        ok = np.isfinite(t) & (t > 0)
        if ok.sum() < 2:
            return None
        t = t[ok]
        d = self.d[ok]
        sz = self.c_sz[None] + t[:, None] * np.column_stack([d @ self.along, d[:, 2]])
        return _Cast(sz, self.u[ok], focal_px / (t * self.d_len[ok]), self.along,
                     None if grazing else focal_px / max(abs(delta), 1e-6))


def sweep_offsets(camera_offsets_m: np.ndarray, near_m: float, far_m: float, steps: int
                  ) -> np.ndarray:
    """Plane offsets (m, signed, from the cameras' mean offset along the normal) to sweep.

    A pass looks one way across the line: ``steps`` planes from ``near_m`` to ``far_m``
    ahead, geometrically spaced (each ~the same share of its depth). A flight whose cameras
    straddle the planes by more than ``2 near_m`` (one that crosses the span: random-12,
    -13 fly from one side of the line to the other looking along it, and the wires lie
    between the first and the last camera, within a few metres of the cameras' mean)
    gets the same sweep behind as well, and the gap between ``-near_m`` and ``near_m``
    filled at the spacing the geometric sweep has at ``near_m``: the one-sided sweep never
    put a plane where those wires are (0 of their wires grouped)."""
    ahead = np.geomspace(near_m, far_m, steps)
    if np.ptp(camera_offsets_m) <= 2.0 * near_m:
        return ahead
    step = near_m * (ahead[1] / ahead[0] - 1.0) if steps > 1 else near_m
    k = max(1, int(np.ceil(near_m / step)))
    middle = np.linspace(-near_m, near_m, 2 * k + 1)[1:-1]
    middle = middle[np.abs(middle) > 1e-3 * near_m]  # a plane through the mean: no sign
    return np.concatenate([-ahead[::-1], middle, ahead])


def _pair_px_on_planes(rays: list[_WorldRays], camera: CameraModel, cfg: AssociationConfig,
                       grazing: bool):
    """``pair_px(a, b, offsets)``: each pair's agreement (px, ``sorted_nearest``) with
    both curves cast on the plane at its offset, all pairs in one compiled call."""
    world = CurveRays(rays, grazing)
    need = max(cfg.min_overlap, 1e-12)
    return lambda a, b, offsets: world.pair_px(a, b, offsets, camera.focal_px, need)


def _refined_best(curves: list[Curve], cost: np.ndarray, dists: np.ndarray, plane,
                  pair_px, limit_px: float, planes_out: np.ndarray | None = None
                  ) -> np.ndarray:
    """Each pair's best agreement (px) over every plane, not only the sweep's: for the
    pairs under ``limit_px`` on the sweep, a golden-section search over the depth between
    the sweep planes either side of their best one (every pair's search a step at a
    time, all pairs together). ``plane(side, log_depth)``: the plane's offset;
    ``pair_px``: as ``_pair_px_on_planes`` gives it. ``planes_out`` ((n, n), filled when
    given): the offset of the plane each pair's best agreement was found on."""
    best = cost.min(axis=2)
    n = len(curves)
    if planes_out is not None:
        on_sweep = np.array([plane(np.sign(d), np.log(np.abs(d))) for d in dists])
        planes_out[:] = on_sweep[np.argmin(cost, axis=2)]
    a, b = np.triu_indices(n, 1)
    keep = best[a, b] < limit_px
    a, b = a[keep], b[keep]
    k = np.argmin(cost[a, b], axis=1)
    side = np.sign(dists[k])
    log_dists = np.log(np.abs(dists))
    # the bracket: the sweep planes either side of k, on k's side of the cameras
    K = len(dists)
    lo, hi = log_dists[k].copy(), log_dists[k].copy()
    for j in (k - 1, k + 1):
        inside = (j >= 0) & (j < K)
        jc = np.clip(j, 0, K - 1)
        same = inside & (np.sign(dists[jc]) == side)
        lo = np.where(same, np.minimum(lo, log_dists[jc]), lo)
        hi = np.where(same, np.maximum(hi, log_dists[jc]), hi)
    keep = hi > lo
    a, b, side, lo, hi = a[keep], b[keep], side[keep], lo[keep], hi[keep]
    if not len(a):
        return best

    def at(x: np.ndarray) -> np.ndarray:
        return pair_px(a, b, np.array([plane(sd, v) for sd, v in zip(side, x)]))

    gold = 0.5 * (np.sqrt(5.0) - 1.0)
    # 12 steps shrink the bracket (two sweep steps) 300-fold: to ~0.1 % of the depth
    x1, x2 = hi - gold * (hi - lo), lo + gold * (hi - lo)
    f1, f2 = at(x1), at(x2)
    for _ in range(12):
        # f1 <= f2: keep [lo, x2], x1 becomes x2 and a new x1; else keep [x1, hi]
        left = f1 <= f2
        hi, lo = np.where(left, x2, hi), np.where(left, lo, x1)
        x_new = np.where(left, hi - gold * (hi - lo), lo + gold * (hi - lo))
        f_new = at(x_new)
        x1, x2 = np.where(left, x_new, x2), np.where(left, x1, x_new)
        f1, f2 = np.where(left, f_new, f2), np.where(left, f1, f_new)
    refined = np.minimum(np.minimum(best[a, b], f1), f2)
    if planes_out is not None:
        moved = refined < best[a, b]
        x = np.where(f1 <= f2, x1, x2)
        at_x = np.array([plane(sd, v) for sd, v in zip(side, x)])
        planes_out[a[moved], b[moved]] = planes_out[b[moved], a[moved]] = at_x[moved]
    best[a, b] = best[b, a] = refined
    return best


def _group(curves: list[Curve], cost: np.ndarray, cast_sz, tol: float,
           best: np.ndarray | None = None) -> list[list[int]]:
    """Greedy grouping, best pairs first; a group must agree on one common plane."""
    n = len(curves)
    if best is None:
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


def _group_by_support(curves: list[Curve], rays: list[_WorldRays], cost: np.ndarray,
                      cast_sz, best: np.ndarray, planes: np.ndarray, tol: float,
                      camera: CameraModel, poses: dict[int, Pose], cfg: AssociationConfig
                      ) -> list[list[int]]:
    """Grouping for a flight across the span: the plane most photos agree on first.

    Cameras at one height across the line look along the wires, and on a plane at offset
    y a curve's cast is its wire scaled about its camera by (y - y_cam) / (y_wire - y_cam):
    two different wires seen from two photos coincide where their factors are equal, on
    some plane, always (session 9: seed 12 true pairs 0.73 px median, false 0.74; 13: 2.03
    vs 2.58; 19: 1.39 vs 2.54), so ``_group``'s cheapest pair first was a mixed one on
    every crossing seed, and groups grew from it. A ghost plane holds two photos (three
    when cameras and conductors are evenly spaced); the wire's own plane holds every photo
    that sees it. So every pair under ``tol`` proposes its best plane (``planes``), each
    photo's curve agreeing with both (the worst of its agreements with the two curves that
    overlap it, under ``tol``: the grouping's own test of a pair) joins it, and the
    hypothesis with the most photos is taken, its curves removed, and so on while one
    holds 3 photos (a wire the solvers can place). Equal support: the fewer photos that
    should see the hypothesised wire (its two curves cast on its plane land in the image)
    but show no curve agreeing with it (a ghost is where no wire is: the photos around
    it show nothing there), then the lower mean px. The curves left are grouped as
    ``_group`` groups them."""
    n = len(curves)
    seq = np.array([cv.seq for cv in curves])
    photo = np.unique(seq, return_inverse=True)[1]
    ha, hb = np.nonzero(np.triu(best < tol, 1))
    keep = (seq[ha] != seq[hb]) & np.isfinite(planes[ha, hb])
    ha, hb = ha[keep], hb[keep]
    H = len(ha)
    groups: list[list[int]] = []
    free = np.ones(n, bool)
    if H:
        # candidates: the curves whose pair with a or b agrees under tol on its best
        # plane (one agreeing under tol on this plane has such a best, unless the
        # refinement found another minimum). Against every curve under 2 tol on a plane of
        # the sweep: seed 19 half the time (3861 hypotheses, 336 k candidates: 9 s), 12
        # and 19 the same wires in pure groups, 13 one pure group fewer, 21 one more
        near = best < tol
        lists = [np.flatnonzero((near[a] | near[b]) & (seq != seq[a]) & (seq != seq[b]))
                 for a, b in zip(ha.tolist(), hb.tolist())]
        counts = np.array([len(c) for c in lists], np.int64)
        cand_start = np.concatenate([[0], np.cumsum(counts)])
        cand = np.concatenate(lists).astype(np.int64)
        px_a, px_b = CurveRays(rays, True).support_px(
            ha, hb, planes[ha, hb], cand_start, cand, camera.focal_px,
            max(cfg.min_overlap, 1e-12), tol)
        hyp = np.repeat(np.arange(H), counts)
        fa, fb = np.isfinite(px_a), np.isfinite(px_b)
        worst = np.fmax(np.where(fa, px_a, -1.0), np.where(fb, px_b, -1.0))
        ok = (fa | fb) & (worst < tol)
        hyp, cc, w = hyp[ok], cand[ok], worst[ok]
        misses: dict[int, int] = {}
        while True:
            hyp_free = free[ha] & free[hb]
            live = free[cc] & hyp_free[hyp]
            h_l, c_l, w_l = hyp[live], cc[live], w[live]
            # one curve per photo and hypothesis: the one agreeing best
            order = np.lexsort((w_l, photo[c_l], h_l))
            h_l, c_l, w_l = h_l[order], c_l[order], w_l[order]
            first = np.ones(len(h_l), bool)
            first[1:] = (h_l[1:] != h_l[:-1]) | (photo[c_l][1:] != photo[c_l][:-1])
            h_l, c_l, w_l = h_l[first], c_l[first], w_l[first]
            support = np.where(hyp_free, 2 + np.bincount(h_l, minlength=H), 0)
            if support.max(initial=0) < 3:
                break
            mean = (best[ha, hb] + np.bincount(h_l, weights=w_l, minlength=H)) / np.maximum(
                support, 1)
            tied = np.flatnonzero(support == support.max())
            for h in tied.tolist():
                if h not in misses:
                    showing = set(seq[cc[hyp == h]].tolist()) | {seq[ha[h]], seq[hb[h]]}
                    misses[h] = _unseen_photos(rays[ha[h]], rays[hb[h]], planes[ha[h], hb[h]],
                                               poses, camera, showing, cfg)
            miss = np.array([misses[h] for h in tied.tolist()])
            pick = int(tied[np.lexsort((mean[tied], miss))[0]])
            members = [int(ha[pick]), int(hb[pick])] + c_l[h_l == pick].tolist()
            groups.append(members)
            free[members] = False
    left = best.copy()
    left[~free, :] = np.inf
    left[:, ~free] = np.inf
    return groups + [g for g in _group(curves, cost, cast_sz, tol, left) if free[g].all()]


def _unseen_photos(ray_a: _WorldRays, ray_b: _WorldRays, offset: float,
                   poses: dict[int, Pose], camera: CameraModel, showing: set[int],
                   cfg: AssociationConfig) -> int:
    """How many photos (of ``poses``, any with or without curves) not in ``showing`` would
    see the wire of two curves on the plane at ``offset``: their rays cast on it, at
    least 3 of those points (a pair's least measured, ``sorted_nearest``) and
    ``min_overlap`` of them in front of the camera and inside the image."""
    pts = []
    for r in (ray_a, ray_b):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (offset - r.c_n) / r.dn
        ok = np.isfinite(t) & (t > 0)
        pts.append(r.c[None] + t[ok, None] * r.d[ok])
    P = np.concatenate(pts)
    if not len(P):
        return 0
    need = max(3, int(np.ceil(cfg.min_overlap * len(P))))
    unseen = 0
    for s in sorted(poses):
        if s in showing:
            continue
        uv, front = camera.project(poses[s], P)
        inside = front & camera.in_image(np.nan_to_num(uv, nan=-1e9))
        unseen += int(inside.sum() >= need)
    return unseen


def _reassign(curves: list[Curve], groups: list[list[int]], best: np.ndarray,
              cost: np.ndarray, cast_sz, tol: float, cfg: AssociationConfig,
              rounds: int = 5) -> list[list[int]]:
    """Each curve moved to the group it agrees with best (median of its pairs' agreement
    with the group's curves of other photos), when that group holds no curve of its photo
    beside it. The greedy grouping decides on pairs of neighbouring photos, whose short
    baseline cannot tell two wires that cross in the image; the whole group can (random-5,
    three wires crossing in photos 4-7 of 24: 9 curves in the wrong group, each agreeing
    1.4-2.3 px with its own wire's group and 1.9-2.5 px with the one it was put in). The
    group it joins must still agree on one plane, as the grouping asks (on random-24's
    rendered photos, moves on the pairs' agreement alone put clutter into two wires and
    turned them 20 deg off the line)."""
    groups = [list(g) for g in groups]
    mid = cost.shape[2] // 2
    seq = np.array([cv.seq for cv in curves])

    def agreement(i: int, gi: int, without: int | None = None) -> float:
        g = np.array(groups[gi], int)
        v = best[i, g]
        return _median(v[(g != i) & (seq[g] != seq[i]) & np.isfinite(v)])

    def candidates(gi: int) -> list[int]:
        return [h for h in range(len(groups)) if h != gi and len(groups[h]) >= 2]

    def clashes(i: int, k: int) -> bool:  # one photo, two curves side by side
        return k != i and curves[k].seq == curves[i].seq and _side_by_side(
            cast_sz, i, k, mid) > 0.1

    def compatible(G: list[int]) -> bool:
        return _compatible(G, curves, cost, cast_sz, tol, mid)

    # clearly better only: a tie is left as the grouping made it
    for _ in range(rounds):
        if not move_to_better_groups(curves, groups, agreement, candidates, clashes,
                                     compatible, cfg.ambiguity_ratio ** 0.5):
            break
    return [g for g in groups if g]


def _compatible(G: list[int], curves, cost, cast_sz, tol, mid) -> bool:
    """One photo at most once (or in pieces side by side), and one plane on which every
    overlapping pair agrees."""
    g = np.array(G, int)
    x, y = np.triu_indices(len(g), 1)
    a, b = g[x], g[y]
    seq = np.array([curves[i].seq for i in G])
    same = seq[x] == seq[y]
    for i, j in zip(a[same].tolist(), b[same].tolist()):
        if _side_by_side(cast_sz, i, j, mid) > 0.1:
            return False  # one photo, two curves side by side: two wires
    P = cost[a[~same], b[~same]]  # (pairs, sweep), in the order of the pairs in G
    P = P[np.isfinite(P).any(axis=1)]
    if not len(P):
        return True
    worst = np.where(np.isfinite(P), P, 0.0).max(axis=0)
    mean = _mean_finite(P)
    ok = (worst < 2 * tol) & (mean < tol)
    return bool(ok.any())


def _side_by_side(cast_sz, a: int, b: int, mid: int) -> float:
    """Overlap along the wire of two curves of one photo: on the sweep's middle plane, or
    where both meet a plane (a two-sided sweep's middle plane may lie behind the camera)."""
    if cast_sz[a][mid] is not None and cast_sz[b][mid] is not None:
        return _overlap(cast_sz[a][mid], cast_sz[b][mid])
    for sa, sb in zip(cast_sz[a], cast_sz[b]):
        if sa is not None and sb is not None:
            return _overlap(sa, sb)
    return 0.0


def _overlap(sz_a, sz_b) -> float:
    if sz_a is None or sz_b is None:
        return 0.0
    lo, hi = max(sz_a[:, 0].min(), sz_b[:, 0].min()), min(sz_a[:, 0].max(), sz_b[:, 0].max())
    shorter = max(min(np.ptp(sz_a[:, 0]), np.ptp(sz_b[:, 0])), 1e-9)
    return max(0.0, hi - lo) / shorter


def _refine_min(x: np.ndarray, y: np.ndarray) -> float:
    """The minimum of a sampled profile (``x`` signed offsets), refined by a parabola
    through its neighbours in log |x| (in x where the neighbours change sign)."""
    finite = np.isfinite(y)
    if not finite.any():
        return float(np.median(x))
    k = int(np.nanargmin(np.where(finite, y, np.nan)))
    if 0 < k < len(x) - 1 and np.all(np.isfinite(y[k - 1:k + 2])):
        xs = x[k - 1:k + 2]
        one_side = bool(np.all(np.sign(xs) == np.sign(xs[1])))
        sgn = float(np.sign(xs[1]))
        lx = np.log(np.abs(xs)) if one_side else xs
        c = np.polyfit(lx, y[k - 1:k + 2], 2)
        if c[0] > 0:
            u = float(np.clip(-c[1] / (2 * c[0]), lx.min(), lx.max()))
            return sgn * float(np.exp(u)) if one_side else u
    return float(x[k])


def _median(v: np.ndarray) -> float:
    """``np.median`` of a finite 1-D array (inf when empty), without its wrappers (the
    same value: the middle element, or the two middle ones summed and halved)."""
    m = len(v)
    if not m:
        return np.inf
    h = m // 2
    if m % 2:
        return float(np.partition(v, h)[h])
    part = np.partition(v, (h - 1, h))
    return float((part[h - 1] + part[h]) / 2.0)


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
