"""A capture session: link, time sync, pose priors, triggers, camera and flight log.

Three threads, none of which waits on another's slow part:

- the trigger loop takes photos on the trigger's slots (a slot it could not
  keep is logged as missed, never made up for in a burst) and hands each
  frame on at once;
- the finisher waits, per photo, until the telemetry past its mid-exposure
  has arrived (or the stream is stale), makes the pose prior and queues photo
  and prior together to the flight-log writer;
- the announcer waits for the writer's on-disk receipt of each photo and only
  then counts it and announces it (CAMERA_IMAGE_CAPTURED, result 1); a photo
  that did not reach the disk is announced as failed (result 0) and logged.

Every loss is an event: missed trigger slots, photos not recorded, MAVLink
sequence gaps, clock jumps, link loss. Free disk space is watched against the
configured threshold and, before every photo, against what that photo and the
end of the file need; short of either, and when the writer dies, the session
stops triggering, says so (event and STATUSTEXT), finishes what it can and
reports the failure in :attr:`CaptureSession.failure`.
"""

from __future__ import annotations

import logging
import math
import queue
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera, CameraBusy, CameraError, Frame
from .camera_protocol import CameraProtocol
from .clock import Clock
from .errors import WirescanError, WriterClosed, WriterError, WriterQueueFull
from .flightlog import CameraMount, CaptureRecord, FlightLogWriter, Origin
from .flightlog.writer import Durable
from .geo import EnuFrame
from .link import LINK_TIMEOUT_S, VehicleLink
from .mavlink_io import fields, mavlink
from .pose_prior import (
    PriorConfig,
    TelemetryBuffers,
    capture_record,
    gnss_sigmas,
    stale_limit_s,
)
from .rotations import R_ENU_NED, euler_to_matrix, matrix_to_quat

log = logging.getLogger(__name__)
M = mavlink

# Photos between the trigger and the writer: at most this many wait for their telemetry.
# The finisher holds a photo at most LINK_TIMEOUT_S, so 64 covers a 20 Hz trigger.
PENDING_PHOTOS = 64
# Room kept free at the end of the file: summary, footer and the last events. The summary
# grows by one chunk index per chunk (~80 B + 10 B per channel; 512 B covers 40 channels);
# 64 KiB more for the telemetry of the open chunk (~1 s of it) and the final events.
END_OF_FILE_BYTES = 64 * 1024
SUMMARY_BYTES_PER_CHUNK = 512
# Telemetry past the exposure is waited for this much beyond the stream's stale limit:
# the delay of a telemetry radio's queue (SiK radios buffer a few hundred ms under load).
LINK_DELAY_ALLOWANCE_S = 0.5
MISSED_REPORT_S = 1.0  # missed trigger slots are summed into one event at most this often


class CaptureFailed(WirescanError):
    """Capture stopped before it was asked to (disk full, writer dead): exit non-zero."""

    exit_code = 1


@dataclass(frozen=True)
class Trigger:
    """``interval`` (seconds) or ``distance`` (metres travelled), or ``mavlink`` (commands)."""

    kind: str
    value: float = 0.0

    @classmethod
    def parse(cls, text: str) -> Trigger:
        if text == "mavlink":
            return cls("mavlink")
        kind, _, amount = text.partition(":")
        unit = {"interval": "s", "distance": "m"}.get(kind)
        if unit is None or not amount.endswith(unit):
            raise WirescanError(f"trigger {text!r}: use interval:2s, distance:5m or mavlink")
        try:
            value = float(amount[: -len(unit)])
        except ValueError:
            raise WirescanError(f"trigger {text!r}: {amount[:-len(unit)]!r} is not a number"
                                ) from None
        if not math.isfinite(value) or value <= 0:
            raise WirescanError(f"trigger {text!r}: must be a finite positive number")
        return cls(kind, value)


