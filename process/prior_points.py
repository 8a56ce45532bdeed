"""When SfM cannot build a model: its matched features triangulated from the pose priors.

The matching that pycolmap did before the mapper gave up is still in its
database: the verified two-view inlier matches are chained into tracks
(union-find over ``(image, keypoint)``), every track seen in two photos or more
is triangulated from the *prior* poses (least squares to its rays), and points
behind a camera or off their observations by more than ``max_px`` are dropped.
They stand in for the SfM points: the ground check and eps_P use them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .camera_model import CameraModel, Pose
from .problem import PointObs, Problem, State, reprojection_px, retriangulate


def triangulate_from_priors(database: Path, names: dict[str, int], camera: CameraModel,
                            poses: dict[int, Pose], max_px: float
                            ) -> tuple[np.ndarray, list[tuple[int, int, np.ndarray]]]:
    import pycolmap

    if not database.exists():
        return np.zeros((0, 3)), []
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
    return _triangulate(obs, camera, poses, max_px)


def _triangulate(obs, camera: CameraModel, poses: dict[int, Pose], max_px: float):
    if not obs:
        return np.zeros((0, 3)), []
    point = np.array([o[0] for o in obs])
    seqs = sorted(poses)
    cam_of = {s: i for i, s in enumerate(seqs)}
    xy = camera.undistort_pixels(np.array([o[2] for o in obs]))
    K = camera.K
    px = np.column_stack([K[0, 0] * xy[:, 0] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]])
    n = int(point.max()) + 1
    pts = PointObs(point, np.array([cam_of[o[1]] for o in obs]),
                   np.column_stack([xy, np.ones(len(xy))]), px, n)
    p = Problem(camera, seqs, [poses[s] for s in seqs], [], 0, 0.0, np.zeros(0), pts)
    state = State(np.array([poses[s].R_enu_camera for s in seqs]),
                  np.array([poses[s].position_enu_m for s in seqs]), 0.0, np.zeros(0))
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
