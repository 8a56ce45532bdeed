"""A capture session: link, time sync, pose priors, triggers, camera and flight log.

The telemetry goes to the log as it arrives; a trigger thread takes photos
and pairs each with its prior at mid-exposure. Neither waits on the disk:
the flight-log writer's queue takes everything, and what it refuses is
recorded as an event. Free disk space is watched; below the threshold the
session stops triggering, says so, and finishes the file.
"""

from __future__ import annotations

import logging
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Camera, CameraBusy, CameraError
from .camera_protocol import CameraProtocol
from .clock import Clock
from .errors import WriterClosed, WriterQueueFull
from .flightlog import CameraMount, FlightLogWriter, Origin
from .geo import EnuFrame
from .link import VehicleLink
from .mavlink_io import fields, mavlink
from .pose_prior import PriorConfig, TelemetryBuffers, capture_record, gnss_sigmas
from .rotations import R_ENU_NED, euler_to_matrix, matrix_to_quat

log = logging.getLogger(__name__)
M = mavlink


@dataclass(frozen=True)
class Trigger:
    """``interval`` (seconds) or ``distance`` (metres travelled), or ``mavlink`` (commands)."""

    kind: str
    value: float = 0.0

    @classmethod
    def parse(cls, text: str) -> Trigger:
        from .errors import WirescanError

        if text == "mavlink":
            return cls("mavlink")
        kind, _, amount = text.partition(":")
        unit = {"interval": "s", "distance": "m"}.get(kind)
        if unit is None or not amount.endswith(unit):
            raise WirescanError(f"trigger {text!r}: use interval:2s, distance:5m or mavlink")
        try:
            value = float(amount[: -len(unit)])
        except ValueError:
            raise WirescanError(f"trigger {text!r}: {amount!r} is not a number") from None
        if value <= 0:
            raise WirescanError(f"trigger {text!r}: must be positive")
        return cls(kind, value)


