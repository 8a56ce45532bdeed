"""The checks that sort the association's curve groups into wires: the problem's tracks.

``checked_tracks`` runs them in order (ground structures, spans, non-parallel,
unchecked, contradicted); each withheld group leaves a warning that says why.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from .associate import Association, agree_tol_px, associate
from .build_problem import build_problem, plane_assignment
from .camera_model import CameraModel, Pose
from .fast_solver import Solution, solve_fast
from .problem import Problem, Track, initial_state
from .span_cut import split_at_supports
from .track_merge import Fitted, merge_same_wire
from .wire_fit import fit_wire, height_above_ground

if TYPE_CHECKING:
    from .reconstruct import ProcessConfig

def checked_tracks(curves: list, poses: dict[int, Pose], camera: CameraModel, points_enu,
                   records: dict, points, doubt_px: float, sfm_cameras: bool,
                   cfg: ProcessConfig, warnings: list[str], stages: dict | None = None
                   ) -> tuple[Association, Problem]:
    """The association and the checks that sort its curve groups into wires: the
    problem's tracks. ``stages`` (optional) gets each step's groups as lists of
    ``[seq, wire2d_id]`` (``bench/generalise.py`` tells from them where a true wire was
    lost)."""
    stages = {} if stages is None else stages
    # the tracks' fits alone, shared by the checks (``_fitted``): _drop_contradicted asks
    # again for the fits _drop_non_parallel's merge made (6.3 CPU s on corridor-30)
    fit_cache: dict = {}
    assoc = associate(curves, poses, camera, points_enu, cfg.association, doubt_px)
    warnings += assoc.warnings
    stages["association"] = [_members(g) for g in assoc.groups]
    problem = build_problem(camera, poses, assoc, records, points, cfg.planes)
    # on SfM cameras each track is fitted alone next (_drop_non_parallel), where a track
    # placed under the ground gets its foreign photos taken out
    _drop_ground_structures(problem, assoc, points_enu, cfg, warnings,
                            fit_later=sfm_cameras)
    stages["ground"] = [_members(t.curves) for t in problem.tracks]
    # the same conductor of consecutive spans of a straight line: one plane, one track,
    # several catenaries (process/span_cut.py)
    problem.tracks = [piece for t in problem.tracks
                      for piece in split_at_supports(problem, t, cfg.max_wire_residual_px)]
    stages["spans"] = [_members(t.curves) for t in problem.tracks]
    if sfm_cameras:  # on the priors alone every track is off by their doubt
        _drop_non_parallel(problem, assoc, points_enu, cfg, warnings, fit_cache)
    stages["non_parallel"] = [_members(t.curves) for t in problem.tracks]
    _drop_unchecked(problem, assoc, len({c.seq for c in curves}), cfg, warnings)
    stages["unchecked"] = [_members(t.curves) for t in problem.tracks]
    if sfm_cameras:  # on the priors the fit's place is off by their doubt in every photo
        _drop_contradicted(problem, assoc, curves, doubt_px, cfg, warnings, fit_cache)
    stages["contradicted"] = [_members(t.curves) for t in problem.tracks]
    warnings += assoc.ambiguity_warnings({t.group for t in problem.tracks})
    return assoc, problem


def _members(curves) -> list[list[int]]:
    """A group's curves as ``[seq, wire2d_id]`` (a curve cut in pieces: once)."""
    return sorted({(int(c.seq), int(c.wire2d_id)) for c in curves})


def _keep_tracks(problem: Problem, keep: list, assoc: Association, n_planes: int | None
                 ) -> None:
    """Only ``keep``; with a k-plane configuration the planes are formed again from the
    kept wires (a dropped group must not claim a plane)."""
    labels, offsets = plane_assignment([assoc.offsets[t.group] for t in keep], n_planes)
    for t, lab in zip(keep, labels):
        t.plane = lab
    problem.offsets0 = np.asarray(offsets, float)
    problem.n_planes = len(offsets)
    problem.tracks = keep


