"""Autopilot logs as one track: position fixes with their accuracy, attitude, shutter events.

- tlog (MAVLink telemetry as a ground station records it) and ArduPilot
  DataFlash ``.bin``: pymavlink (``mavutil.mavlink_connection``; a ``.bin``
  goes through its ``DFReader``).
- PX4 ULog ``.ulg``: pyulog.

Every time is UNIX nanoseconds. A tlog stamps each record with the ground
station's clock when it arrived; the autopilot's own ``time_boot_ms`` is
mapped onto that clock by the median offset (receipt jitter of a radio link
is tens of ms; the boot clock is steady). DFReader maps ``TimeUS`` to UNIX
time from the GPS messages' week and milliseconds. A ULog's boot clock is
mapped with ``vehicle_gps_position.time_utc_usec``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from capture.pose_prior import gnss_sigmas
from capture.rotations import euler_to_matrix, matrix_to_quat

from .errors import ImportInputError

# vertical GNSS error against horizontal where a log gives only one: the ratio
# capture.pose_prior assumes for a missing VDOP (vdop = 1.5 hdop)
VERTICAL_PER_HORIZONTAL = 1.5


@dataclass(frozen=True)
class CameraEvent:
    """A shutter the log recorded (CAM, TRIG, CAMERA_FEEDBACK, camera_capture)."""

    stamp_ns: int
    kind: str
    lat_deg: float
    lon_deg: float
    alt_m: float
    q_ned_body_xyzw: tuple[float, float, float, float] | None = None
    index: int | None = None  # the log's own image number, if it has one


@dataclass
class LogTrack:
    """One log's telemetry on the UNIX clock (ns), sorted by time."""

    path: Path
    kind: str  # "tlog", "dataflash", "ulog"
    pos_t_ns: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray  # above mean sea level
    sigma_h_m: np.ndarray
    sigma_v_m: np.ndarray
    fix_type: np.ndarray
    att_t_ns: np.ndarray
    q_ned_body_xyzw: np.ndarray  # (N, 4)
    events: list[CameraEvent] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    vehicle: str = ""

    @property
    def span_ns(self) -> tuple[int, int] | None:
        ts = [a for a in (self.pos_t_ns, self.att_t_ns) if len(a)]
        if not ts:
            return None
        return int(min(a[0] for a in ts)), int(max(a[-1] for a in ts))

    def position_at(self, t_ns: np.ndarray) -> np.ndarray:
        """(N, 3) lat, lon, alt linearly interpolated at ``t_ns`` (held at the ends)."""
        t = np.asarray(t_ns, float)
        base = float(self.pos_t_ns[0])
        x = self.pos_t_ns.astype(float) - base
        return np.column_stack([np.interp(t - base, x, v)
                                for v in (self.lat_deg, self.lon_deg, self.alt_m)])


def read_log(path: Path) -> LogTrack:
    """The track of a ``.tlog``, ``.bin`` or ``.ulg``; :class:`ImportInputError` if unreadable."""
    if not path.is_file():
        raise ImportInputError(f"{path}: no such log file")
    suffix = path.suffix.lower()
    try:
        if suffix == ".tlog":
            track = _read_tlog(path)
        elif suffix == ".bin":
            track = _read_dataflash(path)
        elif suffix == ".ulg":
            track = _read_ulog(path)
        else:
            raise ImportInputError(f"{path}: not a log this import reads (.tlog, .bin, .ulg)")
    except ImportInputError:
        raise
    except Exception as exc:  # the libraries raise anything on a damaged file
        raise ImportInputError(f"{path}: cannot read it as a {suffix} log ({exc})") from None
    if not len(track.pos_t_ns) and not track.events:
        raise ImportInputError(f"{path}: the log has no GNSS position and no camera event")
    return track


def _q(R: np.ndarray) -> np.ndarray:
    return matrix_to_quat(R)


def _q_from_rpy_rad(roll: float, pitch: float, yaw: float) -> np.ndarray:
    return _q(euler_to_matrix(roll, pitch, yaw))


