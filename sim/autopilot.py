"""An emulated autopilot: flies a trajectory and speaks MAVLink 2 over real sockets.

It sends what a PX4/ArduPilot flight controller sends (HEARTBEAT, SYSTEM_TIME,
ATTITUDE, ATTITUDE_QUATERNION, HIGHRES_IMU, GLOBAL_POSITION_INT, GPS_RAW_INT)
at rates a client may change with MAV_CMD_SET_MESSAGE_INTERVAL, answers
TIMESYNC, MAV_CMD_REQUEST_MESSAGE (HOME_POSITION, AUTOPILOT_VERSION ...) and
every COMMAND_LONG addressed to it with a COMMAND_ACK. Its boot clock has an
offset and a drift from the host clock, and faults can be injected: link
drops, packet loss, jitter, GNSS loss or degradation, attitude noise and bias,
clock jumps.
"""

from __future__ import annotations

import heapq
import logging
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from capture.clock import Clock, SystemClock
from capture.geo import EnuFrame
from capture.mavlink_io import MavlinkWorker, connect, encode, mavlink
from capture.rotations import axis_angle_matrix

from . import telemetry
from .trajectory import Trajectory

log = logging.getLogger(__name__)

M = mavlink
DEFAULT_RATES_HZ = {
    "HEARTBEAT": 1.0,
    "SYSTEM_TIME": 1.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "HIGHRES_IMU": 50.0,
    "GLOBAL_POSITION_INT": 10.0,
    "GPS_RAW_INT": 5.0,
}
MSG_IDS = {name: getattr(M, f"MAVLINK_MSG_ID_{name}") for name in
           (*DEFAULT_RATES_HZ, "HOME_POSITION", "AUTOPILOT_VERSION", "SCALED_IMU")}
MSG_NAMES = {v: k for k, v in MSG_IDS.items()}


@dataclass
class Faults:
    """Faults on demand; windows are (start_s, duration_s) on the flight's timeline."""

    link_drops: list[tuple[float, float]] = field(default_factory=list)
    packet_loss: float = 0.0  # fraction of outgoing messages lost
    jitter_s: float = 0.0  # each message delayed by up to this much
    gnss_loss: list[tuple[float, float]] = field(default_factory=list)
    gnss_degraded: list[tuple[float, float]] = field(default_factory=list)
    attitude_noise_deg: float = 0.0
    attitude_bias_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    clock_jumps: list[tuple[float, float]] = field(default_factory=list)  # (at_s, jump_s)

    @staticmethod
    def _inside(windows: list[tuple[float, float]], t: float) -> bool:
        return any(a <= t < a + d for a, d in windows)

    def link_down(self, t: float) -> bool:
        return self._inside(self.link_drops, t)


@dataclass
class BootClock:
    """The autopilot's own clock: host time with an offset and a drift (ppm)."""

    boot_host_ns: int  # host time at which the autopilot booted
    drift_ppm: float = 0.0
    jumps: list[tuple[float, float]] = field(default_factory=list)  # (at flight s, jump s)

    def boot_ns(self, host_ns: int, flight_t_s: float) -> int:
        elapsed = (host_ns - self.boot_host_ns) * (1 + self.drift_ppm * 1e-6)
        jump = sum(j for at, j in self.jumps if flight_t_s >= at)
        return int(elapsed + jump * 1e9)

    def host_ns(self, boot_ns: int) -> int:
        """Inverse (ignoring jumps): the host time at which the boot clock read ``boot_ns``."""
        return int(self.boot_host_ns + boot_ns / (1 + self.drift_ppm * 1e-6))