def _drop_unchecked(problem: Problem, assoc: Association, photos_with_curves: int,
                    cfg: ProcessConfig, warnings: list[str]) -> None:
    """Tracks seen in fewer photos than ``min_photos_per_wire``: two curves of anything
    meet on some plane, so such a track has passed no test (measured on drone-3wire: two
    curves of 2 of 11 photos agreed 12 m in front of the line, 4 m above it)."""
    need = min(cfg.min_photos_per_wire, photos_with_curves)
    keep = [t for t in problem.tracks if t.photos >= need]
    kept = set(keep)  # Tracks hash by identity (process/problem.py: eq=False)
    for t in problem.tracks:
        if t not in kept:
            warnings.append(f"a curve group seen in only {t.photos} "
                            f"photos cannot be checked (a wire needs {need}); not taken as "
                            f"a wire")
    if len(keep) < len(problem.tracks):
        _keep_tracks(problem, keep, assoc, cfg.planes)


def _drop_non_parallel(problem: Problem, assoc: Association, points_enu, cfg: ProcessConfig,
                       warnings: list[str], fit_cache: dict | None = None) -> None:
    """Each track fitted alone (its own plane azimuth, cameras fixed): the wires of a line
    run parallel, so a track far off the others' median azimuth, or that no catenary fits,
    is a mix of curves of different wires (or another line) and would drag the common
    plane normal: it is left out. So is one that its own fit puts on the ground (road
    edges on drone-noisy started 10 m up on the association's plane and fitted at 0 m).

    A lone track is fitted too (no azimuth to compare with: its own): random-12 (crossing)
    kept one 4-photo track of clutter curves that no test had looked at, and the final
    solve ran off to NaN (a crash). A track whose fit lies under the ground is a mix of
    curves of different things (nothing real lies there) and gets the same rescue as one
    off the wires' direction (random-13, crossing, a triangle of three circuits: pure
    tracks left 1 -> 3 with the association's groups replayed, no track of clutter more
    on random-4/12/13/22)."""
    if not problem.tracks:
        return
    fits = []
    tracks = list(problem.tracks)
    strays_of: dict[int, list] = {}  # per track (id): the curves taken out as stray
    for t in tracks:
        strays: list = []
        try:
            single, sol = _fit_alone(problem, t, cfg)
            for _ in range(3):  # the worst first: the fit that judges the others improves
                bad = _stray_curves(t, sol, cfg)
                if not bad:
                    break
                strays += [c for i, c in enumerate(t.curves) if i in bad]
                t.curves = [c for i, c in enumerate(t.curves) if i not in bad]
                single, sol = _fit_alone(problem, t, cfg)
        except ValueError:  # the fit ran off to infinity (lund's building edges): no catenary
            fits.append((np.nan, np.nan, None))
            continue
        strays_of[id(t)] = strays
        if strays:
            warnings.append(f"{len(strays)} curve(s) taken for one wire lie off it (clutter "
                            f"next to the wire?); left out of it")
        wr = fit_wire(single, sol.state, 0, sol.catenaries[0])
        fits.append((sol.state.phi, wr.residual_px, height_above_ground(wr.points_enu,
                                                                        points_enu)))
    med = wires_azimuth([(phi, res, h, t.photos) for t, (phi, res, h) in zip(tracks, fits)],
                        cfg)
    keep = []
    todo = list(zip(tracks, fits))
    while todo:
        t, (phi, res_px, h) = todo.pop(0)
        off = abs(np.degrees(np.angle(np.exp(1j * (phi - med)))))
        under = h is not None and h < 0  # a mix: no real thing lies under the ground
        out = strays_of.pop(id(t), [])  # the curves taken out of it
        if (h is None or h >= cfg.min_wire_height_m or under) and (under or not (
                off <= cfg.max_azimuth_spread_deg and res_px <= cfg.max_wire_residual_px)):
            rescued = _rescue(problem, t, med, points_enu, cfg)
            if rescued is not None and (rescued[1][2] is None
                                        or rescued[1][2] >= cfg.min_wire_height_m):
                left = t.photos - rescued[0].photos
                kept_ids = {id(c) for c in rescued[0].curves}
                out = out + [c for c in t.curves if id(c) not in kept_ids]
                t.curves = rescued[0].curves
                phi, res_px, h = rescued[1]
                off = abs(np.degrees(np.angle(np.exp(1j * (phi - med)))))
                warnings.append(f"the curves of {left} photo(s) taken for one wire belong "
                                f"to another (the rest fits one catenary); left out of it")
        rest = _split_off(problem, t, out, points_enu, cfg)
        if rest is not None:  # a mix of two wires: the other's curves judged as a wire
            todo.append(rest)
            warnings.append(f"a curve group held two wires: {rest[0].photos} photo(s) of "
                            f"it judged as a wire of their own")
        if h is not None and h < cfg.min_wire_height_m:
            warnings.append(_low_curve(t, h))
        elif off > cfg.max_azimuth_spread_deg:
            warnings.append(f"a curve group seen in {t.photos} photos runs {off:.1f} deg "
                            f"off the other wires' direction; not taken as a wire")
        elif not res_px <= cfg.max_wire_residual_px:  # NaN: no catenary at all
            warnings.append(f"a curve group seen in {t.photos} photos fits no catenary "
                            f"({res_px:.1f} px rms); not taken as a wire")
        else:
            keep.append(t)
    keep = merge_same_wire(keep, lambda t: _fitted(problem, t, cfg, fit_cache),
                           lambda f: _passes(f, med, points_enu, cfg),
                           cfg.stray_curve_px, warnings)
    _keep_tracks(problem, keep, assoc, cfg.planes)


