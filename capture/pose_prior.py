"""The pose prior of a photo, from the autopilot's telemetry, with an honest sigma.

Attitude samples (ATTITUDE_QUATERNION or ATTITUDE) and GNSS fixes
(GLOBAL_POSITION_INT with GPS_RAW_INT's accuracy, and the velocity the
autopilot reports with them or in LOCAL_POSITION_NED) are buffered on the
autopilot's boot clock. For the middle of an exposure the attitude is slerped
and the position interpolated between the samples around it; past the newest
fix the position is carried forward with the autopilot's velocity. The result
becomes the contract's ``wirescan.Capture`` record through the camera mount.

The sigma says what the prior does not know: the fix's own accuracy, the
clock-sync error times the speed (or the angular rate), what interpolating
over the gap between samples can miss under the accelerations seen around
it, and what extrapolating past the newest sample can miss (velocity error
times age, half the acceleration times age squared). A prior whose nearest
sample is further than :data:`STALE_PERIODS` sample periods away is marked
``stale``.
"""

from __future__ import annotations

import bisect
import math
import threading
from collections import deque
from dataclasses import dataclass
from itertools import pairwise

import numpy as np

from .flightlog import CameraMount, CaptureRecord
from .geo import EnuFrame
from .rotations import R_ENU_NED, matrix_to_quat, quat_to_matrix, rotation_angle_deg, slerp

GPS_FIX_RTK_FLOAT = 5
GPS_FIX_RTK_FIXED = 6
DEFAULT_UERE_M = 1.5  # range error a DOP multiplies when no accuracy is reported
# A prior is stale when its nearest sample is further away than this many of the stream's
# own sample periods (median interval). One lost sample is normal on a radio link: the
# nearest sample is then up to 2 periods away when carrying past it; beyond 2.5 at least
# two consecutive samples are missing, i.e. the stream stopped rather than jittered.
STALE_PERIODS = 2.5
# Velocity accuracy when the autopilot reports none (GPS_RAW_INT.vel_acc = 0): GNSS Doppler
# velocity is good to ~0.1 m/s (u-blox M8 spec 0.05 m/s); an EKF's output, as
# GLOBAL_POSITION_INT gives it, lags in manoeuvres: 0.5 m/s covers both.
DEFAULT_VELOCITY_SIGMA_M_S = 0.5
# With no velocity at all (a single fix): a survey drone's cruise speed as the unknown.
NO_VELOCITY_SIGMA_M_S = 10.0
# Accelerations are taken from the telemetry (velocity and rate changes between samples
# within this window of the exposure); the floor stands for a manoeuvre that falls between
# samples: 1 m/s^2 (0.1 g) and 10 deg/s^2, a survey flight's gentle corrections.
MOTION_WINDOW_NS = 2_000_000_000
MIN_ACCEL_M_S2 = 1.0
MIN_ANGULAR_ACCEL_RAD_S2 = math.radians(10.0)


@dataclass(frozen=True)
class Fix:
    boot_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    sigma_h_m: float
    sigma_v_m: float
    fix_type: int
    velocity_ned_m_s: tuple[float, float, float] | None = None
    sigma_velocity_m_s: float = DEFAULT_VELOCITY_SIGMA_M_S


def gnss_sigmas(fix_type: int, eph: int, epv: int, h_acc_mm: int = 0, v_acc_mm: int = 0
                ) -> tuple[float, float]:
    """1-sigma horizontal/vertical accuracy (m) from GPS_RAW_INT.

    The receiver's own accuracy (h_acc/v_acc, MAVLink 2) wins; else the DOPs
    (eph/epv, x100) times a range error that depends on the fix type.
    """
    if h_acc_mm > 0 and v_acc_mm > 0:
        return h_acc_mm / 1000.0, v_acc_mm / 1000.0
    uere = {GPS_FIX_RTK_FIXED: 0.02, GPS_FIX_RTK_FLOAT: 0.3}.get(fix_type, DEFAULT_UERE_M)
    hdop = eph / 100.0 if 0 < eph < 65535 else 2.0
    vdop = epv / 100.0 if 0 < epv < 65535 else 1.5 * hdop
    return hdop * uere, vdop * uere


@dataclass(frozen=True)
class AttitudeEstimate:
    R_ned_body: np.ndarray
    age_ms: float  # distance in time to the nearest sample used
    sigma_rad: float  # interpolation/extrapolation and timing error (not the source's own)
    period_s: float | None  # the stream's median sample interval


