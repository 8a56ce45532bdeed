"""The roll about a straight flight path: what sets it after the SfM -> enu alignment.

On a straight pass the priors' centres leave the rotation about the path free, and the
attitude priors' gravity sets it (bench/accuracy.py: on random-5 and random-24, RTK, the
common rotation after the alignment lay about the path and made most of the wires'
error). The run says so when it leaves the scene worse placed than the priors' sigma."""

from __future__ import annotations

import numpy as np

from capture.flightlog import CaptureRecord
from process.camera_model import Pose
from process.sfm import roll_about_path


def _flight(heights_m: tuple[float, ...], n: int = 12, sigma_m: float = 0.03,
            attitude_deg: float = 1.0):
    """Photos every 5 m along east at each height, looking north; scene points 40 m north."""
    R = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # camera x east, z north, y down
    poses, priors = {}, {}
    for h in heights_m:
        for i in range(n):
            seq = len(poses)
            c = np.array([5.0 * i, 0.0, h])
            poses[seq] = Pose(R, c)
            priors[seq] = CaptureRecord(
                seq=seq, stamp_ns=seq, position_enu_m=tuple(c), q_enu_camera_xyzw=(
                    0.7071068, 0.0, 0.0, 0.7071068), position_sigma_m=(sigma_m,) * 3,
                attitude_sigma_deg=attitude_deg, gravity_camera=(0.0, 1.0, 0.0))
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(0, 55, 500), np.full(500, 40.0),
                              rng.uniform(-5, 25, 500)])
    return poses, priors, points


def test_a_straight_pass_rests_on_the_attitude_priors() -> None:
    poses, priors, points = _flight((20.0,))
    roll = roll_about_path(poses, priors, points)
    assert roll is not None and roll.from_positions_deg == np.inf
    # 12 independent gravity directions of 1 deg each: 1/sqrt(12) deg
    assert abs(roll.sigma_deg - 1.0 / np.sqrt(12)) < 1e-9
    assert 40.0 <= roll.scene_m <= 48.0  # the points 40 m off the line, some above it
    assert roll.scene_error_m > 0.03
    assert roll.warning and "straight line" in roll.warning and "--gcp" in roll.warning


def test_two_passes_at_other_heights_fix_the_roll() -> None:
    poses, priors, points = _flight((15.0, 25.0))
    roll = roll_about_path(poses, priors, points)
    # 24 centres 5 m off the axis at 3 cm: 0.03 / (5 sqrt(24)) rad
    assert abs(np.radians(roll.from_positions_deg) - 0.03 / (5.0 * np.sqrt(24))) < 1e-6
    assert roll.from_positions_deg < roll.from_gravity_deg
    assert roll.warning is None


def test_no_warning_where_the_priors_are_as_loose_as_the_roll() -> None:
    # standalone GNSS of 3 m: the roll's 0.29 deg at 40 m (0.2 m) is within the priors'
    # own doubt; nothing more to say than the positions' sigma already says
    poses, priors, points = _flight((20.0,), sigma_m=3.0)
    roll = roll_about_path(poses, priors, points)
    assert roll.scene_error_m < 3.0 and roll.warning is None