class EmulatedAutopilot(MavlinkWorker):
    """Run it as a context manager; ``flight_start_ns`` is when the trajectory's t = 0."""

    def __init__(self, trajectory: Trajectory, uri: str, *, frame: EnuFrame,
                 clock: Clock | None = None, flight_start_ns: int | None = None,
                 boot_offset_s: float = 123.456, drift_ppm: float = 40.0,
                 faults: Faults | None = None, sysid: int = 1, compid: int = 1,
                 rates_hz: dict[str, float] | None = None, refuse: tuple[str, ...] = (),
                 gnss: telemetry.GnssQuality | None = None, seed: int = 0,
                 loop: bool = False, unix_offset_s: float = 0.0) -> None:
        super().__init__()
        self.trajectory = trajectory
        self.uri = uri
        self.frame = frame
        self.clock = clock or SystemClock()
        self.flight_start_ns = self.clock.now_ns() if flight_start_ns is None else flight_start_ns
        self.boot = BootClock(self.flight_start_ns - int(boot_offset_s * 1e9), drift_ppm,
                              list((faults or Faults()).clock_jumps))
        self.faults = faults or Faults()
        self.sysid, self.compid = sysid, compid
        self.rates_hz = dict(DEFAULT_RATES_HZ if rates_hz is None else rates_hz)
        self.refuse = set(refuse)
        for name in self.refuse:
            self.rates_hz.pop(name, None)
        self.loop = loop  # fly the trajectory again and again
        self.unix_offset_ns = int(unix_offset_s * 1e9)  # its GNSS UNIX time vs the host's
        self._rng = np.random.default_rng(seed)
        self.sent: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self.acks: list[tuple[int, int]] = []  # (command, result)
        self._next_due: dict[str, int] = {}
        self._outbox: list[tuple[int, int, object]] = []
        self._counter = 0
        priors = trajectory.world.scene.priors
        self._quality = gnss or telemetry.GnssQuality.from_priors(priors)
        self._gnss_sigma = priors.gnss_sigma_h_m
        self._bias = _rotation_deg(self.faults.attitude_bias_deg)
        self._gnss_error = np.zeros(3)
        self.home_enu = trajectory.state(0.0).position_enu_m

    # ------------------------------------------------------------------ life cycle
    def start(self) -> EmulatedAutopilot:
        self.conn = connect(self.uri, source_system=self.sysid, source_component=self.compid)
        self._start_thread("emulated-autopilot")
        return self

    def __enter__(self) -> EmulatedAutopilot:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ------------------------------------------------------------------ timeline
    def flight_time_s(self, host_ns: int | None = None) -> float:
        host = self.clock.now_ns() if host_ns is None else host_ns
        t = (host - self.flight_start_ns) / 1e9
        if self.loop and self.trajectory.duration_s > 0:
            t %= self.trajectory.duration_s
        return t

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                now = self.clock.now_ns()
                self._receive(now)
                self._schedule(now)
                self._flush_outbox(now)
                self.clock.sleep(0.002)
        except Exception:  # keep the cause visible in test logs; the thread must not die silently
            log.exception("emulated autopilot stopped")
            raise

    def _schedule(self, now: int) -> None:
        for name, hz in self.rates_hz.items():
            if hz <= 0:
                continue
            due = self._next_due.get(name, now)
            if now < due:
                continue
            period = int(1e9 / hz)
            self._next_due[name] = due + period if now - due < period else now + period
            msg = self._make(name, now)
            if msg is not None:
                self._send(msg, now, name)

    def _send(self, msg: object, now: int, name: str) -> None:
        delay = int(self._rng.uniform(0, self.faults.jitter_s) * 1e9) if self.faults.jitter_s else 0
        self._counter += 1
        heapq.heappush(self._outbox, (now + delay, self._counter, (name, msg)))

    def _flush_outbox(self, now: int) -> None:
        t = self.flight_time_s(now)
        while self._outbox and self._outbox[0][0] <= now:
            _, _, (name, msg) = heapq.heappop(self._outbox)
            if self.faults.link_down(t):
                continue
            if self.faults.packet_loss and self._rng.random() < self.faults.packet_loss:
                continue
            try:
                self.conn.mav.send(msg)
            except OSError:  # nobody listening yet (udp) or peer gone (tcp): like a radio
                continue
            self.sent[name] += 1

    # ------------------------------------------------------------------ messages
    def _make(self, name: str, now: int) -> object | None:
        t = self.flight_time_s(now)
        boot_ns = self.boot.boot_ns(now, t)
        boot_ms = boot_ns // 1_000_000
        mav = self.conn.mav
        if name == "HEARTBEAT":
            return mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                        M.MAV_MODE_FLAG_SAFETY_ARMED
                                        | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                                        M.MAV_STATE_ACTIVE)
        if name == "SYSTEM_TIME":
            return mav.system_time_encode((now + self.unix_offset_ns) // 1000, boot_ms)
        state = self.trajectory.state(t)
        if name in ("ATTITUDE", "ATTITUDE_QUATERNION"):
            R_err = self._bias
            if self.faults.attitude_noise_deg:
                R_err = R_err @ _rotation_deg(self._rng.normal(0, self.faults.attitude_noise_deg, 3))
            fn = telemetry.attitude if name == "ATTITUDE" else telemetry.attitude_quaternion
            return encode(mav, name, fn(state, boot_ms, R_err))
        if name in ("HIGHRES_IMU", "SCALED_IMU"):
            values = telemetry.highres_imu(state, boot_ns // 1000, self._rng)
            if name == "SCALED_IMU":
                return mav.scaled_imu_encode(
                    boot_ms, *(int(values[k] / 9.80665 * 1000) for k in ("xacc", "yacc", "zacc")),
                    *(int(values[k] * 1000) for k in ("xgyro", "ygyro", "zgyro")), 0, 0, 0)
            return encode(mav, name, values)
        lost = Faults._inside(self.faults.gnss_loss, t)
        degraded = Faults._inside(self.faults.gnss_degraded, t)
        err = self._gnss_err(degraded)
        if name == "GLOBAL_POSITION_INT":
            if lost:
                return None
            return encode(mav, name, telemetry.global_position_int(
                state, self.frame, boot_ms, err, self.frame.alt_m))
        if name == "GPS_RAW_INT":
            q = self._quality
            if lost:
                q = telemetry.GnssQuality(9999, 9999, 99_000, 99_000, 1, 3)
            elif degraded:
                q = telemetry.GnssQuality(250, 400, 3000, 6000, telemetry.GPS_FIX_3D, 8)
            values = telemetry.gps_raw_int(state, self.frame, boot_ns // 1000, err, q)
            if lost:
                values.update(lat=0, lon=0, alt=0)
            return encode(mav, name, values)
        if name == "HOME_POSITION":
            lat, lon, alt = self.frame.to_geodetic(self.home_enu)
            return mav.home_position_encode(int(lat * 1e7), int(lon * 1e7), int(alt * 1000),
                                            0, 0, 0, [1, 0, 0, 0], 0, 0, 0, boot_ns // 1000)
        if name == "AUTOPILOT_VERSION":
            caps = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
            return mav.autopilot_version_encode(caps, 0x010E0000, 0, 0, 1, [0] * 8, [0] * 8,
                                                [0] * 8, 0x26AC, 0x0011, 1 + self.sysid)
        return None

    def _gnss_err(self, degraded: bool) -> np.ndarray:
        sigma = self._gnss_sigma + (2.0 if degraded else 0.0)
        if sigma:
            self._gnss_error = 0.95 * self._gnss_error + self._rng.normal(0, 0.3 * sigma, 3)
        else:
            self._gnss_error = np.zeros(3)
        return self._gnss_error

    # ------------------------------------------------------------------ incoming
    def _receive(self, now: int) -> None:
        t = self.flight_time_s(now)
        for _ in range(50):
            try:
                msg = self.conn.recv_match(blocking=False)
            except (OSError, ConnectionError):
                return
            if msg is None:
                return
            kind = msg.get_type()
            if kind == "BAD_DATA" or self.faults.link_down(t):
                continue
            self.received[kind] += 1
            if kind == "TIMESYNC" and msg.tc1 == 0:
                boot_ns = self.boot.boot_ns(now, t)
                self._send(self.conn.mav.timesync_encode(boot_ns, msg.ts1), now, "TIMESYNC")
            elif kind == "COMMAND_LONG":
                self._command(msg, now)

    def _command(self, msg: object, now: int) -> None:
        target = (msg.target_system, msg.target_component)  # type: ignore[attr-defined]
        if target[0] not in (0, self.sysid) or target[1] not in (0, self.compid):
            return  # for another component (a camera, a gimbal)
        cmd = msg.command  # type: ignore[attr-defined]
        result = M.MAV_RESULT_ACCEPTED
        reply: str | None = None
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            name = MSG_NAMES.get(int(msg.param1))  # type: ignore[attr-defined]
            interval_us = msg.param2  # type: ignore[attr-defined]
            if name is None or name in self.refuse:
                result = M.MAV_RESULT_UNSUPPORTED
            elif interval_us == -1:
                self.rates_hz[name] = 0.0
            elif interval_us == 0:
                self.rates_hz[name] = DEFAULT_RATES_HZ.get(name, 1.0)
            else:
                self.rates_hz[name] = 1e6 / interval_us
                self._next_due.pop(name, None)
        elif cmd == M.MAV_CMD_REQUEST_MESSAGE:
            reply = MSG_NAMES.get(int(msg.param1))  # type: ignore[attr-defined]
            if reply is None or reply in self.refuse:
                result, reply = M.MAV_RESULT_UNSUPPORTED, None
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            reply = "AUTOPILOT_VERSION"
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            reply = "HOME_POSITION"
        elif target[1] == 0:
            return  # a broadcast command we do not know: let its real addressee answer
        else:
            result = M.MAV_RESULT_UNSUPPORTED
        ack = self.conn.mav.command_ack_encode(cmd, result, 0, 0, msg.get_srcSystem(),
                                               msg.get_srcComponent())
        self.acks.append((cmd, result))
        self._send(ack, now, "COMMAND_ACK")
        if reply is not None:
            made = self._make(reply, now)
            if made is not None:
                self._send(made, now, reply)


def _rotation_deg(rpy_deg) -> np.ndarray:
    v = np.radians(np.asarray(rpy_deg, dtype=float))
    angle = float(np.linalg.norm(v))
    return axis_angle_matrix(v, angle) if angle > 0 else np.eye(3)