def _fitted(problem: Problem, track: Track, cfg: ProcessConfig, cache: dict | None = None
            ) -> Fitted | None:
    """``track`` fitted alone with its wire (None: the fit ran off). ``cache`` (optional):
    fits already made, by the track's curves and the offset its fit starts from (the same
    curves from the same start give the same fit; the key holds the curves themselves,
    which hash by identity (process/problem.py), so a curve freed and another made at its
    address cannot hit a stale entry)."""
    key = (tuple(track.curves), float(np.asarray(problem.offsets0)[track.plane]))
    if cache is not None and key in cache:
        hit = cache[key]  # the asking track itself, though another with its curves fitted
        return None if hit is None else replace(hit, track=track)
    try:
        single, sol = _fit_alone(problem, track, cfg)
    except ValueError:
        out = None
    else:
        out = Fitted(track, single, sol, fit_wire(single, sol.state, 0, sol.catenaries[0]))
    if cache is not None:
        cache[key] = out
    return out


def _passes(f: Fitted, wires_phi: float, points_enu, cfg: ProcessConfig) -> bool:
    """Whether a track fitted alone passes ``_drop_non_parallel``'s tests: along the
    wires' direction, a catenary fits it, over the ground as a wire."""
    off = abs(np.degrees(np.angle(np.exp(1j * (f.sol.state.phi - wires_phi)))))
    h = height_above_ground(f.wire.points_enu, points_enu)
    return bool(off <= cfg.max_azimuth_spread_deg
                and f.wire.residual_px <= cfg.max_wire_residual_px
                and (h is None or h >= cfg.min_wire_height_m))


def wires_azimuth(fits: list[tuple[float, float, float | None, int]], cfg: ProcessConfig
                  ) -> float:
    """The wires' common azimuth (rad) from the tracks' own fits ``(azimuth rad, residual
    px, height over the ground m or None, photos)``: the azimuth the most evidence agrees
    on within ``max_azimuth_spread_deg`` (the test each track is judged by next), the
    weighted median of the tracks that agree with it.

    A track votes only when it could be a wire: a catenary fits it within
    ``max_wire_residual_px`` and its fit does not lie under the ground or on it (below
    ``min_wire_height_m``: mixes, fences, road edges, dropped next anyway). Its weight is
    the photos it has beyond two: two curves of anything meet on *some* plane (the reason
    of ``min_photos_per_wire``), so a 2-photo track's azimuth is free, and each further
    photo is one more view that had to agree. The plain median of all azimuths let a few
    clutter tracks tip it: drone-3wire at 7 photos with the first span cut, a 3-photo
    clutter track cut in two pieces next to three 7-photo wires, the median fell between
    the wires and the clutter and all three wires were dropped as off the direction."""
    tol = np.radians(cfg.max_azimuth_spread_deg)
    phi = np.array([f[0] for f in fits], float)
    res = np.array([f[1] for f in fits], float)
    wire_like = np.array([f[2] is None or f[2] >= cfg.min_wire_height_m for f in fits], bool)
    weight = np.array([max(f[3] - 2, 0) for f in fits], float)
    votes = np.isfinite(phi) & (res <= cfg.max_wire_residual_px) & wire_like & (weight > 0)
    if not votes.any():  # nothing checked yet: every finite azimuth, one vote each
        votes, weight = np.isfinite(phi), np.ones(len(fits))
    if not votes.any():
        return 0.0
    phi, w, r = phi[votes], weight[votes], res[votes]
    apart = np.abs(np.angle(np.exp(1j * (phi[:, None] - phi[None, :]))))
    near = apart <= tol
    support = near @ w
    # the most-supported azimuth; of equal ones the cluster that fits best
    fit_cost = near @ (np.where(np.isfinite(r), r, 0.0) * w)
    best = min(range(len(phi)), key=lambda i: (-support[i], fit_cost[i]))
    members = near[best]
    # the weighted median of the cluster, unwrapped around its seed
    d = np.angle(np.exp(1j * (phi[members] - phi[best])))
    order = np.argsort(d)
    cum = np.cumsum(w[members][order])
    mid = d[order][int(np.searchsorted(cum, 0.5 * cum[-1]))]
    return float(np.angle(np.exp(1j * (phi[best] + mid))))


