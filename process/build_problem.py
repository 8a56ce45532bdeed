"""From SfM, the pose priors and the associated curves to a :class:`Problem`."""

from __future__ import annotations

import numpy as np

from capture.flightlog import CaptureRecord

from .associate import Association
from .camera_model import CameraModel, Pose
from .problem import PointObs, Problem, Track


def prior_pose(rec: CaptureRecord) -> Pose:
    return Pose.from_quat(rec.q_enu_camera_xyzw, rec.position_enu_m)


def point_observations(camera: CameraModel, seqs: list[int], points_enu: np.ndarray,
                       observations: list[tuple[int, int, np.ndarray]], max_points: int,
                       min_track: int = 3, seed: int = 0) -> PointObs | None:
    """SfM observations of points seen in at least ``min_track`` of the photos (the
    paper's 3; 2 where too few have 3), at most ``max_points`` of them."""
    cam_of = {s: i for i, s in enumerate(seqs)}
    obs = [(pt, cam_of[seq], xy) for pt, seq, xy in observations if seq in cam_of]
    if not obs:
        return None
    pts = np.array([o[0] for o in obs])
    counts = np.bincount(pts, minlength=len(points_enu))
    for need in (min_track, 2):
        keep = np.flatnonzero(counts >= need)
        if len(keep) >= 50 or need == 2:
            break
    if len(keep) == 0:
        return None
    rng = np.random.default_rng(seed)
    if len(keep) > max_points:
        keep = np.sort(rng.choice(keep, max_points, replace=False))
    remap = np.full(len(points_enu), -1)
    remap[keep] = np.arange(len(keep))
    sel = [o for o in obs if remap[o[0]] >= 0]
    xy = camera.undistort_pixels(np.array([o[2] for o in sel]))
    K = camera.K
    px = np.column_stack([K[0, 0] * xy[:, 0] + K[0, 2], K[1, 1] * xy[:, 1] + K[1, 2]])
    return PointObs(remap[np.array([o[0] for o in sel])], np.array([o[1] for o in sel]),
                    np.column_stack([xy, np.ones(len(xy))]), px, len(keep))


def plane_assignment(offsets: list[float], n_planes: int | None) -> tuple[list[int], list[float]]:
    """One plane per wire (``n_planes`` None), or the wires' offsets clustered into
    ``n_planes`` planes (the paper's Fig. 5, there assigned by hand)."""
    if n_planes is None or n_planes >= len(offsets):
        return list(range(len(offsets))), list(offsets)
    order = np.argsort(offsets)
    vals = np.asarray(offsets)[order]
    # 1-D k-means started from the largest gaps
    cuts = np.sort(np.argsort(np.diff(vals))[::-1][: n_planes - 1])
    labels_sorted = np.zeros(len(vals), int)
    for c in cuts:
        labels_sorted[c + 1:] += 1
    for _ in range(20):
        centres = np.array([vals[labels_sorted == k].mean() for k in range(n_planes)])
        labels_sorted = np.argmin(np.abs(vals[:, None] - centres[None]), axis=1)
    labels = np.empty(len(vals), int)
    labels[order] = labels_sorted
    return [int(v) for v in labels], [float(c) for c in centres]


def build_problem(camera: CameraModel, poses: dict[int, Pose], assoc: Association,
                  priors: dict[int, CaptureRecord], points: PointObs | None,
                  n_planes: int | None = None) -> Problem:
    seqs = sorted(poses)
    labels, plane_offsets = plane_assignment(assoc.offsets, n_planes)
    tracks = [Track(g, labels[i], i) for i, g in enumerate(assoc.groups)]
    pr, sig_m, sig_r = [], [], []
    for s in seqs:
        rec = priors.get(s)
        if rec is None or rec.extra.get("no_fix"):
            pr.append(None)
            sig_m.append(None)
            sig_r.append(None)
            continue
        pr.append(prior_pose(rec))
        sig_m.append(np.maximum(np.asarray(rec.position_sigma_or_assumed_m), 1e-3))
        sig_r.append(np.radians(max(rec.attitude_sigma_or_assumed_deg, 0.01)))
    return Problem(camera, seqs, [poses[s] for s in seqs], tracks, len(plane_offsets),
                   assoc.phi, np.array(plane_offsets), points, pr, sig_m, sig_r)