@dataclass(frozen=True)
class PositionEstimate:
    lat_deg: float
    lon_deg: float
    alt_m: float
    offset_ned_m: np.ndarray  # to add to (lat, lon, alt): the velocity extrapolation
    velocity_ned_m_s: np.ndarray
    sigma_h_m: float  # fix accuracy and motion terms together
    sigma_v_m: float
    fix_sigma_h_m: float  # the fix's own accuracy alone
    fix_sigma_v_m: float
    age_ms: float
    extrapolated_s: float  # 0 when between two fixes
    period_s: float | None


class TelemetryBuffers:
    """Recent attitude, fixes and velocities, on the boot clock; thread-safe."""

    def __init__(self, seconds: float = 30.0) -> None:
        self._lock = threading.Lock()
        self._att_t: deque[int] = deque()
        self._att_q: deque[np.ndarray] = deque()
        self._fixes: deque[Fix] = deque()
        self._vel: deque[tuple[int, np.ndarray]] = deque()  # LOCAL_POSITION_NED
        self._keep_ns = int(seconds * 1e9)
        self._accuracy: tuple[float, float, int, float] | None = None  # from GPS_RAW_INT
        self.attitude_source = ""

    # ------------------------------------------------------------------ samples
    def add_attitude(self, boot_ns: int, q_ned_body_xyzw: np.ndarray, source: str) -> None:
        with self._lock:
            if self._att_t and boot_ns <= self._att_t[-1]:
                if boot_ns < self._att_t[-1] - 1_000_000_000:  # a clock jump: start afresh
                    self._att_t.clear()
                    self._att_q.clear()
                else:
                    return
            self._att_t.append(boot_ns)
            self._att_q.append(np.asarray(q_ned_body_xyzw, float))
            self.attitude_source = source
            while self._att_t and self._att_t[0] < boot_ns - self._keep_ns:
                self._att_t.popleft()
                self._att_q.popleft()

    def set_accuracy(self, sigma_h_m: float, sigma_v_m: float, fix_type: int,
                     sigma_velocity_m_s: float | None = None) -> None:
        with self._lock:
            self._accuracy = (sigma_h_m, sigma_v_m, fix_type,
                              sigma_velocity_m_s or DEFAULT_VELOCITY_SIGMA_M_S)

    def add_position(self, boot_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
                     velocity_ned_m_s: tuple[float, float, float] | None = None) -> None:
        """A fix; ignored until GPS_RAW_INT has said how accurate fixes are."""
        with self._lock:
            if self._accuracy is None:
                return
            sh, sv, ft, svel = self._accuracy
            if self._fixes and boot_ns <= self._fixes[-1].boot_ns:
                if boot_ns < self._fixes[-1].boot_ns - 1_000_000_000:
                    self._fixes.clear()
                else:
                    return
            self._fixes.append(Fix(boot_ns, lat_deg, lon_deg, alt_m, sh, sv, ft,
                                   velocity_ned_m_s, svel))
            while self._fixes and self._fixes[0].boot_ns < boot_ns - self._keep_ns:
                self._fixes.popleft()

    def add_velocity(self, boot_ns: int, velocity_ned_m_s: np.ndarray) -> None:
        """A velocity without a fix (LOCAL_POSITION_NED): used for fixes that carry none."""
        with self._lock:
            if self._vel and boot_ns <= self._vel[-1][0]:
                if boot_ns < self._vel[-1][0] - 1_000_000_000:
                    self._vel.clear()
                else:
                    return
            self._vel.append((boot_ns, np.asarray(velocity_ned_m_s, float)))
            while self._vel and self._vel[0][0] < boot_ns - self._keep_ns:
                self._vel.popleft()

    # ------------------------------------------------------------------ queries
    def newest_attitude_ns(self) -> int | None:
        with self._lock:
            return self._att_t[-1] if self._att_t else None

    def newest_fix_ns(self) -> int | None:
        with self._lock:
            return self._fixes[-1].boot_ns if self._fixes else None

    def latest_fix(self) -> Fix | None:
        with self._lock:
            return self._fixes[-1] if self._fixes else None

    def attitude_period_s(self) -> float | None:
        with self._lock:
            return _median_period(list(self._att_t))

    def fix_period_s(self) -> float | None:
        with self._lock:
            return _median_period([f.boot_ns for f in self._fixes])

    def attitude_at(self, boot_ns: int, sync_sigma_s: float = 0.0) -> AttitudeEstimate | None:
        """Slerped R_ned_body at ``boot_ns``, the age of the nearest sample used, and the
        error that interpolating (or holding the edge sample) and the sync leave."""
        with self._lock:
            ts = list(self._att_t)
            qs = list(self._att_q)
        if not ts:
            return None
        period = _median_period(ts)
        rates, accel = _angular_motion(ts, qs, boot_ns)
        i = bisect.bisect_left(ts, boot_ns)
        if i < len(ts) and ts[i] == boot_ns:
            R, age_s, interp, extra = quat_to_matrix(qs[i]), 0.0, 0.0, 0.0
        elif i == 0 or i == len(ts):  # outside the buffer: the edge sample, held
            j = 0 if i == 0 else len(ts) - 1
            age_s = abs(boot_ns - ts[j]) / 1e9
            R = quat_to_matrix(qs[j])
            interp = 0.0
            extra = rates * age_s + 0.5 * accel * age_s**2
        else:
            t0, t1 = ts[i - 1], ts[i]
            f = (boot_ns - t0) / (t1 - t0)
            R = quat_to_matrix(slerp(qs[i - 1], qs[i], f))
            age_s = min(boot_ns - t0, t1 - boot_ns) / 1e9
            gap = (t1 - t0) / 1e9
            interp = accel * gap**2 / 8  # a rate change inside the gap bends off the slerp
            extra = 0.0
        sigma = math.sqrt((rates * sync_sigma_s) ** 2 + interp**2 + extra**2)
        return AttitudeEstimate(R, age_s * 1e3, sigma, period)

    def position_at(self, boot_ns: int, sync_sigma_s: float = 0.0) -> PositionEstimate | None:
        """The fixes interpolated at ``boot_ns`` (carried with the velocity past the
        newest), with the accuracy that leaves."""
        with self._lock:
            fixes = list(self._fixes)
            vel = list(self._vel)
        if not fixes:
            return None
        ts = [f.boot_ns for f in fixes]
        period = _median_period(ts)
        velocities = _LazyVelocities(fixes, vel)
        accel = _linear_accel(ts, velocities, boot_ns)
        i = bisect.bisect_left(ts, boot_ns)
        if i < len(ts) and ts[i] == boot_ns:
            i0 = i1 = i
        elif i == 0 or i == len(ts):
            i0 = i1 = 0 if i == 0 else len(ts) - 1
        else:
            i0, i1 = i - 1, i
        a, b = fixes[i0], fixes[i1]
        va, vb = velocities[i0], velocities[i1]
        sh = max(a.sigma_h_m, b.sigma_h_m)
        sv = max(a.sigma_v_m, b.sigma_v_m)
        if i0 != i1:  # between two fixes
            f = (boot_ns - a.boot_ns) / (b.boot_ns - a.boot_ns)
            lat = a.lat_deg + f * (b.lat_deg - a.lat_deg)
            lon = a.lon_deg + f * (b.lon_deg - a.lon_deg)
            alt = a.alt_m + f * (b.alt_m - a.alt_m)
            v = (1 - f) * va[0] + f * vb[0]
            gap = (b.boot_ns - a.boot_ns) / 1e9
            age_s = min(boot_ns - a.boot_ns, b.boot_ns - boot_ns) / 1e9
            # The track bends off the chord: by accel * gap^2 / 8 under the accelerations
            # seen, and as much as the reported velocities disagree with the chord: the
            # cubic through both ends with their velocities leaves the chord by up to
            # 4/27 * gap * (|va - chord| + |vb - chord|) (Hermite basis maxima at 1/3, 2/3).
            d_enu = EnuFrame(a.lat_deg, a.lon_deg, a.alt_m).to_enu(b.lat_deg, b.lon_deg,
                                                                   b.alt_m)
            chord = np.array([d_enu[1], d_enu[0], -d_enu[2]]) / gap
            da, db = va[0] - chord, vb[0] - chord
            bend_h = 4 / 27 * gap * (float(np.hypot(da[0], da[1])) + float(np.hypot(db[0],
                                                                                     db[1])))
            bend_v = 4 / 27 * gap * (abs(float(da[2])) + abs(float(db[2])))
            motion = accel * gap**2 / 8
            h = (max(motion, bend_h), max(motion, bend_v))
            dt = 0.0
            offset = np.zeros(3)
        else:
            lat, lon, alt = a.lat_deg, a.lon_deg, a.alt_m
            v = va[0]
            dt = (boot_ns - a.boot_ns) / 1e9  # < 0 before the first fix
            age_s = abs(dt)
            offset = v * dt
            drift = va[1] * age_s + 0.5 * accel * age_s**2
            h = (drift, drift)
        speed_h = float(np.hypot(v[0], v[1]))
        sigma_h = math.sqrt(sh**2 + (speed_h * sync_sigma_s) ** 2 + h[0] ** 2)
        sigma_v = math.sqrt(sv**2 + (abs(float(v[2])) * sync_sigma_s) ** 2 + h[1] ** 2)
        return PositionEstimate(lat, lon, alt, offset, v, sigma_h, sigma_v, sh, sv,
                                age_s * 1e3, max(dt, 0.0), period)