@dataclass
class SessionStats:
    photos: int = 0
    refused: int = 0
    dropped: int = 0
    events: list[str] = field(default_factory=list)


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
        self._stop = threading.Event()
        self._seq = 0
        self._last_pose_ns = 0
        self._fix_ok: bool | None = None
        self._distance_m = 0.0
        self._last_xy: np.ndarray | None = None
        self.disk_low = False
        self.protocol = None  # the MAVLink camera protocol, set up in run()

    # ------------------------------------------------------------------ life cycle
    def run(self, duration_s: float | None = None) -> None:
        """Record until :meth:`stop`, ``duration_s`` or ``max_photos``; finishes the file."""
        self.out.mkdir(parents=True, exist_ok=True)
        self._check_disk(first=True)
        self.camera.open()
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
                end = None if duration_s is None else time.monotonic() + duration_s
                next_shot = None
                next_disk = 0.0
                remote: list = [None, 0, 0]  # interval ns, photos left (0: until stopped), next
                while not self._stop.is_set() and (end is None or time.monotonic() < end):
                    if time.monotonic() >= next_disk:
                        if not self._check_disk():
                            break
                        next_disk = time.monotonic() + 2.0
                    if not self._ready():
                        time.sleep(0.01)
                        continue
                    self._remote(remote)
                    if self.trigger.kind == "interval":
                        now = self.clock.now_ns()
                        if next_shot is None or now >= next_shot:
                            next_shot = (now if next_shot is None else next_shot) + \
                                int(self.trigger.value * 1e9)
                            self.take_photo()
                    elif self.trigger.kind == "distance" and self._distance_m >= self.trigger.value:
                        self._distance_m -= self.trigger.value
                        self.take_photo()
                    if self.max_photos is not None and self._seq >= self.max_photos:
                        break
                    time.sleep(0.002)
                self.link.remove_listener(self._on_message)
                self.link.remove_listener(self.protocol)
        finally:
            self.link.remove_listener(self._on_message)
            if self.protocol is not None:
                self.link.remove_listener(self.protocol)
            self.camera.close()

    def _remote(self, remote: list) -> None:
        """Photos asked for over MAVLink: single shots and interval captures."""
        assert self.protocol is not None
        while True:
            try:
                req = self.protocol.requests.get_nowait()
            except Exception:
                break
            if req.stop:
                remote[:] = [None, 0, 0]
            elif req.interval_s <= 0:
                self.take_photo()
            else:
                remote[:] = [int(req.interval_s * 1e9), req.count, self.clock.now_ns()]
        if remote[0] is not None and self.clock.now_ns() >= remote[2]:
            self.take_photo()
            remote[2] += remote[0]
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

    # ------------------------------------------------------------------ photos
    def take_photo(self) -> bool:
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
        boot = self.link.timesync.boot_ns(stamp)
        self._wait_for_attitude_after(boot)
        record = capture_record(self._seq, stamp, boot, self.buffers, self.frame, self.mount,
                                self.prior, {"exposure_s": frame.exposure_s,
                                             "sync": self.link.timesync.state().source})
        try:
            self.writer.write_photo(frame.data, record, seq=self._seq, stamp_ns=stamp,
                                    fmt=frame.format)
        except (WriterQueueFull, WriterClosed) as exc:
            self.stats.dropped += 1
            self.event("error", f"photo {self._seq} not recorded: {exc}")
            if self.protocol is not None:
                self.protocol.image_captured(record, False)
            return False
        self._seq += 1
        self.stats.photos += 1
        if self.protocol is not None:
            self.protocol.image_captured(record, True)
        return True

    def _wait_for_attitude_after(self, boot_ns: int, timeout_s: float = 1.0) -> None:
        """Interpolate, not extrapolate: wait until a sample after the exposure has arrived
        (the link delivers it a little later); on timeout the prior says how stale it is."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            newest = self.buffers.newest_attitude_ns()
            if newest is not None and newest >= boot_ns:
                return
            time.sleep(0.002)

    # ------------------------------------------------------------------ telemetry
    def _on_message(self, msg: object, host_ns: int) -> None:
        try:
            self._take_message(msg, host_ns)
        except WriterClosed:
            pass  # the session is finishing
        except WriterQueueFull:
            self.stats.dropped += 1

    def _take_message(self, msg: object, host_ns: int) -> None:
        kind = msg.get_type()  # type: ignore[attr-defined]
        if msg.get_srcComponent() == self.link.component:  # type: ignore[attr-defined]
            return  # our own echo
        try:
            self.writer.write_mavlink(kind, fields(msg), sysid=msg.get_srcSystem(),  # type: ignore
                                      compid=msg.get_srcComponent())  # type: ignore
        except (WriterQueueFull, WriterClosed):
            self.stats.dropped += 1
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
            self.buffers.set_accuracy(sh, sv, msg.fix_type)  # type: ignore[attr-defined]
            if ok != self._fix_ok:
                if self._fix_ok is not None or not ok:
                    self.event("warning" if not ok else "info",
                               f"GNSS fix {'lost' if not ok else 'back'} (fix type "
                               f"{msg.fix_type})")  # type: ignore[attr-defined]
                self._fix_ok = ok
            if ok:
                self.writer.write_fix(host_ns, msg.lat / 1e7, msg.lon / 1e7,  # type: ignore
                                      msg.alt / 1000, [sh**2, 0, 0, 0, sh**2, 0, 0, 0, sv**2])
        elif kind == "GLOBAL_POSITION_INT" and self._fix_ok is not False:
            lat, lon, alt = msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1000  # type: ignore
            if self.frame is None:
                self.frame = EnuFrame(lat, lon, alt)
                self.writer.set_origin(Origin(lat, lon, alt))
                self.event("info", f"origin set at {lat:.7f}, {lon:.7f}, {alt:.1f} m")
            self.buffers.add_position(msg.time_boot_ms * 1_000_000, lat, lon, alt)  # type: ignore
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
        self.writer.write_vehicle_pose(host_ns, p, matrix_to_quat(R_ENU_NED @ att[0]))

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

    def _check_disk(self, first: bool = False) -> bool:
        free = shutil.disk_usage(self.out).free
        if free >= self.min_free_bytes:
            return True
        text = (f"disk low: {free / 1e6:.0f} MB free in {self.out} "
                f"(threshold {self.min_free_bytes / 1e6:.0f} MB); triggering stopped")
        if first:
            from .errors import WirescanError

            raise WirescanError(text.replace("; triggering stopped", ": not starting"))
        self.event("error", text)
        self.disk_low = True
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