def _track(path: Path, kind: str, pos: list, att: list, events: list, notes: list,
           vehicle: str = "") -> LogTrack:
    pos.sort(key=lambda r: r[0])
    att.sort(key=lambda r: r[0])
    P = np.array(pos, float).reshape(-1, 7)
    A = np.array([(t, *q) for t, q in att], float).reshape(-1, 5)
    keep_p = np.r_[True, np.diff(P[:, 0]) > 0] if len(P) else np.zeros(0, bool)
    keep_a = np.r_[True, np.diff(A[:, 0]) > 0] if len(A) else np.zeros(0, bool)
    P, A = P[keep_p], A[keep_a]
    return LogTrack(path, kind, P[:, 0].astype(np.int64), P[:, 1], P[:, 2], P[:, 3], P[:, 4],
                    P[:, 5], P[:, 6].astype(int), A[:, 0].astype(np.int64), A[:, 1:],
                    sorted(events, key=lambda e: e.stamp_ns), notes, vehicle)


# ----------------------------------------------------------------------------- tlog
def _read_tlog(path: Path) -> LogTrack:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(path), robust_parsing=True)
    types = ["GLOBAL_POSITION_INT", "GPS_RAW_INT", "ATTITUDE", "ATTITUDE_QUATERNION",
             "CAMERA_FEEDBACK", "HEARTBEAT"]
    msgs: dict[str, list] = {t: [] for t in types}
    while True:
        m = conn.recv_match(type=types)
        if m is None:
            break
        msgs[m.get_type()].append(m)
    notes: list[str] = []
    boot_offset_s = _boot_offset_s(msgs["GLOBAL_POSITION_INT"] + msgs["ATTITUDE"]
                                   + msgs["ATTITUDE_QUATERNION"], notes)

    def t_ns(m) -> int:
        tb = getattr(m, "time_boot_ms", None)
        if boot_offset_s is not None and tb is not None:
            return int(round((tb / 1e3 + boot_offset_s) * 1e9))
        return int(round(m._timestamp * 1e9))

    accuracy = [(int(round(m._timestamp * 1e9)),
                 *gnss_sigmas(m.fix_type, m.eph, m.epv, getattr(m, "h_acc", 0) or 0,
                              getattr(m, "v_acc", 0) or 0), m.fix_type)
                for m in msgs["GPS_RAW_INT"]]
    acc_t = np.array([a[0] for a in accuracy], np.int64)
    pos = []
    for m in msgs["GLOBAL_POSITION_INT"]:
        if m.lat == 0 and m.lon == 0:
            continue
        sh, sv, ft = _held(accuracy, acc_t, int(round(m._timestamp * 1e9)))
        pos.append((t_ns(m), m.lat / 1e7, m.lon / 1e7, m.alt / 1e3, sh, sv, ft))
    if not msgs["GLOBAL_POSITION_INT"] and accuracy:  # GPS_RAW_INT alone
        notes.append("no GLOBAL_POSITION_INT: positions from GPS_RAW_INT")
        for m, a in zip(msgs["GPS_RAW_INT"], accuracy):
            if m.fix_type >= 2:
                pos.append((a[0], m.lat / 1e7, m.lon / 1e7, m.alt / 1e3, a[1], a[2], a[3]))
    att = []
    if msgs["ATTITUDE_QUATERNION"]:
        for m in msgs["ATTITUDE_QUATERNION"]:
            att.append((t_ns(m), np.array([m.q2, m.q3, m.q4, m.q1])))
    else:
        for m in msgs["ATTITUDE"]:
            att.append((t_ns(m), _q_from_rpy_rad(m.roll, m.pitch, m.yaw)))
    events = []
    for m in msgs["CAMERA_FEEDBACK"]:
        q = _q_from_rpy_rad(*(math.radians(v) for v in (m.roll, m.pitch, m.yaw)))
        events.append(CameraEvent(int(round(m._timestamp * 1e9)), "CAMERA_FEEDBACK",
                                  m.lat / 1e7, m.lng / 1e7, m.alt_msl, tuple(q), m.img_idx))
    hb = [m for m in msgs["HEARTBEAT"] if m.type != 6]  # 6: MAV_TYPE_GCS
    vehicle = f"tlog {path.name}" + (f", MAV_AUTOPILOT {hb[0].autopilot}, type {hb[0].type}"
                                     if hb else "")
    return _track(path, "tlog", pos, att, events, notes, vehicle)