class _LazyVelocities:
    """Velocity (NED) at fix ``k`` and its 1-sigma, worked out when asked: the fix's own,
    else the nearest LOCAL_POSITION_NED, else the difference of neighbouring fixes."""

    def __init__(self, fixes: list[Fix], vel: list[tuple[int, np.ndarray]]) -> None:
        self.fixes, self.vel = fixes, vel
        self.vel_t = [t for t, _ in vel]
        self._cache: dict[int, tuple[np.ndarray, float]] = {}

    def __getitem__(self, k: int) -> tuple[np.ndarray, float]:
        if k not in self._cache:
            self._cache[k] = self._velocity(k)
        return self._cache[k]

    def _velocity(self, k: int) -> tuple[np.ndarray, float]:
        fixes, fix = self.fixes, self.fixes[k]
        if fix.velocity_ned_m_s is not None:
            return np.asarray(fix.velocity_ned_m_s, float), fix.sigma_velocity_m_s
        if self.vel_t:
            j = bisect.bisect_left(self.vel_t, fix.boot_ns)
            near = [n for n in (j - 1, j) if 0 <= n < len(self.vel_t)]
            n = min(near, key=lambda n: abs(self.vel_t[n] - fix.boot_ns))
            if abs(self.vel_t[n] - fix.boot_ns) < MOTION_WINDOW_NS:
                return self.vel[n][1], fix.sigma_velocity_m_s
        if len(fixes) >= 2:
            a, b = (fixes[k - 1], fix) if k > 0 else (fix, fixes[k + 1])
            dt = (b.boot_ns - a.boot_ns) / 1e9
            d_enu = EnuFrame(a.lat_deg, a.lon_deg, a.alt_m).to_enu(b.lat_deg, b.lon_deg,
                                                                   b.alt_m)
            v_ned = np.array([d_enu[1], d_enu[0], -d_enu[2]]) / dt
            return v_ned, math.hypot(a.sigma_h_m, b.sigma_h_m) / dt
        return np.zeros(3), NO_VELOCITY_SIGMA_M_S


