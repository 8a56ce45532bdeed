"""The MAVLink camera protocol (v2), so a ground station can trigger capture.

Answers MAV_CMD_REQUEST_MESSAGE (and the older specific requests) for
CAMERA_INFORMATION, CAMERA_SETTINGS, STORAGE_INFORMATION and
CAMERA_CAPTURE_STATUS; handles MAV_CMD_IMAGE_START_CAPTURE (interval, count,
and a repeated single-capture sequence number taken once) and
MAV_CMD_IMAGE_STOP_CAPTURE, and the older MAV_CMD_DO_DIGICAM_CONTROL; sends
CAMERA_IMAGE_CAPTURED with the geotag and a monotonic image index for each
photo once it is on disk (``capture_result`` 0 for a photo that did not get
there). The photos themselves are taken by the capture session's own thread:
this handler only queues requests and answers.
"""

from __future__ import annotations

import logging
import queue
import shutil
from dataclasses import dataclass
from pathlib import Path

from .flightlog import CaptureRecord
from .mavlink_io import mavlink

log = logging.getLogger(__name__)
M = mavlink

REQUESTABLE = {
    M.MAVLINK_MSG_ID_CAMERA_INFORMATION: "CAMERA_INFORMATION",
    M.MAVLINK_MSG_ID_CAMERA_SETTINGS: "CAMERA_SETTINGS",
    M.MAVLINK_MSG_ID_STORAGE_INFORMATION: "STORAGE_INFORMATION",
    M.MAVLINK_MSG_ID_CAMERA_CAPTURE_STATUS: "CAMERA_CAPTURE_STATUS",
}
OLD_REQUESTS = {
    M.MAV_CMD_REQUEST_CAMERA_INFORMATION: "CAMERA_INFORMATION",
    M.MAV_CMD_REQUEST_CAMERA_SETTINGS: "CAMERA_SETTINGS",
    M.MAV_CMD_REQUEST_STORAGE_INFORMATION: "STORAGE_INFORMATION",
    M.MAV_CMD_REQUEST_CAMERA_CAPTURE_STATUS: "CAMERA_CAPTURE_STATUS",
}


@dataclass(frozen=True)
class ShotRequest:
    interval_s: float  # 0: a single photo
    count: int  # 0: until stopped
    stop: bool = False


