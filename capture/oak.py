"""The Luxonis OAK camera through depthai v3 (``pip install wirescan[companion]``).

Full-resolution stills from the colour camera: the v3 Camera node has no still
output yet, so (as in Luxonis' own "camera still max res" example) a Script
node forwards one full-resolution frame when a trigger message arrives; the
frame is JPEG-encoded on the device (VideoEncoder, MJPEG) and only that JPEG
crosses the USB link. Frame timestamps are on the host-synchronised steady
clock (``dai.Clock.now()`` tracks ``time.monotonic()``), mapped here to the
capture clock. The OAK's own IMU gives gravity in the camera frame when the
autopilot gives no attitude. Calibration comes from the device's EEPROM
(``rational_polynomial`` with its 8 coefficients).

Without a device, everything but the on-device pipeline is exercised by the
tests (script, timestamp mapping, calibration and IMU conversions); with no
OAK plugged in, :meth:`OakCamera.open` says so in one line instead of waiting.
"""

from __future__ import annotations

import threading
import time
from datetime import timedelta
from typing import Any

import numpy as np

from .camera import CameraBusy, CameraError, Frame
from .clock import Clock
from .flightlog import Calibration

# Runs on the device: keep the newest full-resolution frame; on a trigger, send the
# first frame that started after the trigger arrived.
STILL_SCRIPT = """
while True:
    trigger = node.inputs["trigger"].get()
    while True:
        frame = node.inputs["frames"].get()
        if frame.getTimestamp() >= trigger.getTimestamp():
            node.outputs["still"].send(frame)
            break
"""

SETTINGS = {"socket", "jpeg_quality", "fps", "imu_hz", "timeout_s"}


def steady_to_clock_ns(stamp: timedelta, clock: Clock, steady_now_s: float | None = None
                       ) -> int:
    """A depthai host-synchronised timestamp -> the capture clock (ns)."""
    now_steady = time.monotonic() if steady_now_s is None else steady_now_s
    return clock.now_ns() - int((now_steady - stamp.total_seconds()) * 1e9)


def calibration_from(handler: Any, socket: Any, width: int, height: int) -> Calibration:
    """The device calibration of ``socket`` at ``width`` x ``height``."""
    K = np.asarray(handler.getCameraIntrinsics(socket, width, height), float)
    d = list(handler.getDistortionCoefficients(socket))[:8]
    d += [0.0] * (8 - len(d))
    return Calibration(width, height, tuple(K.ravel()), tuple(float(v) for v in d),
                       "rational_polynomial")


def gravity_from_imu(accel_xyz: np.ndarray, R_camera_imu: np.ndarray) -> np.ndarray:
    """Unit gravity (down) in the camera frame from the OAK accelerometer (at rest the
    accelerometer reads the reaction to gravity, pointing up)."""
    g = -R_camera_imu @ np.asarray(accel_xyz, float)
    n = np.linalg.norm(g)
    if n < 1e-6:
        raise CameraError("OAK IMU reads no acceleration")
    return g / n


class OakCamera:
    name = "oak"

    def __init__(self, settings: dict[str, Any], clock: Clock) -> None:
        unknown = sorted(set(settings) - SETTINGS)
        if unknown:
            raise CameraError(f"unknown [camera] key(s) for oak: {', '.join(unknown)}")
        self.settings = settings
        self.clock = clock
        self._busy = threading.Lock()
        self._pipeline = None
        self.last_gravity_camera: np.ndarray | None = None

    def open(self) -> None:
        try:
            import depthai as dai
        except ImportError:
            raise CameraError("the OAK camera needs depthai: pip install 'wirescan[companion]'"
                              ) from None
        if not dai.Device.getAllAvailableDevices():
            raise CameraError("no OAK device found (USB cable, power, udev rules?)")
        socket = getattr(dai.CameraBoardSocket, self.settings.get("socket", "CAM_A"))
        pipeline = dai.Pipeline()
        cam = pipeline.create(dai.node.Camera).build(socket)
        full = cam.requestFullResolutionOutput(type=dai.ImgFrame.Type.NV12,
                                               fps=float(self.settings.get("fps", 5)))
        script = pipeline.create(dai.node.Script)
        script.setScript(STILL_SCRIPT)
        script.inputs["frames"].setBlocking(False)
        script.inputs["frames"].setMaxSize(1)
        full.link(script.inputs["frames"])
        encoder = pipeline.create(dai.node.VideoEncoder)
        encoder.setDefaultProfilePreset(float(self.settings.get("fps", 5)),
                                        dai.VideoEncoderProperties.Profile.MJPEG)
        encoder.setQuality(int(self.settings.get("jpeg_quality", 92)))
        script.outputs["still"].link(encoder.input)
        self._trigger_q = script.inputs["trigger"].createInputQueue()
        self._still_q = encoder.out.createOutputQueue(maxSize=4, blocking=False)
        imu = pipeline.create(dai.node.IMU)
        imu.enableIMUSensor(dai.IMUSensor.ACCELEROMETER_RAW, int(self.settings.get("imu_hz", 100)))
        imu.setBatchReportThreshold(1)
        imu.setMaxBatchReports(10)
        self._imu_q = imu.out.createOutputQueue(maxSize=50, blocking=False)
        pipeline.start()
        self._pipeline = pipeline
        self._dai = dai
        self._socket = socket
        device = pipeline.getDefaultDevice()
        self._calib_handler = device.readCalibration()
        self._size = (full.getWidth(), full.getHeight()) if hasattr(full, "getWidth") else None

    def calibration(self) -> Calibration:
        if self._pipeline is None:
            raise CameraError("OAK camera not open")
        w, h = self._size or (4056, 3040)
        return calibration_from(self._calib_handler, self._socket, w, h)

    def trigger(self) -> Frame:
        if self._pipeline is None:
            raise CameraError("OAK camera not open")
        if not self._busy.acquire(blocking=False):
            raise CameraBusy("OAK camera is still taking the previous photo")
        try:
            msg = self._dai.Buffer()
            msg.setTimestamp(timedelta(seconds=time.monotonic()))
            self._trigger_q.send(msg)
            end = time.monotonic() + float(self.settings.get("timeout_s", 3.0))
            while time.monotonic() < end:
                still = self._still_q.tryGet()
                if still is not None:
                    break
                time.sleep(0.002)
            else:
                raise CameraError("OAK camera sent no still within the timeout")
            self._read_imu()
            exposure = still.getExposureTime().total_seconds()
            start = steady_to_clock_ns(still.getTimestamp(), self.clock) - int(exposure * 1e9)
            data = bytes(still.getData())
            w, h = self._size or (0, 0)
            return Frame(data, "jpeg", start, exposure, w, h,
                         int(still.getTimestampDevice().total_seconds() * 1e9))
        finally:
            self._busy.release()

    def _read_imu(self) -> None:
        packets = self._imu_q.tryGetAll() or []
        for data in packets:
            for p in data.packets:
                a = p.acceleroMeter
                # the OAK IMU axes relative to the colour camera come from the calibration
                R = np.asarray(self._calib_handler.getImuToCameraExtrinsics(self._socket))[:3, :3]
                self.last_gravity_camera = gravity_from_imu(np.array([a.x, a.y, a.z]), R)

    def close(self) -> None:
        if self._pipeline is not None:
            self._pipeline.stop()
            self._pipeline = None


def oak(settings: dict[str, Any], clock: Clock) -> OakCamera:
    return OakCamera(settings, clock)