def _median_period(ts: list[int]) -> float | None:
    if len(ts) < 2:
        return None
    return float(np.median(np.diff(np.asarray(ts, dtype=np.int64)))) / 1e9


def _near(ts: list[int], boot_ns: int) -> range:
    """Indices of the samples within MOTION_WINDOW_NS of ``boot_ns`` (at least the edge)."""
    lo = bisect.bisect_left(ts, boot_ns - MOTION_WINDOW_NS)
    hi = bisect.bisect_right(ts, boot_ns + MOTION_WINDOW_NS)
    lo = min(lo, len(ts) - 2) if len(ts) >= 2 else 0
    return range(max(lo, 0), max(hi, lo + 2))


def _linear_accel(ts: list[int], velocities: _LazyVelocities, boot_ns: int) -> float:
    """The largest acceleration (m/s^2) the velocities show near ``boot_ns``, floored."""
    idx = [k for k in _near(ts, boot_ns) if k < len(ts)]
    best = MIN_ACCEL_M_S2
    for k0, k1 in pairwise(idx):
        dt = (ts[k1] - ts[k0]) / 1e9
        if dt > 0:
            best = max(best, float(np.linalg.norm(velocities[k1][0] - velocities[k0][0])) / dt)
    return best


def _angular_motion(ts: list[int], qs: list[np.ndarray], boot_ns: int) -> tuple[float, float]:
    """(largest angular rate, largest angular acceleration) near ``boot_ns``, rad/s(^2)."""
    idx = [k for k in _near(ts, boot_ns) if k < len(ts)]
    rates: list[tuple[int, float]] = []
    for k0, k1 in pairwise(idx):
        dt = (ts[k1] - ts[k0]) / 1e9
        if dt > 0:
            angle = math.radians(rotation_angle_deg(quat_to_matrix(qs[k0]),
                                                    quat_to_matrix(qs[k1])))
            rates.append(((ts[k0] + ts[k1]) // 2, angle / dt))
    rate = max((r for _, r in rates), default=0.0)
    accel = MIN_ANGULAR_ACCEL_RAD_S2
    for (t0, r0), (t1, r1) in pairwise(rates):
        if t1 > t0:
            accel = max(accel, abs(r1 - r0) / ((t1 - t0) / 1e9))
    return rate, accel


@dataclass(frozen=True)
class PriorConfig:
    attitude_sigma_deg: float = 1.0  # of the autopilot's attitude estimate itself
    stale_attitude_sigma_deg: float = 5.0  # the least a stale attitude is trusted to


def stale_limit_s(period_s: float | None) -> float | None:
    """Beyond this distance to its nearest sample a stream's value is stale."""
    return None if period_s is None else STALE_PERIODS * period_s


def capture_record(seq: int, stamp_ns: int, boot_ns: int, buffers: TelemetryBuffers,
                   frame: EnuFrame | None, mount: CameraMount, cfg: PriorConfig = PriorConfig(),
                   extra: dict | None = None, sync_sigma_s: float = 0.0
                   ) -> CaptureRecord | None:
    """The prior of one photo exposed at ``stamp_ns`` (host) = ``boot_ns`` (autopilot).

    ``sync_sigma_s``: 1-sigma of ``boot_ns`` (the clock sync's), turned into position
    by the speed and into attitude by the angular rate.
    """
    att = buffers.attitude_at(boot_ns, sync_sigma_s)
    if att is None:
        return None
    R_body_camera = quat_to_matrix(mount.q_body_camera_xyzw)
    R_enu_body = R_ENU_NED @ att.R_ned_body
    R_enu_camera = R_enu_body @ R_body_camera
    gravity = R_enu_camera.T @ np.array([0.0, 0.0, -1.0])
    att_limit = stale_limit_s(att.period_s)
    att_stale = att_limit is not None and att.age_ms / 1e3 > att_limit
    base_deg = max(cfg.attitude_sigma_deg, cfg.stale_attitude_sigma_deg) if att_stale else \
        cfg.attitude_sigma_deg
    sigma_att = math.hypot(base_deg, math.degrees(att.sigma_rad))
    pos = buffers.position_at(boot_ns, sync_sigma_s) if frame is not None else None
    flags: dict = {"sync_sigma_ms": round(sync_sigma_s * 1e3, 3)}
    if pos is None or frame is None:  # no GNSS: attitude and gravity still count
        position = (0.0, 0.0, 0.0)
        sigma = (1e6, 1e6, 1e6)
        lat = lon = alt = None
        fix_age = None
        flags["no_fix"] = True
        fix_stale = False
    else:
        fix_age = pos.age_ms
        lever = R_enu_body @ np.asarray(mount.t_body_camera_m, float)
        moved_enu = R_ENU_NED @ pos.offset_ned_m
        p = frame.to_enu(pos.lat_deg, pos.lon_deg, pos.alt_m) + moved_enu + lever
        position = tuple(float(v) for v in p)
        sigma = (pos.sigma_h_m, pos.sigma_h_m, pos.sigma_v_m)
        lat, lon, alt = frame.to_geodetic(p)
        fix_limit = stale_limit_s(pos.period_s)
        fix_stale = fix_limit is not None and pos.age_ms / 1e3 > fix_limit
        flags["position_extrapolated_s"] = round(pos.extrapolated_s, 4)
        flags["fix_sigma_m"] = [round(pos.fix_sigma_h_m, 4), round(pos.fix_sigma_v_m, 4)]
        flags["velocity_enu_m_s"] = [round(float(x), 3) for x in R_ENU_NED @ pos.velocity_ned_m_s]
    flags["stale"] = bool(att_stale or fix_stale)
    return CaptureRecord(
        seq=seq, stamp_ns=stamp_ns, position_enu_m=position,  # type: ignore[arg-type]
        q_enu_camera_xyzw=tuple(float(v) for v in matrix_to_quat(R_enu_camera)),  # type: ignore
        position_sigma_m=sigma, attitude_sigma_deg=sigma_att,  # type: ignore[arg-type]
        gravity_camera=tuple(float(v) for v in gravity),  # type: ignore[arg-type]
        lat_deg=lat, lon_deg=lon, alt_m=alt, attitude_age_ms=att.age_ms, fix_age_ms=fix_age,
        extra={"boot_ns": int(boot_ns), "attitude_source": buffers.attitude_source,
               **flags, **(extra or {})})