@dataclass
class SessionStats:
    photos: int = 0  # on disk (receipt fired) and announced as taken
    refused: int = 0  # the camera refused a trigger
    dropped: int = 0  # taken but not recorded
    missed_slots: int = 0  # trigger slots that passed without a photo
    stale_priors: int = 0
    events: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Pending:
    frame: Frame
    seq: int
    index: int  # CAMERA_IMAGE_CAPTURED image_index
    stamp_ns: int
    boot_ns: int
    sync_sigma_s: float


class CaptureSession:
    def __init__(self, link: VehicleLink, camera: Camera, out: Path, *, clock: Clock,
                 trigger: Trigger, mount: CameraMount, prior: PriorConfig = PriorConfig(),
                 min_free_bytes: int = 200_000_000, max_photos: int | None = None) -> None:
        self.link = link
        self.camera = camera
        self.out = out
        self.clock = clock
        self.trigger = trigger
        self.mount = mount
        self.prior = prior
        self.min_free_bytes = min_free_bytes
        self.max_photos = max_photos
        self.buffers = TelemetryBuffers()
        self.stats = SessionStats()
        self.frame: EnuFrame | None = None
        self.failure: str | None = None  # why capture stopped on its own
        self._stop = threading.Event()
        self._seq = 0
        self._index = 0
        self._last_pose_ns = 0
        self._fix_ok: bool | None = None
        self._distance_m = 0.0
        self._last_xy: np.ndarray | None = None
        self._pending: queue.Queue[_Pending | None] = queue.Queue(maxsize=PENDING_PHOTOS)
        self._announce: queue.Queue[tuple | None] = queue.Queue()
        self._unwritten_bytes = 0  # photo bytes queued to the writer, not yet on disk
        self._bytes_lock = threading.Lock()
        self._stats_lock = threading.Lock()
        self._missed_unreported = 0
        self._next_missed_report = 0.0
        self.disk_low = False
        self.protocol = None  # the MAVLink camera protocol, set up in run()

    # ------------------------------------------------------------------ life cycle
    def run(self, duration_s: float | None = None) -> None:
        """Record until :meth:`stop`, ``duration_s`` or ``max_photos``; finishes the file."""
        self.out.mkdir(parents=True, exist_ok=True)
        self._check_disk(first=True)
        self.camera.open()
        threads: list[threading.Thread] = []
        try:
            with FlightLogWriter(self.out / "flight.mcap", clock=self.clock.now_ns,
                                 vehicle=f"MAVLink vehicle via {self.link.uri}",
                                 camera=self.camera.name, camera_mount=self.mount) as w:
                self.writer = w
                w.write_calibration(self.camera.calibration())
                self.link._on_event = self.event
                self.link.add_listener(self._on_message)
                self.protocol = CameraProtocol(self.link, self)
                self.link.add_listener(self.protocol)
                threads = [threading.Thread(target=self._finisher, name="capture-finisher",
                                            daemon=True),
                           threading.Thread(target=self._announcer, name="capture-announcer",
                                            daemon=True)]
                for t in threads:
                    t.start()
                try:
                    self._trigger_loop(duration_s)
                finally:
                    self.link.remove_listener(self.protocol)
                    self._pending.put(None)  # the finisher ends after the photos it holds
                    threads[0].join()
                    self._report_missed(final=True)
                    self.link.report_losses()
                    self.link.remove_listener(self._on_message)
                    self._closing_event()
        except WriterError as exc:  # the writer died: its close says so
            if self.failure is None:
                self._fail(f"flight log writer stopped: {exc}")
        finally:
            self.link.remove_listener(self._on_message)
            if self.protocol is not None:
                self.link.remove_listener(self.protocol)
            if threads:
                self._announce.put(None)
                threads[1].join()
            self.camera.close()

    def _trigger_loop(self, duration_s: float | None) -> None:
        end = None if duration_s is None else time.monotonic() + duration_s
        next_shot: int | None = None
        next_disk = 0.0
        remote: list = [None, 0, 0]  # interval ns, photos left (0: until stopped), next
        while not self._stop.is_set() and (end is None or time.monotonic() < end):
            if self.writer.failure is not None:
                self._fail(f"flight log writer stopped: {self.writer.failure}")
                break
            if self.failure is not None:
                break
            if time.monotonic() >= next_disk:
                if not self._check_disk():
                    break
                next_disk = time.monotonic() + 2.0
            self._report_missed()
            if not self._ready():
                time.sleep(0.01)
                continue
            self._remote(remote)
            if self.trigger.kind == "interval":
                now = self.clock.now_ns()
                period = int(self.trigger.value * 1e9)
                if next_shot is None:
                    next_shot = now
                if now >= next_shot:
                    next_shot = self._next_slot(next_shot, now, period)
                    self.take_photo()
            elif self.trigger.kind == "distance" and self._distance_m >= self.trigger.value:
                slots = int(self._distance_m // self.trigger.value)
                self._distance_m -= slots * self.trigger.value
                if slots > 1:
                    self._missed(slots - 1)
                self.take_photo()
            if self.max_photos is not None and self._seq >= self.max_photos:
                break
            time.sleep(0.002)

    def _next_slot(self, due_ns: int, now_ns: int, period_ns: int) -> int:
        """The slot after the one taken now; slots that passed meanwhile are missed, not
        made up for (after an outage or a slow camera the trigger does not burst)."""
        passed = (now_ns - due_ns) // period_ns
        if passed > 0:
            self._missed(int(passed))
        return due_ns + (passed + 1) * period_ns

    def _remote(self, remote: list) -> None:
        """Photos asked for over MAVLink: single shots and interval captures."""
        assert self.protocol is not None
        while True:
            try:
                req = self.protocol.requests.get_nowait()
            except queue.Empty:
                break
            if req.stop:
                remote[:] = [None, 0, 0]
            elif req.interval_s <= 0:
                self.take_photo()
            else:
                remote[:] = [int(req.interval_s * 1e9), req.count, self.clock.now_ns()]
        now = self.clock.now_ns()
        if remote[0] is not None and now >= remote[2]:
            remote[2] = self._next_slot(remote[2], now, remote[0])
            self.take_photo()
            if remote[1] > 0:
                remote[1] -= 1
                if remote[1] == 0:
                    remote[:] = [None, 0, 0]
                    self.protocol.capturing_interval_s = 0.0

    @property
    def ready(self) -> bool:
        return self._ready()

    def stop(self) -> None:
        self._stop.set()

    def _ready(self) -> bool:
        return self.link.timesync.ready and self.buffers.newest_attitude_ns() is not None and \
            self.frame is not None and self.buffers.latest_fix() is not None

    def _fail(self, text: str) -> None:
        """Capture cannot go on: stop triggering, say so (log, ground station)."""
        if self.failure is None:
            self.failure = text
            self.event("error", f"triggering stopped: {text}")

    # ------------------------------------------------------------------ photos
    def take_photo(self) -> bool:
        """Expose one photo and hand it to the finisher; True if it was handed on (whether
        it reaches the disk is known later, and announced then)."""
        if self.failure is not None:
            return False
        try:
            frame = self.camera.trigger()
        except CameraBusy as exc:
            self.stats.refused += 1
            self.event("warning", f"trigger refused: {exc}")
            return False
        except CameraError as exc:
            self.stats.refused += 1
            self.event("error", f"camera error: {exc}")
            return False
        stamp = frame.mid_exposure_ns
        ts = self.link.timesync
        pending = _Pending(frame, self._seq, self._index, stamp, ts.boot_ns(stamp), ts.sigma_s())
        self._seq += 1
        self._index += 1
        try:
            self._pending.put_nowait(pending)
        except queue.Full:
            self._not_recorded(pending, None, f"{PENDING_PHOTOS} photos already waiting for "
                               "their telemetry")
            return False
        return True

    def _finisher(self) -> None:
        while True:
            p = self._pending.get()
            if p is None:
                return
            try:
                self._finish_photo(p)
            except Exception as exc:  # a bug here must not stop the photos after it
                log.exception("photo %d could not be finished", p.seq)
                self._not_recorded(p, None, f"{type(exc).__name__}: {exc}")

    def _finish_photo(self, p: _Pending) -> None:
        self._wait_for_telemetry_after(p)
        record = capture_record(p.seq, p.stamp_ns, p.boot_ns, self.buffers, self.frame,
                                self.mount, self.prior,
                                {"exposure_s": p.frame.exposure_s,
                                 "sync": self.link.timesync.state().source},
                                sync_sigma_s=p.sync_sigma_s)
        if self.failure is not None:
            self._not_recorded(p, record, self.failure)
            return
        size = len(p.frame.data)
        short = self._disk_short_of(size)
        if short is not None:
            self._not_recorded(p, record, short)
            self.disk_low = True
            self._fail(short)
            return
        try:
            receipt = self.writer.write_photo(p.frame.data, record, seq=p.seq,
                                              stamp_ns=p.stamp_ns, fmt=p.frame.format)
        except (WriterQueueFull, WriterClosed) as exc:
            self._not_recorded(p, record, str(exc))
            return
        with self._bytes_lock:
            self._unwritten_bytes += size
        self._announce.put((p, record, receipt, size))

    def _wait_for_telemetry_after(self, p: _Pending) -> None:
        """Interpolate, not extrapolate: wait until an attitude and a fix after the exposure
        have arrived (the link delivers them a little later), but no longer than the
        streams' stale limit (plus the link's delay): past it the prior is stale anyway,
        and says so. The deadline is the exposure's, so a backlog does not add up."""
        limits = [stale_limit_s(self.buffers.attitude_period_s()),
                  stale_limit_s(self.buffers.fix_period_s())]
        limit = max((x for x in limits if x is not None), default=0.0)
        wait_s = min(LINK_TIMEOUT_S, limit + LINK_DELAY_ALLOWANCE_S)
        deadline = p.stamp_ns + int(wait_s * 1e9)
        while self.clock.now_ns() < deadline and not self._stop_waiting():
            att = self.buffers.newest_attitude_ns()
            fix = self.buffers.newest_fix_ns()
            if att is not None and att >= p.boot_ns and (fix is None or fix >= p.boot_ns):
                return
            time.sleep(0.002)

    def _stop_waiting(self) -> bool:
        return self.writer.failure is not None

    def _announcer(self) -> None:
        """Announce each photo once it is on disk (or has failed to get there), in order."""
        while True:
            item = self._announce.get()
            if item is None:
                return
            p, record, receipt, size = item
            error = self._await_receipt(receipt)
            with self._bytes_lock:
                self._unwritten_bytes -= size
            if error is not None:
                self._not_recorded(p, record, error)
                continue
            with self._stats_lock:
                self.stats.photos += 1
                if record is not None and record.extra.get("stale"):
                    self.stats.stale_priors += 1
            if self.protocol is not None:
                self.protocol.image_captured(record, True, p.index)

    def _await_receipt(self, receipt: Durable) -> str | None:
        """None once the photo is on disk, else why it is not."""
        while True:
            try:
                if receipt.wait(0.2):
                    return None
            except WriterError as exc:
                return str(exc)
            failure = self.writer.failure
            if failure is not None and not receipt.done():
                return f"flight log writer stopped: {failure}"

    def _not_recorded(self, p: _Pending, record: CaptureRecord | None, why: str) -> None:
        with self._stats_lock:  # three threads report losses
            self.stats.dropped += 1
        self.event("error", f"photo {p.seq} not recorded: {why}")
        if self.protocol is not None:
            self.protocol.image_captured(record, False, p.index)

    def _missed(self, slots: int) -> None:
        self.stats.missed_slots += slots
        self._missed_unreported += slots

    def _report_missed(self, final: bool = False) -> None:
        now = time.monotonic()
        if self._missed_unreported and (final or now >= self._next_missed_report):
            n, self._missed_unreported = self._missed_unreported, 0
            self._next_missed_report = now + MISSED_REPORT_S
            self.event("warning", f"{n} trigger slot(s) missed (the camera, the link or the "
                       f"session could not keep up; {self.stats.missed_slots} so far)")

    def _closing_event(self) -> None:
        st = self.stats
        lost = sum(self.link.status.source_lost.values())
        self.event("info", f"capture ended: {self._seq} photo(s) taken, {st.dropped} not "
                   f"recorded, {st.refused} trigger(s) refused, {st.missed_slots} slot(s) "
                   f"missed, {lost} MAVLink message(s) lost"
                   + (f"; {self.failure}" if self.failure else ""))

    # ------------------------------------------------------------------ telemetry
    def _on_message(self, msg: object, host_ns: int) -> None:
        try:
            self._take_message(msg, host_ns)
        except WriterClosed:
            pass  # the session is finishing
        except WriterQueueFull:
            pass  # the writer counts what it refused and logs it as an event

    def _take_message(self, msg: object, host_ns: int) -> None:
        kind = msg.get_type()  # type: ignore[attr-defined]
        if msg.get_srcComponent() == self.link.component:  # type: ignore[attr-defined]
            return  # our own echo
        try:
            self.writer.write_mavlink(kind, fields(msg), sysid=msg.get_srcSystem(),  # type: ignore
                                      compid=msg.get_srcComponent())  # type: ignore
        except (WriterQueueFull, WriterClosed):
            pass  # the writer counts what it refused and logs it as an event
        if kind == "ATTITUDE_QUATERNION":
            q = (msg.q2, msg.q3, msg.q4, msg.q1)  # type: ignore[attr-defined]
            self.buffers.add_attitude(msg.time_boot_ms * 1_000_000, np.array(q),  # type: ignore
                                      kind)
        elif kind == "ATTITUDE" and self.buffers.attitude_source != "ATTITUDE_QUATERNION":
            R = euler_to_matrix(msg.roll, msg.pitch, msg.yaw)  # type: ignore[attr-defined]
            self.buffers.add_attitude(msg.time_boot_ms * 1_000_000, matrix_to_quat(R), kind)
        elif kind == "GPS_RAW_INT":
            ok = msg.fix_type >= 3  # type: ignore[attr-defined]
            sh, sv = gnss_sigmas(msg.fix_type, msg.eph, msg.epv,  # type: ignore[attr-defined]
                                 getattr(msg, "h_acc", 0), getattr(msg, "v_acc", 0))
            vel_acc_mm_s = getattr(msg, "vel_acc", 0) or 0
            self.buffers.set_accuracy(sh, sv, msg.fix_type,  # type: ignore[attr-defined]
                                      vel_acc_mm_s / 1000 if vel_acc_mm_s > 0 else None)
            if ok != self._fix_ok:
                if self._fix_ok is not None or not ok:
                    self.event("warning" if not ok else "info",
                               f"GNSS fix {'lost' if not ok else 'back'} (fix type "
                               f"{msg.fix_type})")  # type: ignore[attr-defined]
                self._fix_ok = ok
            if ok:
                self.writer.write_fix(host_ns, msg.lat / 1e7, msg.lon / 1e7,  # type: ignore
                                      msg.alt / 1000, [sh**2, 0, 0, 0, sh**2, 0, 0, 0, sv**2])
        elif kind == "LOCAL_POSITION_NED":
            self.buffers.add_velocity(msg.time_boot_ms * 1_000_000,  # type: ignore
                                      np.array([msg.vx, msg.vy, msg.vz]))  # type: ignore
        elif kind == "GLOBAL_POSITION_INT" and self._fix_ok is not False:
            lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000  # type: ignore
            if self.frame is None:
                self.frame = EnuFrame(lat, lon, alt)
                self.writer.set_origin(Origin(lat, lon, alt))
                self.event("info", f"origin set at {lat:.7f}, {lon:.7f}, {alt:.1f} m")
            v_ned = (msg.vx / 100, msg.vy / 100, msg.vz / 100)  # type: ignore[attr-defined]
            self.buffers.add_position(msg.time_boot_ms * 1_000_000, lat, lon, alt,  # type: ignore
                                      v_ned)
            self._vehicle_pose(host_ns, lat, lon, alt)

    def _vehicle_pose(self, host_ns: int, lat: float, lon: float, alt: float) -> None:
        assert self.frame is not None
        p = self.frame.to_enu(lat, lon, alt)
        if self._last_xy is not None:
            self._distance_m += float(np.linalg.norm(p[:2] - self._last_xy))
        self._last_xy = p[:2]
        if host_ns - self._last_pose_ns < 100_000_000 or not self.link.timesync.ready:
            return
        att = self.buffers.attitude_at(self.link.timesync.boot_ns(host_ns))
        if att is None:
            return
        self._last_pose_ns = host_ns
        self.writer.write_vehicle_pose(host_ns, p, matrix_to_quat(R_ENU_NED @ att.R_ned_body))

    # ------------------------------------------------------------------ events, disk
    def event(self, level: str, text: str) -> None:
        self.stats.events.append(f"{level}: {text}")
        log.log(logging.WARNING if level in ("warning", "error") else logging.INFO, text)
        writer = getattr(self, "writer", None)
        if writer is not None:
            try:
                writer.write_event(level, text, name="capture")
            except (WriterQueueFull, WriterClosed):
                pass
        if level in ("warning", "error"):
            severity = M.MAV_SEVERITY_WARNING if level == "warning" else M.MAV_SEVERITY_ERROR
            self.link.send_statustext(severity, f"wirescan: {text}")

    def _disk_short_of(self, photo_bytes: int) -> str | None:
        """Why this photo must not be queued (the disk could not take it and still finish
        the file), or None."""
        try:
            free = shutil.disk_usage(self.out).free
        except OSError as exc:
            return f"cannot read free space of {self.out}: {exc.strerror}"
        with self._bytes_lock:
            queued = self._unwritten_bytes
        flushes = self.writer.stats.flushes if getattr(self, "writer", None) else 0
        need = photo_bytes + queued + END_OF_FILE_BYTES + SUMMARY_BYTES_PER_CHUNK * (flushes + 1)
        if free >= need:
            return None
        return (f"disk full: {free / 1e6:.2f} MB free in {self.out}, this photo and the end "
                f"of the file need {need / 1e6:.2f} MB")

    def _check_disk(self, first: bool = False) -> bool:
        free = shutil.disk_usage(self.out).free
        if free >= self.min_free_bytes:
            return True
        text = (f"disk low: {free / 1e6:.0f} MB free in {self.out} "
                f"(threshold {self.min_free_bytes / 1e6:.0f} MB)")
        if first:
            raise WirescanError(f"{text}: not starting")
        self.disk_low = True
        self._fail(text)
        return False

    def status_line(self) -> str:
        st = self.link.status
        fix = self.buffers.latest_fix()
        q = self.writer.queue_depth if getattr(self, "writer", None) else 0
        free = shutil.disk_usage(self.out).free / 1e9
        gnss = "no fix" if fix is None else f"fix {fix.fix_type} +-{fix.sigma_h_m:.2f} m"
        sync = self.link.timesync.state()
        return (f"link {'up' if st.connected else 'DOWN'} | {gnss} | sync {sync.source} | "
                f"photos {self.stats.photos} | queue {q} | free {free:.1f} GB")