def _boot_offset_s(msgs: list, notes: list[str]) -> float | None:
    """UNIX - boot seconds (median over the messages), or None where the two clocks do not
    run together: a reboot mid-log, or receipt times that run at another rate than the
    autopilot's clock (a log re-recorded from a replay: the cuav sample's 589 s of boot
    time arrived in 132 s). Then the receipt times are used as they are."""
    pairs = sorted((m._timestamp, m.time_boot_ms / 1e3) for m in msgs
                   if hasattr(m, "time_boot_ms"))
    if len(pairs) < 2:
        return None
    u, b = np.array(pairs).T
    if np.any(np.diff(b) < -1.0):
        notes.append("the autopilot rebooted during the log: samples timed by receipt")
        return None
    rate = np.polyfit(b - b[0], u - u[0], 1)[0] if b[-1] > b[0] else 1.0
    if abs(rate - 1.0) > 0.01:  # crystal clocks agree to 1e-4; 1 % is another clock
        notes.append(f"the tlog's receipt times run at {rate:.3g}x the autopilot's clock "
                     f"(recorded from a replay?): samples timed by receipt")
        return None
    return float(np.median(u - b))


def _held(accuracy: list, acc_t: np.ndarray, t: int) -> tuple[float, float, int]:
    """The accuracy in force at ``t`` (the latest report before it, else the first)."""
    if not accuracy:
        sh, sv = gnss_sigmas(3, 0, 0)
        return sh, sv, 3
    i = max(int(np.searchsorted(acc_t, t, side="right")) - 1, 0)
    return accuracy[i][1], accuracy[i][2], accuracy[i][3]


# ----------------------------------------------------------------------------- DataFlash
def _read_dataflash(path: Path) -> LogTrack:
    from pymavlink import DFReader

    log = DFReader.DFReader_binary(str(path), zero_time_base=False)
    types = ["GPS", "GPA", "POS", "ATT", "CAM", "TRIG", "MSG"]
    msgs: dict[str, list] = {t: [] for t in types}
    while True:
        m = log.recv_match(type=types)
        if m is None:
            break
        if m.get_type() == "GPS" and getattr(m, "I", 0) not in (0, None):
            continue  # the first receiver only
        msgs[m.get_type()].append(m)
    notes = []
    gpa_t = np.array([int(round(m._timestamp * 1e9)) for m in msgs["GPA"]], np.int64)
    gps_t = np.array([int(round(m._timestamp * 1e9)) for m in msgs["GPS"]], np.int64)

    def accuracy(t: int) -> tuple[float, float, int]:
        fix = 3
        hdop = 0.0
        if len(gps_t):
            g = msgs["GPS"][max(int(np.searchsorted(gps_t, t, side="right")) - 1, 0)]
            fix, hdop = int(g.Status), float(getattr(g, "HDop", 0.0) or 0.0)
        if len(gpa_t):
            a = msgs["GPA"][max(int(np.searchsorted(gpa_t, t, side="right")) - 1, 0)]
            h, v = float(getattr(a, "HAcc", 0) or 0), float(getattr(a, "VAcc", 0) or 0)
            if h > 0 and v > 0:
                return h, v, fix
        sh, sv = gnss_sigmas(fix, int(round(hdop * 100)), 0)
        return sh, sv, fix

    source = "POS" if msgs["POS"] else "GPS"
    pos = []
    for m in msgs[source]:
        if source == "GPS" and int(m.Status) < 3:
            continue
        t = int(round(m._timestamp * 1e9))
        pos.append((t, m.Lat, m.Lng, m.Alt, *accuracy(t)))
    att = [(int(round(m._timestamp * 1e9)),
            _q_from_rpy_rad(*(math.radians(v) for v in (m.Roll, m.Pitch, m.Yaw))))
           for m in msgs["ATT"]]
    events = []
    for kind in ("CAM", "TRIG"):
        for m in msgs[kind]:
            q = _q_from_rpy_rad(*(math.radians(v) for v in (m.R, m.P, m.Y)))
            events.append(CameraEvent(int(round(m._timestamp * 1e9)), kind, m.Lat, m.Lng,
                                      m.Alt, tuple(q), getattr(m, "Img", None)))
    if msgs["CAM"] and msgs["TRIG"]:
        notes.append("the log has CAM (shutter feedback) and TRIG (trigger): CAM used")
        events = [e for e in events if e.kind == "CAM"]
    if not len(gps_t):
        notes.append("no GPS messages: DataFlash times are on the boot clock, not UNIX time")
    vehicle = next((m.Message for m in msgs["MSG"] if "Ardu" in str(m.Message)),
                   f"DataFlash {path.name}")
    return _track(path, "dataflash", pos, att, events, notes, vehicle)


