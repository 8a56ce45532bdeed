"""The pose-prior model on synthetic telemetry with a known truth (no sockets)."""

from __future__ import annotations

import itertools

import numpy as np

from capture.flightlog import CameraMount
from capture.geo import EnuFrame
from capture.pose_prior import STALE_PERIODS, TelemetryBuffers, capture_record
from capture.rotations import axis_angle_matrix, matrix_to_quat

FRAME = EnuFrame(43.72, 10.40, 50.0)
MOUNT = CameraMount((0.5, 0.5, 0.5, 0.5))
FIX_PERIOD_NS = 100_000_000  # 10 Hz
ATT_PERIOD_NS = 20_000_000  # 50 Hz
SIGMA_FIX_M = 0.5


def true_state(t_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Flight along a circle of radius 200 m at 25 m/s (a = 3.1 m/s^2), climbing 2 m/s."""
    w = 25.0 / 200.0
    p = np.array([200 * np.sin(w * t_s), 200 * (1 - np.cos(w * t_s)), 2.0 * t_s])
    v = np.array([25 * np.cos(w * t_s), 25 * np.sin(w * t_s), 2.0])
    return p, v


def buffers_until(t_end_s: float, *, start_s: float = 0.0, velocity: bool = True
                  ) -> TelemetryBuffers:
    b = TelemetryBuffers()
    b.set_accuracy(SIGMA_FIX_M, 2 * SIGMA_FIX_M, 3)
    for k in range(int(start_s * 1e9) // ATT_PERIOD_NS, int(t_end_s * 1e9) // ATT_PERIOD_NS + 1):
        t = k * ATT_PERIOD_NS
        yaw = np.pi / 2 - 25.0 / 200.0 * t / 1e9  # NED yaw along the track
        b.add_attitude(t, matrix_to_quat(axis_angle_matrix([0, 0, 1], yaw)), "ATTITUDE")
    for k in range(int(start_s * 1e9) // FIX_PERIOD_NS, int(t_end_s * 1e9) // FIX_PERIOD_NS + 1):
        t = k * FIX_PERIOD_NS
        p, v = true_state(t / 1e9)
        lat, lon, alt = FRAME.to_geodetic(p)
        b.add_position(t, lat, lon, alt, (v[1], v[0], -v[2]) if velocity else None)
    return b


def prior_error(b: TelemetryBuffers, t_s: float, sync_sigma_s: float = 0.0):
    rec = capture_record(0, 0, int(t_s * 1e9), b, FRAME, MOUNT, sync_sigma_s=sync_sigma_s)
    assert rec is not None
    return np.asarray(rec.position_enu_m) - true_state(t_s)[0], rec


def test_interpolated_prior_between_fixes() -> None:
    b = buffers_until(10.0)
    err, rec = prior_error(b, 5.05)
    # the chord of a 200 m circle over 0.1 s leaves the arc by v^2 dt^2 / (8 R) = 0.4 mm
    assert np.all(np.abs(err) < 0.005)
    assert rec.fix_age_ms == 50 and rec.extra["position_extrapolated_s"] == 0
    assert not rec.extra["stale"]
    assert abs(rec.position_sigma_m[0] - SIGMA_FIX_M) < 0.01


def test_extrapolated_with_the_velocity_and_its_sigma_covers_it() -> None:
    """A fix 400 ms old at 25 m/s: carried as is it is 10 m off; carried with the velocity,
    the turn leaves 0.25 m, within the sigma's motion part."""
    b = buffers_until(5.0)
    for dt in (0.1, 0.2, 0.4, 1.0, 2.0):
        err, rec = prior_error(b, 5.0 + dt)
        a = 25.0**2 / 200.0
        assert np.linalg.norm(err[:2]) < 0.5 * a * dt**2 * 1.05 + 0.01
        motion = np.sqrt(rec.position_sigma_m[0] ** 2 - SIGMA_FIX_M**2)
        assert np.all(np.abs(err[:2]) <= 3 * motion), (dt, err, motion)
        assert rec.extra["position_extrapolated_s"] == dt
    fix = b.latest_fix()
    assert fix is not None
    held = FRAME.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m) - true_state(5.4)[0]
    assert np.linalg.norm(held) > 9.5  # what the old prior did


def test_sigma_grows_with_age_and_speed_and_stale_is_marked() -> None:
    b = buffers_until(5.0)
    sig = [prior_error(b, 5.0 + dt)[1].position_sigma_m[0] for dt in (0.05, 0.2, 0.5, 2, 10)]
    assert all(a < b for a, b in itertools.pairwise(sig)), sig
    limit_s = STALE_PERIODS * ATT_PERIOD_NS / 1e9  # the faster stream goes stale first
    assert not prior_error(b, 5.0 + 0.8 * limit_s)[1].extra["stale"]
    assert prior_error(b, 5.0 + 1.2 * limit_s)[1].extra["stale"]
    # the clock sync's error, times 25 m/s
    _, slow = prior_error(b, 4.95, sync_sigma_s=0.0)
    _, unsure = prior_error(b, 4.95, sync_sigma_s=0.1)
    assert abs(np.hypot(unsure.position_sigma_m[0], 0) ** 2 - slow.position_sigma_m[0] ** 2
               - (25 * 0.1) ** 2) < 0.05
    # attitude held past its last sample: its sigma grows with the turn rate x age
    assert unsure.attitude_sigma_deg >= slow.attitude_sigma_deg
    _, old_att = prior_error(b, 6.0)
    assert old_att.attitude_sigma_deg > 5  # 1 s at 7.2 deg/s, and the stale floor


def test_fixes_without_velocity_use_their_differences() -> None:
    b = buffers_until(5.0, velocity=False)
    err, rec = prior_error(b, 5.3)
    assert np.linalg.norm(err[:2]) < 1.0  # 7.5 m had it been held
    motion = np.sqrt(rec.position_sigma_m[0] ** 2 - SIGMA_FIX_M**2)
    assert np.all(np.abs(err[:2]) <= 3 * motion)
