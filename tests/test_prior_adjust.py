"""process/prior_points.adjust_priors: pose priors corrected by matched points where SfM's
mapper gave up (random-34: hand-held, RTK fixed, 1.8 deg attitude noise, SfM failed: the
wires were mixed on the priors' cameras).

A synthetic hand-held walk: 11 cameras 7.8 m apart on a straight line (the random family's
hand-held plan), looking up and sideways at points 20-60 m away; the priors' positions are
the truth plus RTK noise (2 cm), their attitudes the truth turned by 1.8 deg each, at
random. The matched points' pixels carry 0.5 px of noise."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from capture.flightlog.records import CaptureRecord
from capture.rotations import rotation_angle_deg
from process.camera_model import CameraModel, Pose
from process.prior_points import adjust_priors


def _common_removed_deg(est: dict[int, Pose], true: dict[int, Pose]) -> np.ndarray:
    """Each camera's rotation error after removing the common rotation of all of them
    (what matches between the photos can tell; the common part stays at the priors')."""
    M = sum(true[s].R_enu_camera @ est[s].R_enu_camera.T for s in est)
    U, _, Vt = np.linalg.svd(M)
    Rc = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return np.array([rotation_angle_deg(Rc @ est[s].R_enu_camera, true[s].R_enu_camera)
                     for s in sorted(est)])


def _walk(rng: np.random.Generator, att_sigma_deg: float, sigmas_in_log: bool = True):
    K = np.array([[1000.0, 0, 640], [0, 1000.0, 480], [0, 0, 1]])
    cam = CameraModel(1280, 960, K, np.zeros(5))
    # camera axes: x along the walk (east), z looking north and 30 deg up, y = z x x
    z = np.array([0.0, np.cos(np.radians(30)), np.sin(np.radians(30))])
    x = np.array([1.0, 0.0, 0.0])
    R = np.column_stack([x, np.cross(z, x), z])
    true = {s: Pose(R, np.array([7.8 * s, 0.0, 1.6])) for s in range(11)}
    X = np.column_stack([rng.uniform(-10, 90, 250), rng.uniform(20, 60, 250),
                         rng.uniform(5, 40, 250)])
    obs = []
    for j, p in enumerate(X):
        for s, pose in true.items():
            q = pose.to_camera(p[None])[0]
            u = K[0, 0] * q[0] / q[2] + K[0, 2] + rng.normal(0, 0.5)
            v = K[1, 1] * q[1] / q[2] + K[1, 2] + rng.normal(0, 0.5)
            if q[2] > 0 and 0 <= u < 1280 and 0 <= v < 960:
                obs.append((j, s, np.array([u, v])))
    priors, records = {}, {}
    for s, pose in true.items():
        turn = Rotation.from_rotvec(rng.normal(0, np.radians(att_sigma_deg), 3)).as_matrix()
        priors[s] = Pose(turn @ pose.R_enu_camera, pose.position_enu_m + rng.normal(0, 0.02, 3))
        q = Rotation.from_matrix(priors[s].R_enu_camera).as_quat()
        records[s] = CaptureRecord(
            s, s * 10**9, tuple(priors[s].position_enu_m), tuple(q),
            (0.02, 0.02, 0.03) if sigmas_in_log else None,
            att_sigma_deg if sigmas_in_log else None)
    return cam, true, priors, records, obs


def test_priors_attitudes_corrected_by_the_matches():
    rng = np.random.default_rng(3)
    cam, true, priors, records, obs = _walk(rng, 1.8)
    before = _common_removed_deg(priors, true)
    doubt_px = 2 * cam.focal_px * np.radians(1.8)
    poses, X, kept, rms0, rms1 = adjust_priors(obs, cam, priors, records, 3 * doubt_px)
    after = _common_removed_deg(poses, true)
    assert np.median(before) > 1.0  # the priors are off as the random family's are
    # 0.5 px keypoint noise over ~100 points per photo at 1000 px focal: the relative
    # attitude to well under 0.1 deg (1.7 px); the priors' own errors were ~2 deg
    assert np.max(after) < 0.1, after
    assert rms1 < 1.0 < rms0  # the points reproject to their noise, not the priors' 30 px
    assert len(kept) > 0.9 * len(obs)
    # positions stay to the RTK sigma (2-3 cm): the matches do not pull them away
    moved = [np.linalg.norm(poses[s].position_enu_m - true[s].position_enu_m) for s in true]
    assert max(moved) < 0.15


def test_priors_kept_when_the_matches_say_nothing():
    """No observation: the priors come back as they were (no SfM points to use)."""
    rng = np.random.default_rng(4)
    cam, true, priors, records, _ = _walk(rng, 1.8)
    poses, X, kept, rms0, rms1 = adjust_priors([], cam, priors, records, 100.0)
    assert poses is priors or all(
        np.allclose(poses[s].R_enu_camera, priors[s].R_enu_camera) for s in priors)
    assert len(X) == 0 and kept == []


def test_priors_without_sigmas_adjusted_at_the_assumed_ones():
    """A log whose writer left the sigmas out (the contract makes them optional): the
    assumed sigmas (capture.flightlog.records) weigh the priors; no crash, the
    attitudes still corrected by the matches."""
    rng = np.random.default_rng(3)
    cam, true, priors, records, obs = _walk(rng, 1.8, sigmas_in_log=False)
    assert all(r.attitude_sigma_deg is None for r in records.values())
    doubt_px = 2 * cam.focal_px * np.radians(1.8)
    poses, X, kept, rms0, rms1 = adjust_priors(obs, cam, priors, records, 3 * doubt_px)
    assert rms1 < 1.0 < rms0
    assert np.max(_common_removed_deg(poses, true)) < 0.1


def test_centres_held_when_the_points_are_too_far_to_see_them():
    """random-45's walk: the matched points far beyond the baselines (its median 2.7 km,
    85 % triangulated under 1.5 deg). A centre off by its RTK sigma moves such a point by
    a hundredth of a pixel, so the matches cannot tell the centres; freed, they went 0.36 m
    (12 sigma) off there (this synthetic walk, without random-45's mismatches, does not
    drift so: freed, its centres stay 0.066 m off like the priors). Held at the priors,
    the attitudes are still corrected."""
    rng = np.random.default_rng(5)
    cam, true, priors, records, _ = _walk(rng, 1.8)
    K = cam.K
    X = np.column_stack([rng.uniform(-2000, 2000, 300), rng.uniform(500, 3000, 300),
                         rng.uniform(50, 800, 300)])
    obs = []
    for j, p in enumerate(X):
        for s, pose in true.items():
            q = pose.to_camera(p[None])[0]
            u = K[0, 0] * q[0] / q[2] + K[0, 2] + rng.normal(0, 1.0)
            v = K[1, 1] * q[1] / q[2] + K[1, 2] + rng.normal(0, 1.0)
            if q[2] > 0 and 0 <= u < 1280 and 0 <= v < 960:
                obs.append((j, s, np.array([u, v])))
    doubt_px = 2 * cam.focal_px * np.radians(1.8)
    poses, X1, kept, rms0, rms1 = adjust_priors(obs, cam, priors, records, 3 * doubt_px)
    assert rms1 < 1.5 < rms0
    # far points leave a slow turn along the walk (against their depths) to 0.25 deg at its
    # ends; the priors' own errors were 1.4-5.8 deg
    assert np.max(_common_removed_deg(poses, true)) < 0.3
    assert np.median(_common_removed_deg(priors, true)) > 1.0
    # the centres are the priors' (RTK, 2-3 cm), not moved by points that cannot see them
    assert all(np.allclose(poses[s].position_enu_m, priors[s].position_enu_m) for s in priors)
