"""The MAVLink link to the flight controller, as a camera component.

It announces itself (HEARTBEAT type MAV_TYPE_CAMERA, component
MAV_COMP_ID_CAMERA, the vehicle's system id once seen), asks for the streams
capture needs with MAV_CMD_SET_MESSAGE_INTERVAL and falls back when one is
refused, keeps TIMESYNC going, and hands every received message to its
listeners. It notices the link going silent and coming back and says so:
silent means no valid message from the vehicle at all (garbage on the port,
or a heartbeat eaten by it, is not silence). It counts the messages each
source (system, component) lost by the gaps in their sequence numbers, and
reports those losses and any step of the autopilot's clock as events.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

from .clock import Clock, SystemClock
from .mavlink_io import MavlinkWorker, connect, mavlink
from .timesync import TimeSync

log = logging.getLogger(__name__)
M = mavlink

# (wanted message, fallback if refused, rate Hz)
STREAMS = (
    ("ATTITUDE_QUATERNION", "ATTITUDE", 50.0),
    ("HIGHRES_IMU", "SCALED_IMU", 50.0),
    ("GLOBAL_POSITION_INT", None, 10.0),
    ("GPS_RAW_INT", None, 5.0),
    ("SYSTEM_TIME", None, 1.0),
)
LINK_TIMEOUT_S = 3.0  # three missed 1 Hz heartbeats, and nothing else heard either
ACK_TIMEOUT_S = 1.0  # resend a SET_MESSAGE_INTERVAL not answered by then
STATUSTEXT_CHUNKS = 4  # a long STATUSTEXT is cut after 4 chunks (200 bytes)
LOSS_REPORT_S = 5.0  # sequence losses are summed into one event at most this often


@dataclass
class LinkStatus:
    connected: bool = False
    vehicle_sysid: int | None = None
    last_heartbeat_host_ns: int = 0
    losses: int = 0
    streams: dict[str, str] = field(default_factory=dict)  # message -> "ok"/"refused"/"asked"
    received: Counter = field(default_factory=Counter)
    last_heard_host_ns: int = 0  # any valid message from the vehicle's system
    # per (sysid, compid): messages received and lost (gaps in the MAVLink sequence)
    source_received: Counter = field(default_factory=Counter)
    source_lost: Counter = field(default_factory=Counter)
    clock_jumps: int = 0
    bad_data: int = 0  # bytes pymavlink could not parse as a message (noise, garbage)


class VehicleLink(MavlinkWorker):
    """Run with :meth:`start`; listeners get ``(msg, host_ns)`` for every message."""

    def __init__(self, uri: str, *, clock: Clock | None = None,
                 component: int = M.MAV_COMP_ID_CAMERA,
                 on_event: Callable[[str, str], None] | None = None,
                 signing_key: bytes | None = None) -> None:
        super().__init__()
        self.uri = uri
        self.signing_key = signing_key
        self.clock = clock or SystemClock()
        self.component = component
        self.timesync = TimeSync()
        self.status = LinkStatus()
        self._listeners: list[Callable[[object, int], None]] = []
        self._on_event = on_event or (lambda level, text: None)
        self._pending_ts: dict[int, int] = {}
        self._queue: list[tuple[str, str | None, float]] = []
        self._inflight: _Request | None = None
        self._quiet_until = 0.0
        self._send_lock = threading.Lock()
        self._last_seq: dict[tuple[int, int], int] = {}
        self._lost_reported: Counter = Counter()
        self._received_reported: Counter = Counter()
        self._next_loss_report = 0.0
        self._statustext_id = 0
        # one text's chunks go out together under one id: two threads sending texts at once
        # (the writer's failure and a photo's) once shared an id, and the ground station
        # got the second half of one text alone (test_capture_faults' flake, session 9)
        self._statustext_lock = threading.Lock()

    def add_listener(self, fn: Callable[[object, int], None]) -> None:
        self._listeners.append(fn)

    def remove_listener(self, fn: Callable[[object, int], None]) -> None:
        if fn in self._listeners:
            self._listeners.remove(fn)

    # ------------------------------------------------------------------ life cycle
    def start(self) -> VehicleLink:
        self.conn = connect(self.uri, source_system=1, source_component=self.component)
        if self.signing_key is not None:
            # sign what we send; of what arrives unsigned, take telemetry but no command
            self.conn.setup_signing(self.signing_key, sign_outgoing=True,
                                    allow_unsigned_callback=_unsigned_allowed)
        self._start_thread("vehicle-link")
        return self

    def wait_connected(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if self.status.connected and self.timesync.ready:
                return True
            time.sleep(0.02)
        return False

    # ------------------------------------------------------------------ sending
    def send(self, msg: object) -> None:
        with self._send_lock:
            try:
                self.conn.mav.send(msg)
            except OSError as exc:  # link down: the receive side notices and reports it
                log.debug("send failed: %s", exc)

    def send_statustext(self, severity: int, text: str) -> None:
        """STATUSTEXT; a text over 50 bytes goes in chunks (MAVLink 2's ``id`` and
        ``chunk_seq``, which QGroundControl and MAVProxy join), at most 4 of them."""
        raw = text.encode()[:STATUSTEXT_CHUNKS * 50]
        if len(raw) <= 50:
            self.send(self.conn.mav.statustext_encode(severity, raw))
            return
        chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
        if len(chunks[-1]) == 50:
            chunks.append(b"")  # a chunk with a NUL ends the text
        with self._statustext_lock:
            self._statustext_id = self._statustext_id % 65535 + 1
            text_id = self._statustext_id
            for n, chunk in enumerate(chunks):
                self.send(self.conn.mav.statustext_encode(severity, chunk, text_id, n))

    # ------------------------------------------------------------------ loop
    def _run(self) -> None:
        next_hb = next_ts = next_check = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            if now >= next_hb:
                self._heartbeat()
                next_hb = now + 1.0
            if now >= next_ts:
                self._timesync_request()
                next_ts = now + (0.2 if self.timesync.state().samples < 10 else 1.0)
            if now >= next_check:
                self._check_link()
                self._report_jumps()
                next_check = now + 0.5
            if now >= self._next_loss_report:
                self.report_losses()
                self._next_loss_report = now + LOSS_REPORT_S
            self._retry_streams()
            try:
                msg = self.conn.recv_match(blocking=True, timeout=0.01)
            except (OSError, ConnectionError) as exc:
                log.debug("receive failed: %s", exc)
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            if msg.get_type() == "BAD_DATA":
                self.status.bad_data += 1
                continue
            self._handle(msg, self.clock.now_ns())

    def _heartbeat(self) -> None:
        if self.status.vehicle_sysid is not None:
            self.conn.mav.srcSystem = self.status.vehicle_sysid
        self.send(self.conn.mav.heartbeat_encode(M.MAV_TYPE_CAMERA, M.MAV_AUTOPILOT_INVALID,
                                                 0, 0, M.MAV_STATE_ACTIVE))

    def _timesync_request(self) -> None:
        now = self.clock.now_ns()
        self._pending_ts[now] = now
        if len(self._pending_ts) > 50:
            for k in sorted(self._pending_ts)[:-50]:
                del self._pending_ts[k]
        self.send(self.conn.mav.timesync_encode(0, now))

    def _check_link(self) -> None:
        st = self.status
        if not st.connected:
            return
        heard = max(st.last_heard_host_ns, st.last_heartbeat_host_ns)
        silent = (self.clock.now_ns() - heard) / 1e9
        if silent > LINK_TIMEOUT_S:
            st.connected = False
            st.losses += 1
            self._on_event("warning", f"link lost: nothing heard from the vehicle for "
                           f"{silent:.1f} s")

    def _report_jumps(self) -> None:
        """One event per jump; several since the last check (a clock that runs at the wrong
        rate, e.g. a recording replayed too fast) are summed into one event."""
        new = self.timesync.take_jumps()
        self.status.clock_jumps += len(new)
        if len(new) == 1:
            self._on_event("warning", f"clock jump: the autopilot's clock stepped by "
                           f"{new[0].step_s:+.3f} s ({new[0].source}); time sync restarted")
        elif new:
            self._on_event("warning", f"clock jumps: the autopilot's clock stepped "
                           f"{len(new)} times by {sum(j.step_s for j in new):+.3f} s in all "
                           f"({new[-1].source}); time sync restarted each time")

    def report_losses(self) -> None:
        """One event for the messages lost since the last report, per source."""
        st = self.status
        parts = []
        for src in sorted(st.source_lost):
            lost = st.source_lost[src] - self._lost_reported[src]
            got = st.source_received[src] - self._received_reported[src]
            if lost > 0:
                parts.append(f"{src[0]}/{src[1]}: {lost} of {lost + got} "
                             f"({100 * lost / (lost + got):.1f}%)")
            self._lost_reported[src] = st.source_lost[src]
            self._received_reported[src] = st.source_received[src]
        if parts:
            self._on_event("warning", "MAVLink messages lost (sequence gaps; at least: a "
                           "run of 256 wraps unseen), by system/component: " + ", ".join(parts))

    def _count_sequence(self, msg: object) -> None:
        """Messages lost from this source, by the gaps in its 8-bit sequence number: a lower
        bound, as a run of 256 or more lost in a row (a receiver stalled for 26 ms at
        10 000 msg/s) wraps the sequence unseen."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())  # type: ignore[attr-defined]
        seq = msg.get_seq()  # type: ignore[attr-defined]
        st = self.status
        st.source_received[src] += 1
        last = self._last_seq.get(src)
        self._last_seq[src] = seq
        if last is None:
            return
        gap = (seq - last - 1) % 256
        # a gap of 255 is a duplicate or one message out of order, not 255 lost
        if 0 < gap < 255:
            st.source_lost[src] += gap

    def _handle(self, msg: object, host_ns: int) -> None:
        kind = msg.get_type()  # type: ignore[attr-defined]
        st = self.status
        st.received[kind] += 1
        own = msg.get_srcComponent() == self.component and \
            msg.get_srcSystem() == self.conn.mav.srcSystem  # type: ignore[attr-defined]
        if not own:  # our own echo (through a router) is neither counted nor "heard"
            self._count_sequence(msg)
            if msg.get_srcSystem() == st.vehicle_sysid:  # type: ignore[attr-defined]
                st.last_heard_host_ns = host_ns
        if kind == "HEARTBEAT" and msg.type != M.MAV_TYPE_GCS and \
                msg.autopilot != M.MAV_AUTOPILOT_INVALID:  # type: ignore[attr-defined]
            st.last_heartbeat_host_ns = host_ns
            if st.vehicle_sysid is None:
                st.vehicle_sysid = msg.get_srcSystem()  # type: ignore[attr-defined]
                self._request_streams()
            st.last_heard_host_ns = host_ns
            if not st.connected:
                st.connected = True
                if st.losses:
                    self._on_event("info", "link regained")
                    self._request_streams()
        elif kind == "TIMESYNC" and msg.tc1 != 0:  # type: ignore[attr-defined]
            sent = self._pending_ts.pop(msg.ts1, None)  # type: ignore[attr-defined]
            if sent is not None:
                self.timesync.add_timesync(sent, msg.tc1, host_ns)  # type: ignore[attr-defined]
        elif kind == "SYSTEM_TIME":
            self.timesync.add_system_time(msg.time_unix_usec, msg.time_boot_ms)  # type: ignore
        elif kind in ("ATTITUDE", "ATTITUDE_QUATERNION"):
            self.timesync.add_arrival(msg.time_boot_ms * 1_000_000, host_ns)  # type: ignore
        elif kind == "COMMAND_ACK":
            self._ack(msg)
        for fn in self._listeners:
            try:
                fn(msg, host_ns)
            except Exception:  # one listener's bug must not stop the link
                log.exception("listener failed on %s", kind)

    # ------------------------------------------------------------------ streams
    # A COMMAND_ACK names the command, not the message it was about, so one
    # SET_MESSAGE_INTERVAL is in flight at a time (as ground stations do): the
    # ACK belongs to it.  A request retried once may be answered twice; the
    # stray second ACK is swallowed by a short quiet time before the next one.
    def _request_streams(self) -> None:
        self._queue = [(wanted, fallback, hz) for wanted, fallback, hz in STREAMS]
        self._inflight = None
        for wanted, _, _ in STREAMS:
            self.status.streams[wanted] = "asked"
        self._next_request()

    def _next_request(self) -> None:
        if self._inflight is not None or not self._queue:
            return
        if time.monotonic() < self._quiet_until:
            return
        name, fallback, hz = self._queue.pop(0)
        self.status.streams[name] = "asked"
        self._inflight = _Request(name, fallback, hz, time.monotonic())
        self._send_interval(name, hz)

    def _send_interval(self, name: str, hz: float) -> None:
        target = self.status.vehicle_sysid or 1
        msg_id = getattr(M, f"MAVLINK_MSG_ID_{name}")
        self.send(self.conn.mav.command_long_encode(
            target, M.MAV_COMP_ID_AUTOPILOT1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
            1e6 / hz, 0, 0, 0, 0, 0))

    def _retry_streams(self) -> None:
        req = self._inflight
        if req is None:
            self._next_request()
            return
        if time.monotonic() - req.sent_at < ACK_TIMEOUT_S:
            return
        if req.tries >= 3:  # an autopilot that never ACKs: take what it sends
            self.status.streams[req.name] = "no answer"
            self._finish(req)
            return
        req.tries += 1
        req.sent_at = time.monotonic()
        self._send_interval(req.name, req.hz)

    def _finish(self, req: _Request) -> None:
        self._inflight = None
        if req.tries:
            self._quiet_until = time.monotonic() + ACK_TIMEOUT_S
        self._next_request()

    def _ack(self, msg: object) -> None:
        req = self._inflight
        if msg.command != M.MAV_CMD_SET_MESSAGE_INTERVAL or req is None:  # type: ignore
            return
        if msg.result == M.MAV_RESULT_ACCEPTED:  # type: ignore[attr-defined]
            self.status.streams[req.name] = "ok"
        else:
            self.status.streams[req.name] = "refused"
            if req.fallback is not None:
                self._on_event("info", f"{req.name} refused by the autopilot; "
                               f"using {req.fallback}")
                self._queue.insert(0, (req.fallback, None, req.hz))
        self._finish(req)


@dataclass
class _Request:
    name: str
    fallback: str | None
    hz: float
    sent_at: float
    tries: int = 0


UNSIGNED_REFUSED = {M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT}


def _unsigned_allowed(mav: object, msg_id: int) -> bool:
    return msg_id not in UNSIGNED_REFUSED


def load_signing_key(path: str) -> bytes:
    """A MAVLink 2 signing key from a file: 64 hex digits, or a passphrase (SHA-256 of it,
    as MAVProxy's ``signing setup`` does)."""
    import hashlib
    from pathlib import Path

    from .errors import WirescanError

    try:
        text = Path(path).read_text().strip()
    except OSError as exc:
        raise WirescanError(f"{path}: cannot read signing key: {exc.strerror}") from None
    if not text:
        raise WirescanError(f"{path}: the signing key file is empty")
    try:
        if len(text) == 64:
            return bytes.fromhex(text)
    except ValueError:
        pass
    return hashlib.sha256(text.encode()).digest()
