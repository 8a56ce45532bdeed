"""When SfM cannot build a model: its matched features triangulated from the pose priors.

The matching that pycolmap did before the mapper gave up is still in its
database: the verified two-view inlier matches are chained into tracks
(union-find over ``(image, keypoint)``), every track seen in two photos or more
is triangulated from the *prior* poses (least squares to its rays), and points
behind a camera or off their observations by more than ``max_px`` are dropped.
They stand in for the SfM points: the ground check and eps_P use them. Before that,
``adjust_priors`` corrects the priors on those matches (a bundle adjustment in which
each prior is a measurement at its own sigma).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .camera_model import CameraModel, Pose
from .problem import (PointObs, Problem, apply_increments, initial_state, reprojection_px,
                      retriangulate)
from .wire_residuals import robust


def matched_observations(database: Path, names: dict[str, int], poses: dict[int, Pose]
                         ) -> list[tuple[int, int, np.ndarray]]:
    """SfM's verified matches chained into tracks: (track id, seq, raw pixel) of every
    track seen in two of the photos of ``poses`` or more, once per photo."""
    import pycolmap

    if not database.exists():
        return []
    db = pycolmap.Database.open(str(database))
    try:
        seq_of = {im.image_id: names[im.name] for im in db.read_all_images()
                  if im.name in names and names[im.name] in poses}
        keypoints = {i: np.asarray(db.read_keypoints(i))[:, :2] for i in seq_of}
        pair_ids, geometries = db.read_two_view_geometries()
        parent: dict[tuple[int, int], tuple[int, int]] = {}

        def find(x):
            while parent.setdefault(x, x) != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        for pid, geo in zip(pair_ids, geometries):
            i1, i2 = pycolmap.pair_id_to_image_pair(pid)
            if i1 not in seq_of or i2 not in seq_of:
                continue
            for k1, k2 in np.asarray(geo.inlier_matches):
                a, b = find((i1, int(k1))), find((i2, int(k2)))
                if a != b:
                    parent[a] = b
    finally:
        db.close()
    tracks: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for node in list(parent):
        tracks.setdefault(find(node), []).append(node)
    obs = []
    n_tracks = 0
    for members in tracks.values():
        images = {m[0] for m in members}
        if len(images) < 2 or len(images) != len(members):  # a track seen twice in a photo
            continue
        obs.extend((n_tracks, seq_of[img], keypoints[img][kp]) for img, kp in members)
        n_tracks += 1
    return obs


def _point_problem(obs, camera: CameraModel, poses: dict[int, Pose], seqs: list[int]
                   ) -> Problem:
    """A problem of the cameras ``seqs`` (at ``poses``) and the points of ``obs`` (point
    id, seq, raw pixel; ids 0..n-1), no wires: what reprojection_px and retriangulate
    take."""
    point = np.array([o[0] for o in obs])
    cam_of = {s: i for i, s in enumerate(seqs)}
    xy = camera.undistort_pixels(np.array([o[2] for o in obs]))
    K = camera.K
    px = np.column_stack([K[0, 0] * xy[:, 0] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]])
    pts = PointObs(point, np.array([cam_of[o[1]] for o in obs]),
                   np.column_stack([xy, np.ones(len(xy))]), px, int(point.max()) + 1)
    return Problem(camera, seqs, [poses[s] for s in seqs], [], 0, 0.0, np.zeros(0), pts)


def _triangulate(obs, camera: CameraModel, poses: dict[int, Pose], max_px: float):
    """The points of ``obs`` triangulated from ``poses``; those off by more than
    ``max_px`` in a photo or behind a camera left out (ids renumbered)."""
    if not obs:
        return np.zeros((0, 3)), []
    p = _point_problem(obs, camera, poses, sorted(poses))
    pts, point, n = p.points, p.points.point, p.points.n_points
    state = initial_state(p)
    X = retriangulate(p, state)
    err = np.linalg.norm(reprojection_px(p, state, X), axis=1)
    depth = np.einsum("mji,mj->mi", state.R[pts.cam], X[point] - state.c[pts.cam])[:, 2]
    bad = np.zeros(n, bool)
    np.logical_or.at(bad, point, (err > max_px) | (depth <= 0))
    keep = np.flatnonzero(~bad)
    remap = np.full(n, -1)
    remap[keep] = np.arange(len(keep))
    out = [(int(remap[o[0]]), o[1], np.asarray(o[2], float)) for o in obs if remap[o[0]] >= 0]
    return X[keep], out


# Keypoint localisation noise of SIFT at the scale the matches were found: about a pixel
# (the SfM runs of the built-in scenes end at a mean reprojection error of 0.5-1.1 px).
KEYPOINT_SIGMA_PX = 1.0
# Residuals beyond this many sigmas count linearly (Huber, scipy's loss; ROBUST_ROWS):
# a verified match can still be a repeated texture, and one such point must not turn a
# camera; a prior more than 3 of its sigmas off the matches counts linearly too. 3 sigma
# is the usual inlier bound of a Gaussian error, not a tuned choice. Measured against
# Gaussian priors with only the matches robust (soft_l1), whole chain from kept SfM
# (lead, session 10, /tmp/ha9/chain.py): random-34 4/11 + 4 (0.72 m) vs 6/11 + 3
# (0.42 m), random-30 3/12 + 1 vs 0/12 + 3: no winner on two flights; kept as measured
ROBUST_SIGMAS = 3.0
# Points the adjustment uses at most: 500 points seen in two photos or more give at least
# 2000 residuals for 6 unknowns per camera (30 cameras: 11x over-determined); all the
# points of random-34 (12 000 observations) only slowed the numerical Jacobian (HA,
# session 10: 84 s against 13 s, the same corrections)
ADJUST_POINTS = 500
# Which rows get the robust loss: "all" (scipy's Huber on the matches and both kinds of
# prior), "matches+attitude" (soft_l1 on those, the positions Gaussian), "matches" (both
# priors Gaussian). Measured on every SfM-failed tuning seed found (hand-held/oblique RTK
# fixed: 45, 34, 30; none among 54, 61, 67, 71, 78, 79, 88, 95), whole chain from kept SfM
# (/tmp/ha11/chain.py, HA session 11), found + extra: centres free (session 10's
# behaviour) "all" 0/12+7, 4/11+4, 3/12+1 = 7 + 12; centres held where the points cannot
# see them (centres_seen, all three here) "all" 2/12+5, 4/11+4, 2/12+1 = 8 + 10,
# "matches" 3/12+3, 3/11+5, 1/12+3 = 7 + 11. With the centres held the kinds differ
# little in the cameras (random-45 relative attitude 0.17-0.18 deg each); "all" kept
ROBUST_ROWS = "all"


def centres_seen(p: Problem, X: np.ndarray, sigma_m: np.ndarray) -> bool:
    """Whether the matched points could tell the cameras' centres better than their priors:
    a centre off by its sigma moves a point at depth ``d`` by ``focal * sigma / d`` pixels;
    below the keypoints' own noise (KEYPOINT_SIGMA_PX) for the median camera the matches
    cannot see it, and freeing the centres only lets ill-conditioned far points pull them
    (random-45: hand-held, RTK fixed 2-3 cm, median matched point 2.7 km away, 85 % of
    them triangulated under 1.5 deg: the free centres went 0.36 m off, 12 sigma)."""
    pts, focal = p.points, float(p.camera.K[0, 0])
    state = initial_state(p)
    depth = np.einsum("mji,mj->mi", state.R[pts.cam], X[pts.point] - state.c[pts.cam])[:, 2]
    seen = []
    for i in range(len(p.seqs)):
        d = depth[(pts.cam == i) & (depth > 0)]
        if len(d):
            seen.append(focal * float(np.mean(sigma_m[i])) / float(np.median(d)))
    return bool(seen) and float(np.median(seen)) >= KEYPOINT_SIGMA_PX


def adjust_priors(obs, camera: CameraModel, poses: dict[int, Pose], records: dict,
                  max_px: float, robust_rows: str | None = None,
                  free_centres: bool | None = None
                  ) -> tuple[dict[int, Pose], np.ndarray, list, float, float]:
    """The pose priors corrected by the matched points: a bundle adjustment of the cameras
    in which each prior is a measurement with its own sigma (attitude, position; Huber
    beyond ROBUST_SIGMAS like the matches) and the points are re-triangulated from the
    current cameras at every step.

    Why: where SfM's mapper gives up, the matches it verified still tie the photos
    together. The priors' attitude errors (0.2-3 deg, independent per photo) move each
    photo's wire by ``focal * sigma``: 30 px at 1.8 deg and 1000 px focal, more than
    the image spacing of neighbouring conductors, and the association then mixed wires
    (random-34: hand-held, RTK fixed, 1.77 deg, SfM failed: 1/11 found + 8 extra; with the
    true cameras 8/11 + 1). What the matches cannot see (e.g. a turn of all cameras about
    the line through them, on a straight walk) stays where the priors put it, to their
    sigma over sqrt(photos). The centres take part only where the points could see them
    (``centres_seen``; ``free_centres`` forces it): else they stay at the priors and only
    the attitudes are adjusted.

    ``obs``: (point id, seq, raw pixel) as ``matched_observations`` reads them. Returns
    the corrected poses, the points and observations triangulated from them, and the
    observations' rms reprojection error (px) before and after."""
    from scipy.optimize import least_squares

    seqs = sorted(s for s in poses if s in records)
    X0, kept = _triangulate(obs, camera, poses, max_px)
    if len(seqs) < 2 or not kept:
        return poses, X0, kept, float("nan"), float("nan")
    cam_of = {s: i for i, s in enumerate(seqs)}
    ids = np.unique([o[0] for o in kept if o[1] in cam_of])
    use = set(ids[np.linspace(0, len(ids) - 1, min(len(ids), ADJUST_POINTS)).astype(int)].tolist())
    renum = {k: i for i, k in enumerate(sorted(use))}
    sub = [(renum[o[0]], o[1], o[2]) for o in kept if o[1] in cam_of and o[0] in use]
    p = _point_problem(sub, camera, poses, seqs)
    # a record without sigmas (a writer that left them out) gets the assumed ones
    sig_rad = np.radians([max(records[s].attitude_sigma_or_assumed_deg, 1e-3) for s in seqs])
    sig_m = np.array([np.maximum(np.asarray(records[s].position_sigma_or_assumed_m, float),
                                 1e-3) for s in seqs])

    if free_centres is None:
        free_centres = centres_seen(p, X0[sorted(use)], sig_m)
    k = 6 if free_centres else 3

    def state(x: np.ndarray):
        w = x.reshape(-1, k)
        dc = w[:, 3:] if free_centres else np.zeros((len(seqs), 3))
        return apply_increments(p, w[:, :3], dc, 0.0, np.zeros(0))

    kind = ROBUST_ROWS if robust_rows is None else robust_rows
    if kind not in ("all", "matches+attitude", "matches"):
        raise ValueError(f"robust_rows: {kind!r}")

    def soft(r: np.ndarray, on: bool) -> np.ndarray:
        return robust(r, ROBUST_SIGMAS, "soft_l1")[0] if on and kind != "all" else r

    def residuals(x: np.ndarray) -> np.ndarray:
        # the points re-triangulated from the current cameras (variable projection)
        w = x.reshape(-1, k)
        r = reprojection_px(p, state(x)).ravel() / KEYPOINT_SIGMA_PX
        return np.concatenate([soft(r, True),
                               soft((w[:, :3] / sig_rad[:, None]).ravel(),
                                    kind == "matches+attitude"),
                               (w[:, 3:] / sig_m[:, :k - 3]).ravel()])

    x0 = np.zeros(k * len(seqs))
    before = float(np.sqrt(np.mean(reprojection_px(p, state(x0)) ** 2)))
    # "all": scipy's Huber on every row; otherwise soft_l1 (robust()) on the rows named
    fit = least_squares(residuals, x0, loss="huber" if kind == "all" else "linear",
                        f_scale=ROBUST_SIGMAS if kind == "all" else 1.0, x_scale="jac",
                        max_nfev=50)  # a cap on a slow fit (numerical Jacobian), not tuned
    st = state(fit.x)
    after = float(np.sqrt(np.mean(reprojection_px(p, st) ** 2)))
    if not after < before:  # the matches told nothing better than the priors
        return poses, X0, kept, before, before
    out = dict(poses)
    out.update({s: Pose(st.R[i], st.c[i]) for i, s in enumerate(seqs)})
    X, kept2 = _triangulate(obs, camera, out, max_px)
    return out, X, kept2, before, after