def _rescue(problem: Problem, track: Track, median_phi: float, points_enu,
            cfg: ProcessConfig) -> tuple[Track, tuple] | None:
    """A track that runs off the other wires' direction or fits no catenary, without the
    photos whose curves lie furthest off its fit, one photo at a time, while it keeps
    ``min_photos_per_wire`` photos: the track (and its fit) that passes both tests, or
    None. The association joins the curves of a wire that only two photos see (the far
    layer of a hand-held walk) onto a near wire that they do not overlap along it; then no
    catenary fits the whole and the stray test, which asks 3x the others' median residual,
    cannot tell (random-4: two 9-photo tracks at 14.4 and 10.5 px, the two foreign curves
    at 24.9 and 14.8 px, their own 2.7-31 px)."""
    cur = replace(track, curves=list(track.curves))
    for _ in range(max(0, track.photos - cfg.min_photos_per_wire)):
        try:
            single, sol = _fit_alone(problem, cur, cfg)
        except ValueError:
            return None
        r = np.abs(sol.wire_residuals_px)
        ends = np.cumsum([len(c.rays) for c in cur.curves])
        per_seq: dict[int, list[float]] = {}
        for c, part in zip(cur.curves, np.split(r, ends[:-1])):
            per_seq.setdefault(c.seq, []).extend(part.tolist())
        worst = max(per_seq, key=lambda s: float(np.median(per_seq[s])))
        cur = replace(cur, curves=[c for c in cur.curves if c.seq != worst])
        try:
            single, sol = _fit_alone(problem, cur, cfg)
        except ValueError:
            return None
        wr = fit_wire(single, sol.state, 0, sol.catenaries[0])
        off = abs(np.degrees(np.angle(np.exp(1j * (sol.state.phi - median_phi)))))
        if off <= cfg.max_azimuth_spread_deg and wr.residual_px <= cfg.max_wire_residual_px:
            return cur, (sol.state.phi, wr.residual_px,
                         height_above_ground(wr.points_enu, points_enu))
    return None


def _split_off(problem: Problem, track: Track, out: list, points_enu, cfg: ProcessConfig
               ) -> tuple[Track, tuple] | None:
    """The curves taken out of ``track`` (as stray, by ``_rescue``) as a track of their
    own, with its fit alone (azimuth, residual px, height over the ground), when they
    come from ``min_photos_per_wire`` photos or more: a group that mixes two wires seen
    in three photos or more each (two passes over two wires, or a far wire's curves
    joined to a near one) holds a second wire, and the checks judge it next like any
    track. None when too few photos are left or the fit runs off."""
    rest = replace(track, curves=list(out))
    if rest.photos < cfg.min_photos_per_wire:
        return None
    try:
        single, sol = _fit_alone(problem, rest, cfg)
    except ValueError:
        return None
    wr = fit_wire(single, sol.state, 0, sol.catenaries[0])
    return rest, (sol.state.phi, wr.residual_px, height_above_ground(wr.points_enu,
                                                                     points_enu))