class CameraProtocol:
    """Listener for a :class:`~capture.link.VehicleLink`; the session drains :attr:`requests`."""

    def __init__(self, link, session, *, vendor: str = "wirescan", model: str = "capture",
                 focal_length_mm: float = 0.0, sensor_mm: tuple[float, float] = (0.0, 0.0)
                 ) -> None:
        self.link = link
        self.session = session
        self.vendor, self.model = vendor, model
        self.focal_length_mm, self.sensor_mm = focal_length_mm, sensor_mm
        self.requests: queue.Queue[ShotRequest] = queue.Queue()
        self._last_single_seq: int | None = None
        self.capturing_interval_s = 0.0
        self.image_index = 0

    # ------------------------------------------------------------------ incoming
    def __call__(self, msg: object, host_ns: int) -> None:
        if msg.get_type() != "COMMAND_LONG":  # type: ignore[attr-defined]
            return
        me = self.link.status.vehicle_sysid or 1
        if msg.target_system not in (0, me) or \
                msg.target_component not in (0, self.link.component):  # type: ignore
            return
        cmd = int(msg.command)  # type: ignore[attr-defined]
        handler = {
            M.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            M.MAV_CMD_IMAGE_START_CAPTURE: self._start,
            M.MAV_CMD_IMAGE_STOP_CAPTURE: self._stop,
            M.MAV_CMD_DO_DIGICAM_CONTROL: self._digicam,
            M.MAV_CMD_SET_CAMERA_MODE: lambda m: M.MAV_RESULT_ACCEPTED,
        }.get(cmd)
        if cmd in OLD_REQUESTS:
            result = M.MAV_RESULT_ACCEPTED
            self._ack(msg, cmd, result)
            self._send(OLD_REQUESTS[cmd])
            return
        if handler is None:
            if msg.target_component == self.link.component:  # type: ignore[attr-defined]
                self._ack(msg, cmd, M.MAV_RESULT_UNSUPPORTED)
            return
        result = handler(msg)
        if result is not None:
            self._ack(msg, cmd, result)
        if cmd == M.MAV_CMD_REQUEST_MESSAGE and result == M.MAV_RESULT_ACCEPTED:
            self._send(REQUESTABLE[int(msg.param1)])  # type: ignore[attr-defined]

    def _ack(self, msg: object, cmd: int, result: int) -> None:
        self.link.send(self.link.conn.mav.command_ack_encode(
            cmd, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))  # type: ignore

    def _request_message(self, msg: object) -> int:
        return M.MAV_RESULT_ACCEPTED if int(msg.param1) in REQUESTABLE else \
            M.MAV_RESULT_UNSUPPORTED  # type: ignore[attr-defined]

    def _refusal(self) -> int | None:
        """Why a capture cannot start now, as a MAV_RESULT (None: it can)."""
        if not self.session.ready:
            self.session.event("warning", "trigger refused: no time sync or pose yet")
            return M.MAV_RESULT_TEMPORARILY_REJECTED
        if self.session.disk_low:
            self.session.event("warning", "trigger refused: disk low")
            return M.MAV_RESULT_DENIED
        return None

    def _start(self, msg: object) -> int:
        interval = float(msg.param2)  # type: ignore[attr-defined]
        count = int(msg.param3)  # type: ignore[attr-defined]
        seq = int(msg.param4)  # type: ignore[attr-defined]
        refused = self._refusal()
        if refused is not None:
            return refused
        if count == 1:
            if seq != 0 and seq == self._last_single_seq:
                return M.MAV_RESULT_ACCEPTED  # a repeated command: the photo was taken already
            self._last_single_seq = seq
            self.requests.put(ShotRequest(0.0, 1))
        else:
            if interval <= 0:
                return M.MAV_RESULT_DENIED
            self.capturing_interval_s = interval
            self.requests.put(ShotRequest(interval, count))
        return M.MAV_RESULT_ACCEPTED

    def _stop(self, msg: object) -> int:
        self.capturing_interval_s = 0.0
        self.requests.put(ShotRequest(0.0, 0, stop=True))
        return M.MAV_RESULT_ACCEPTED

    def _digicam(self, msg: object) -> int:
        if int(msg.param5) != 1:  # type: ignore[attr-defined]  # param5: shoot
            return M.MAV_RESULT_ACCEPTED
        refused = self._refusal()
        if refused is not None:
            return refused
        self.requests.put(ShotRequest(0.0, 1))
        return M.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ outgoing
    def _boot_ms(self) -> int:
        ts = self.link.timesync
        return ts.boot_ns(self.link.clock.now_ns()) // 1_000_000 if ts.ready else 0

    def _send(self, name: str) -> None:
        mav = self.link.conn.mav
        boot = self._boot_ms()
        if name == "CAMERA_INFORMATION":
            cal = self.session.camera.calibration()
            msg = mav.camera_information_encode(
                boot, _pad(self.vendor, 32), _pad(self.model, 32), 0x00010000,
                self.focal_length_mm, self.sensor_mm[0], self.sensor_mm[1], cal.width,
                cal.height, 0, M.CAMERA_CAP_FLAGS_CAPTURE_IMAGE, 0, b"")
        elif name == "CAMERA_SETTINGS":
            msg = mav.camera_settings_encode(boot, M.CAMERA_MODE_IMAGE)
        elif name == "STORAGE_INFORMATION":
            total, used, free = _disk_mib(self.session.out)
            msg = mav.storage_information_encode(boot, 1, 1, M.STORAGE_STATUS_READY, total,
                                                 used, free, 0.0, 0.0)
        else:
            total, used, free = _disk_mib(self.session.out)
            status = 3 if self.capturing_interval_s > 0 else 0  # 3: interval capture running
            msg = mav.camera_capture_status_encode(boot, status, 0, self.capturing_interval_s,
                                                   0, free, self.image_index)
        self.link.send(msg)

    def image_captured(self, record: CaptureRecord | None, ok: bool,
                       index: int | None = None) -> None:
        """CAMERA_IMAGE_CAPTURED for one photo: sent once the photo is on disk (result 1)
        or known not to get there (result 0). ``index`` is the photo's place among every
        photo taken (the session numbers them at the trigger; announcements of photos
        still on their way to the disk may come later)."""
        mav = self.link.conn.mav
        lat = lon = alt = 0
        q = [1.0, 0.0, 0.0, 0.0]
        if record is not None and record.lat_deg is not None:
            lat, lon = int(record.lat_deg * 1e7), int(record.lon_deg * 1e7)  # type: ignore
            alt = int((record.alt_m or 0.0) * 1000)
        if record is not None:
            x, y, z, w = record.q_enu_camera_xyzw
            q = [w, x, y, z]
        if index is None:
            index = self.image_index
        stamp_us = record.stamp_ns // 1000 if record is not None else 0
        self.link.send(mav.camera_image_captured_encode(
            self._boot_ms(), stamp_us, 0, lat, lon, alt, 0, q, index, 1 if ok else 0,
            f"flight.mcap#{index}".encode()))
        self.image_index = max(self.image_index, index + 1)


def _pad(text: str, n: int) -> list[int]:
    raw = text.encode()[:n]
    return list(raw) + [0] * (n - len(raw))


def _disk_mib(path: Path) -> tuple[float, float, float]:
    u = shutil.disk_usage(path)
    return u.total / 2**20, u.used / 2**20, u.free / 2**20