# ----------------------------------------------------------------------------- ULog
def _read_ulog(path: Path) -> LogTrack:
    from pyulog import ULog

    names = ["vehicle_global_position", "vehicle_gps_position", "sensor_gps",
             "vehicle_attitude", "camera_capture"]
    ulog = ULog(str(path), message_name_filter_list=names)
    data = {}
    for d in ulog.data_list:
        if d.multi_id == 0:
            data[d.name] = d.data
    notes = []
    gps = data.get("vehicle_gps_position") or data.get("sensor_gps")
    offset_us = 0.0
    if gps is not None and "time_utc_usec" in gps and np.any(gps["time_utc_usec"] > 0):
        ok = gps["time_utc_usec"] > 0
        offset_us = float(np.median(gps["time_utc_usec"][ok].astype(float)
                                    - gps["timestamp"][ok].astype(float)))
    else:
        notes.append("no GNSS UTC time in the ULog: times are on its boot clock")

    def t_ns(us) -> np.ndarray:
        return np.round((np.asarray(us, float) + offset_us) * 1000).astype(np.int64)

    pos = []
    fix_t = t_ns(gps["timestamp"]) if gps is not None else np.zeros(0, np.int64)
    gp = data.get("vehicle_global_position")
    if gp is not None:
        ts = t_ns(gp["timestamp"])
        for i, t in enumerate(ts):
            fix = 3
            if gps is not None and "fix_type" in gps and len(fix_t):
                fix = int(gps["fix_type"][max(int(np.searchsorted(fix_t, t, "right")) - 1, 0)])
            pos.append((int(t), float(gp["lat"][i]), float(gp["lon"][i]), float(gp["alt"][i]),
                        float(gp["eph"][i]), float(gp["epv"][i]), fix))
    elif gps is not None:
        notes.append("no vehicle_global_position: positions from the GNSS receiver")
        lat = gps.get("latitude_deg", gps.get("lat", np.zeros(0)) / 1e7)
        lon = gps.get("longitude_deg", gps.get("lon", np.zeros(0)) / 1e7)
        alt = gps.get("altitude_msl_m", gps.get("alt", np.zeros(0)) / 1e3)
        for i, t in enumerate(fix_t):
            if int(gps["fix_type"][i]) >= 3:
                pos.append((int(t), float(lat[i]), float(lon[i]), float(alt[i]),
                            float(gps["eph"][i]), float(gps["epv"][i]), int(gps["fix_type"][i])))
    att = []
    va = data.get("vehicle_attitude")
    if va is not None:  # q is w, x, y, z: body FRD -> NED
        for t, w, x, y, z in zip(t_ns(va["timestamp"]), va["q[0]"], va["q[1]"], va["q[2]"],
                                 va["q[3]"]):
            att.append((int(t), np.array([x, y, z, w], float)))
    events = []
    cc = data.get("camera_capture")
    if cc is not None:  # q (w, x, y, z, NED): PX4 logs the vehicle's attitude there unless a
        # gimbal reports its own; taken as the vehicle's, through the [mount]
        for i, t in enumerate(t_ns(cc["timestamp"])):
            q = (float(cc["q[1]"][i]), float(cc["q[2]"][i]), float(cc["q[3]"][i]),
                 float(cc["q[0]"][i]))
            events.append(CameraEvent(int(t), "camera_capture", float(cc["lat"][i]),
                                      float(cc["lon"][i]), float(cc["alt"][i]),
                                      q if any(q) else None, int(cc["seq"][i])))
    return _track(path, "ulog", pos, att, events, notes, f"PX4 ULog {path.name}")