def _fit_alone(problem: Problem, track: Track, cfg: ProcessConfig
               ) -> tuple[Problem, Solution]:
    """One track on its own plane and azimuth, the cameras fixed."""
    single = replace(problem, tracks=[replace(track, plane=0)], n_planes=1,
                     offsets0=np.asarray(problem.offsets0)[[track.plane]], points=None)
    # a lone straight edge (lund) drives the catenary to infinity; numpy's overflow
    # warnings from inside the solver are not for the user: the caller judges the fit
    # (no finite residual -> "fits no catenary")
    with np.errstate(all="ignore"):
        return single, solve_fast(single, replace(cfg.fast, refine_cameras=False))


def _stray_curves(track: Track, sol: Solution, cfg: ProcessConfig) -> set[int]:
    """Curves of a track whose median residual is far above the others' (and above
    ``stray_curve_px``): clutter next to a wire that the association took for it. On
    handheld-6wire four such pieces (8-24 px) had turned a wire 6 deg off the others
    (its own curves: 0.4-2.7 px)."""
    r = np.abs(sol.wire_residuals_px)
    ends = np.cumsum([len(c.rays) for c in track.curves])
    med = np.array([np.median(part) for part in np.split(r, ends[:-1])])
    limit = max(cfg.stray_curve_px, 3.0 * float(np.median(med)))
    bad = {i for i, m in enumerate(med) if m > limit}
    left = {c.seq for i, c in enumerate(track.curves) if i not in bad}
    return bad if len(med) > 2 and len(left) >= 2 else set()


def _drop_ground_structures(problem: Problem, assoc: Association, points_enu, cfg, warnings,
                            fit_later: bool = False) -> None:
    """Fence rails, kerbs and road edges look like wires from above: drop the tracks that
    run less than ``min_wire_height_m`` over the ground the SfM points show. With
    ``fit_later`` (each track is fitted alone next) a track placed *under* the ground on
    the association's plane is kept for that fit: it is a mix of curves of different
    wires (random-12/13, crossing flights: every wire lost here was in such a group), and
    the fit alone can take the foreign photos out (``_rescue``)."""
    if points_enu is None or not len(points_enu):
        return
    state = initial_state(problem)
    keep = []
    for ti, track in enumerate(problem.tracks):
        wr = fit_wire(problem, state, ti)
        if len(wr.points_enu) < 2:
            warnings.append(f"a curve group seen in {track.photos} photos does not meet "
                            f"its plane; not taken as a wire")
            continue
        h = height_above_ground(wr.points_enu, points_enu)
        if h is not None and h < cfg.min_wire_height_m and not (fit_later and h < 0):
            warnings.append(_low_curve(track, h))
            continue
        keep.append(track)
    _keep_tracks(problem, keep, assoc, cfg.planes)


def _low_curve(track: Track, h: float) -> str:
    if h < 0:  # two curves that met on some plane under the ground: no real thing
        return (f"a curve seen in {track.photos} photos would lie {-h:.1f} m under the ground "
                f"the SfM points show (curves of different things matched); not taken as a wire")
    return (f"a curve seen in {track.photos} photos runs {h:.1f} m over the ground (a fence, "
            f"kerb or road edge?); not taken as a wire")


# a photo "shows" a wire where curves of it lie along at least this share of the wire's
# in-frame image (a wire segmented in one piece of two, behind a pylon, still counts)
SHOWN_SHARE = 0.5


class PhotoCurves:
    """Each photo's curve pixels in one KD-tree, built once for all the tracks asked."""

    def __init__(self, curves: list) -> None:
        from scipy.spatial import cKDTree

        px: dict[int, list] = {}
        for c in curves:
            px.setdefault(c.seq, []).append(c.px)
        self.trees = {seq: cKDTree(np.vstack(v)) for seq, v in px.items()}


