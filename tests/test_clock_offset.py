"""The photos' clock offset against the priors', measured from the cameras (issue #11).

Synthetic flights with exact geometry: the true cameras, an SfM that is right in shape
(the true cameras moved by a small similarity, as a georegistration onto shifted priors
leaves them), RTK priors taken ``DT_S`` after the photos (``prior = true + v dt``) with
their noise. Two passes flown in opposite directions tell ``dt``; one straight pass at
constant speed does not, and then nothing may change.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from capture.flightlog import CaptureRecord
from process.build_problem import build_problem
from process.camera_model import CameraModel, Pose
from process.clock_offset import corrected, fit_clock_offset, prior_velocities

DT_S = 0.07  # the family draws -0.1..0.1 s (sim/random_scene.py clock_offset_s)
SPEED = 4.0  # m/s, the family's drone passes
SPACING_S = 1.5  # between photos
SIGMA_H, SIGMA_V = 0.02, 0.035  # RTK fixed
T0 = 1_780_308_000_000_000_000


def _flight(passes: int, rng: np.random.Generator):
    """True poses and the priors' records: ``passes`` passes along east, the second
    flown back west 8 m further north and 5 m higher, a U-turn's pause between them."""
    true, recs = {}, {}
    seq, t = 0, 0.0
    R = Rotation.from_euler("xyz", [-100.0, 0.0, 0.0], degrees=True).as_matrix()
    for k in range(passes):
        direction = 1.0 if k % 2 == 0 else -1.0
        for i in range(8):
            x = (i * SPEED * SPACING_S) if direction > 0 else (7 - i) * SPEED * SPACING_S
            c = np.array([x, 8.0 * k, 30.0 + 5.0 * k])
            wob = Rotation.from_rotvec(rng.normal(0, np.radians(0.5), 3)).as_matrix()
            true[seq] = Pose(wob @ R, c)
            v = np.array([direction * SPEED, 0.0, 0.0])
            prior_c = c + v * DT_S + rng.normal(0, [SIGMA_H, SIGMA_H, SIGMA_V])
            att = Rotation.from_rotvec(rng.normal(0, np.radians(0.3), 3)).as_matrix()
            q = Rotation.from_matrix(att @ wob @ R).as_quat()
            recs[seq] = CaptureRecord(
                seq=seq, stamp_ns=T0 + round(t * 1e9),
                position_enu_m=tuple(prior_c.tolist()), q_enu_camera_xyzw=tuple(q.tolist()),
                position_sigma_m=(SIGMA_H, SIGMA_H, SIGMA_V), attitude_sigma_deg=0.5)
            seq += 1
            t += SPACING_S
        t += 20.0  # the U-turn
    return true, recs


def _sfm(true: dict[int, Pose], recs: dict[int, CaptureRecord]) -> dict[int, Pose]:
    """The true cameras as a georegistration onto the shifted priors places them: moved
    by the priors' mean shift, and by a small rotation and scale error."""
    shift = np.mean([np.asarray(recs[s].position_enu_m) - true[s].position_enu_m
                     for s in true], axis=0)
    Rs = Rotation.from_rotvec(np.radians([0.15, -0.1, 0.2])).as_matrix()
    m = np.mean([q.position_enu_m for q in true.values()], axis=0)
    return {s: Pose(Rs @ q.R_enu_camera, m + shift + 1.0015 * Rs @ (q.position_enu_m - m))
            for s, q in true.items()}


def test_velocities_are_differenced_within_each_pass() -> None:
    _, recs = _flight(2, np.random.default_rng(1))
    v = prior_velocities(recs)
    assert len(v) == 16
    vx = np.array([v[s][0] for s in sorted(v)])
    # RTK noise over 1.5 s: 2 cm / 1.5 s ~ 0.02 m/s
    assert np.all(np.abs(vx[:8] - SPEED) < 0.1) and np.all(np.abs(vx[8:] + SPEED) < 0.1)


