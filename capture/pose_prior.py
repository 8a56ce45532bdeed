"""The pose prior of a photo, interpolated from the autopilot's telemetry.

Attitude samples (ATTITUDE_QUATERNION or ATTITUDE) and GNSS fixes
(GLOBAL_POSITION_INT with GPS_RAW_INT's accuracy) are buffered on the
autopilot's boot clock. For an exposure instant the attitude is slerped and
the position interpolated between the samples around it — never the nearest
sample — and turned into the contract's ``wirescan.Capture`` record through
the camera mount.
"""

from __future__ import annotations

import bisect
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np

from .flightlog import CameraMount, CaptureRecord
from .geo import EnuFrame
from .rotations import R_ENU_NED, matrix_to_quat, quat_to_matrix, slerp

GPS_FIX_RTK_FLOAT = 5
GPS_FIX_RTK_FIXED = 6
MAX_ATTITUDE_GAP_MS = 200.0  # beyond this the interpolation is flagged as stale
DEFAULT_UERE_M = 1.5  # range error a DOP multiplies when no accuracy is reported


@dataclass(frozen=True)
class Fix:
    boot_ns: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    sigma_h_m: float
    sigma_v_m: float
    fix_type: int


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


class TelemetryBuffers:
    """Recent attitude and fixes, on the boot clock; thread-safe."""

    def __init__(self, seconds: float = 30.0) -> None:
        self._lock = threading.Lock()
        self._att_t: deque[int] = deque()
        self._att_q: deque[np.ndarray] = deque()
        self._fixes: deque[Fix] = deque()
        self._keep_ns = int(seconds * 1e9)
        self._accuracy: tuple[float, float, int] | None = None  # from GPS_RAW_INT
        self.attitude_source = ""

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

    def set_accuracy(self, sigma_h_m: float, sigma_v_m: float, fix_type: int) -> None:
        with self._lock:
            self._accuracy = (sigma_h_m, sigma_v_m, fix_type)

    def add_position(self, boot_ns: int, lat_deg: float, lon_deg: float, alt_m: float) -> None:
        """A fix; ignored until GPS_RAW_INT has said how accurate fixes are."""
        with self._lock:
            if self._accuracy is None:
                return
            sh, sv, ft = self._accuracy
            if self._fixes and boot_ns <= self._fixes[-1].boot_ns:
                if boot_ns < self._fixes[-1].boot_ns - 1_000_000_000:
                    self._fixes.clear()
                else:
                    return
            self._fixes.append(Fix(boot_ns, lat_deg, lon_deg, alt_m, sh, sv, ft))
            while self._fixes and self._fixes[0].boot_ns < boot_ns - self._keep_ns:
                self._fixes.popleft()

    def newest_attitude_ns(self) -> int | None:
        with self._lock:
            return self._att_t[-1] if self._att_t else None

    def latest_fix(self) -> Fix | None:
        with self._lock:
            return self._fixes[-1] if self._fixes else None

    def attitude_at(self, boot_ns: int) -> tuple[np.ndarray, float] | None:
        """Slerped R_ned_body at ``boot_ns`` and the age (ms) of the nearest sample used."""
        with self._lock:
            ts = list(self._att_t)
            qs = list(self._att_q)
        if not ts:
            return None
        i = bisect.bisect_left(ts, boot_ns)
        if i == 0 or i == len(ts):  # outside the buffer: the edge sample, flagged by its age
            j = 0 if i == 0 else len(ts) - 1
            return quat_to_matrix(qs[j]), abs(boot_ns - ts[j]) / 1e6
        t0, t1 = ts[i - 1], ts[i]
        f = (boot_ns - t0) / (t1 - t0)
        q = slerp(qs[i - 1], qs[i], f)
        return quat_to_matrix(q), min(boot_ns - t0, t1 - boot_ns) / 1e6

    def position_at(self, boot_ns: int) -> tuple[Fix, float] | None:
        """Linearly interpolated fix at ``boot_ns`` and the age (ms) of the nearest one used."""
        with self._lock:
            fixes = list(self._fixes)
        if not fixes:
            return None
        ts = [f.boot_ns for f in fixes]
        i = bisect.bisect_left(ts, boot_ns)
        if i == 0 or i == len(ts):
            j = 0 if i == 0 else len(ts) - 1
            return fixes[j], abs(boot_ns - ts[j]) / 1e6
        a, b = fixes[i - 1], fixes[i]
        f = (boot_ns - a.boot_ns) / (b.boot_ns - a.boot_ns)
        mix = Fix(boot_ns, a.lat_deg + f * (b.lat_deg - a.lat_deg),
                  a.lon_deg + f * (b.lon_deg - a.lon_deg), a.alt_m + f * (b.alt_m - a.alt_m),
                  max(a.sigma_h_m, b.sigma_h_m), max(a.sigma_v_m, b.sigma_v_m),
                  min(a.fix_type, b.fix_type))
        return mix, min(boot_ns - a.boot_ns, b.boot_ns - boot_ns) / 1e6


@dataclass(frozen=True)
class PriorConfig:
    attitude_sigma_deg: float = 1.0  # of the autopilot's attitude estimate
    stale_attitude_sigma_deg: float = 5.0  # when the nearest sample is older than the gap


def capture_record(seq: int, stamp_ns: int, boot_ns: int, buffers: TelemetryBuffers,
                   frame: EnuFrame | None, mount: CameraMount, cfg: PriorConfig = PriorConfig(),
                   extra: dict | None = None) -> CaptureRecord | None:
    """The prior of one photo exposed at ``stamp_ns`` (host) = ``boot_ns`` (autopilot)."""
    att = buffers.attitude_at(boot_ns)
    if att is None:
        return None
    R_ned_body, att_age = att
    R_body_camera = quat_to_matrix(mount.q_body_camera_xyzw)
    R_enu_body = R_ENU_NED @ R_ned_body
    R_enu_camera = R_enu_body @ R_body_camera
    gravity = R_enu_camera.T @ np.array([0.0, 0.0, -1.0])
    sigma_att = cfg.attitude_sigma_deg if att_age <= MAX_ATTITUDE_GAP_MS else \
        cfg.stale_attitude_sigma_deg
    pos = buffers.position_at(boot_ns)
    flags: dict = {}
    if pos is None or frame is None:  # no GNSS: attitude and gravity still count
        position = (0.0, 0.0, 0.0)
        sigma = (1e6, 1e6, 1e6)
        lat = lon = alt = None
        fix_age = None
        flags["no_fix"] = True
    else:
        fix, fix_age = pos
        lever = R_enu_body @ np.asarray(mount.t_body_camera_m, float)
        p = frame.to_enu(fix.lat_deg, fix.lon_deg, fix.alt_m) + lever
        position = tuple(float(v) for v in p)
        sigma = (fix.sigma_h_m, fix.sigma_h_m, fix.sigma_v_m)
        lat, lon, alt = frame.to_geodetic(p)
    return CaptureRecord(
        seq=seq, stamp_ns=stamp_ns, position_enu_m=position,  # type: ignore[arg-type]
        q_enu_camera_xyzw=tuple(float(v) for v in matrix_to_quat(R_enu_camera)),  # type: ignore
        position_sigma_m=sigma, attitude_sigma_deg=sigma_att,  # type: ignore[arg-type]
        gravity_camera=tuple(float(v) for v in gravity),  # type: ignore[arg-type]
        lat_deg=lat, lon_deg=lon, alt_m=alt, attitude_age_ms=att_age, fix_age_ms=fix_age,
        extra={"boot_ns": int(boot_ns), "attitude_source": buffers.attitude_source,
               **flags, **(extra or {})})