def photos_against(problem: Problem, track: Track, wire_points_enu: np.ndarray,
                   photo_curves: PhotoCurves, cfg: ProcessConfig, doubt_px: float
                   ) -> tuple[list[int], list[int]]:
    """The photos outside ``track`` that would see the wire where its own fit puts it
    (``wire_points_enu``), split into those that show a curve there and those that do not.

    "Would see": in front of the camera and inside the frame along a stretch of the wire,
    unbroken, at least as long in the image as the segmentation's shortest curve
    (``min_length_frac`` of the diagonal: a shorter image is never a curve, so its absence
    says nothing; ``_long_stretches``). "Shows": curves of that photo lie within the
    association's own agreement tolerance (``agree_px`` at 2400 px plus the pose doubt:
    what two curves of one wire differ by) along ``SHOWN_SHARE`` of those stretches.
    Only photos with at least one curve are asked (a photo the segmentation failed on
    tells nothing)."""
    cam = problem.camera
    own = {c.seq for c in track.curves}
    trees = photo_curves.trees
    tol = agree_tol_px(cfg.association, cam, doubt_px)
    min_run = cfg.segmentation.ridge.min_length_frac * float(np.hypot(cam.width, cam.height))
    shown, not_shown = [], []
    for i, seq in enumerate(problem.seqs):
        if seq in own or seq not in trees:
            continue
        uv, front = cam.project(problem.poses0[i], wire_points_enu)
        inside = front & cam.in_image(np.nan_to_num(uv, nan=-1e9))
        seen = _long_stretches(uv, inside, min_run)
        if not seen.any():
            continue
        run = uv[seen]
        near = trees[seq].query(run)[0] <= tol
        (shown if near.mean() >= SHOWN_SHARE else not_shown).append(seq)
    return shown, not_shown


def _long_stretches(uv: np.ndarray, inside: np.ndarray, min_px: float) -> np.ndarray:
    """The points (``uv``: a wire's points in order along it, projected) on unbroken
    in-frame stretches at least ``min_px`` long in the image. Summed over every in-frame
    point, a wire that leaves the frame and comes back counted the jump between as run
    (session 10 review), so two short glimpses made a photo that "would see" it."""
    out = np.zeros(len(inside), bool)
    edges = np.flatnonzero(np.diff(np.concatenate([[0], inside.astype(np.int8), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):  # inside[a:b] is one stretch
        if b - a >= 2 and float(np.sum(np.linalg.norm(np.diff(uv[a:b], axis=0), axis=1))
                                ) >= min_px:
            out[a:b] = True
    return out


def _drop_contradicted(problem: Problem, assoc: Association, curves: list, doubt_px: float,
                       cfg: ProcessConfig, warnings: list[str],
                       fit_cache: dict | None = None) -> None:
    """A track is withheld when more photos outside it would see its wire, where its own
    fit puts it, and show no curve there than photos show it at all (its own plus the
    outside ones that show a curve there).

    Why: two curves of different wires in two photos always meet on some plane (each
    curve's cast is its wire scaled about its camera), and a staircase of such pairs along
    a flight that follows the line is a group of 3-5 photos that fits one catenary well:
    random-10 (oblique, RTK fixed, SfM 0.06 m / 0.12 deg) had 5 such groups, one curve of
    a different wire in each photo, placed 70-125 m beyond the line and 13.6 deg off it,
    and they outvoted the true wires' direction: 0/12 found + 5 extra (the support-first
    grouping took it to 5/12 + 1, this check to 5/12 + 0). Such a wire is
    contradicted by the other photos, which look at the place where it would be and show
    nothing; a real wire is shown by most photos that see its place (the segmentation
    misses some, hence the majority, not a unanimity)."""
    keep = []
    photo_curves = PhotoCurves(curves)
    for t in problem.tracks:
        f = _fitted(problem, t, cfg, fit_cache)
        if f is None or len(f.wire.points_enu) < 2:
            keep.append(t)
            continue
        shown, not_shown = photos_against(problem, t, f.wire.points_enu, photo_curves, cfg,
                                          doubt_px)
        if len(not_shown) > t.photos + len(shown):
            warnings.append(f"a wire seen in {t.photos} photos is withheld: {len(not_shown)} "
                            f"other photos look at where it would be and show no curve "
                            f"there (two wires' curves that meet on a plane where no wire "
                            f"is)")
        else:
            keep.append(t)
    if len(keep) < len(problem.tracks):
        _keep_tracks(problem, keep, assoc, cfg.planes)