def test_two_opposite_passes_tell_the_clock_offset_and_correct_the_priors() -> None:
    rng = np.random.default_rng(2)
    true, recs = _flight(2, rng)
    sfm = _sfm(true, recs)
    fit, _ = fit_clock_offset(sfm, recs)
    assert fit.applied
    assert abs(fit.dt_s - DT_S) < max(3 * fit.sigma_s, 0.005)
    moved, _, fixed, used = corrected(sfm, recs, set(sfm))
    assert used == fit
    centres = {s: np.asarray(r.position_enu_m) for s, r in fixed.items()}
    err_prior = np.median([np.linalg.norm(np.asarray(recs[s].position_enu_m)
                                          - true[s].position_enu_m) for s in true])
    err_fixed = np.median([np.linalg.norm(centres[s] - true[s].position_enu_m) for s in true])
    err_sfm = np.median([np.linalg.norm(sfm[s].position_enu_m - true[s].position_enu_m)
                         for s in true])
    err_moved = np.median([np.linalg.norm(moved[s].position_enu_m - true[s].position_enu_m)
                           for s in true])
    # the priors were v dt = 0.28 m off; corrected, their own noise (~3 cm) is left
    assert err_prior > 0.25 and err_fixed < 0.05
    # the cameras: 0.27 deg and 1500 ppm off over a 40 m flight -> the priors' level
    assert err_sfm > 0.04 and err_moved < 0.025


def test_one_straight_pass_leaves_everything_as_it_was() -> None:
    rng = np.random.default_rng(3)
    true, recs = _flight(1, rng)
    sfm = _sfm(true, recs)
    moved, _, fixed, fit = corrected(sfm, recs, set(sfm))
    assert fit is not None and not fit.applied  # a common shift along the path: unseen
    assert moved is sfm and fixed is recs


def test_photos_sfm_did_not_place_neither_bias_the_fit_nor_move_with_it() -> None:
    """A photo SfM could not register sits at its own prior (reconstruct): its row says
    "no offset" whatever the clock. Fitted on the registered ones only, ``dt`` holds; the
    unregistered camera goes to its corrected prior."""
    rng = np.random.default_rng(5)
    true, recs = _flight(2, rng)
    sfm = _sfm(true, recs)
    unplaced = {1, 3, 5, 9, 11, 13}
    poses = {s: (Pose.from_quat(recs[s].q_enu_camera_xyzw, recs[s].position_enu_m)
                 if s in unplaced else p) for s, p in sfm.items()}
    registered = set(poses) - unplaced
    moved, _, fixed, fit = corrected(poses, recs, registered)
    assert fit.applied and abs(fit.dt_s - DT_S) < max(3 * fit.sigma_s, 0.005)
    for s in unplaced:
        assert np.allclose(moved[s].position_enu_m, fixed[s].position_enu_m)
        assert np.linalg.norm(moved[s].position_enu_m - true[s].position_enu_m) < 0.1
    # fitted on every pose (the unregistered at their priors), dt is pulled towards 0
    biased, _ = fit_clock_offset(poses, recs)
    assert abs(biased.dt_s - DT_S) > abs(fit.dt_s - DT_S)


def test_the_points_move_with_the_cameras() -> None:
    """The SfM points and the cameras in one frame after the correction: each point lies
    in the same direction from each camera before and after (a similarity keeps it)."""
    rng = np.random.default_rng(6)
    true, recs = _flight(2, rng)
    sfm = _sfm(true, recs)
    points = np.array([[10.0, 30.0, 12.0], [30.0, 25.0, 8.0], [50.0, 40.0, 15.0]])
    moved, points_after, _, fit = corrected(sfm, recs, set(sfm), points)
    assert fit.applied and not np.allclose(points_after, points)

    def directions(pose: Pose, pts: np.ndarray) -> np.ndarray:
        d = pose.to_camera(pts)
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    for s in (0, 7, 12):
        assert np.allclose(directions(sfm[s], points), directions(moved[s], points_after),
                           atol=1e-9)


def test_the_corrected_records_are_the_final_solves_priors() -> None:
    """The final solve's prior rows: without the correction they are the log's centres,
    0.28 m off along the passes."""
    from process.associate import Association

    rng = np.random.default_rng(4)
    true, recs = _flight(2, rng)
    sfm = _sfm(true, recs)
    cam = CameraModel.simple(1200, 800, 1000.0)
    assoc = Association(groups=[], offsets=[], phi=0.0)
    moved, _, fixed, fit = corrected(sfm, recs, set(sfm))
    assert fit.applied
    p = build_problem(cam, moved, assoc, fixed, None)
    err = [np.linalg.norm(p.priors[i].position_enu_m - true[s].position_enu_m)
           for i, s in enumerate(p.seqs)]
    assert np.median(err) < 0.05
