"""The OAK backend, as far as it runs without a device (depthai v3 installed)."""

from __future__ import annotations

import os
import time
from datetime import timedelta

import numpy as np
import pytest

try:
    import depthai as dai
except ImportError:
    if os.environ.get("CI"):
        raise  # CI installs the companion extra: the OAK code must be tested there
    pytest.skip("depthai not installed (pip install -e '.[companion]')", allow_module_level=True)

from capture.camera import CameraError
from capture.clock import ScaledClock
from capture.oak import (
    STILL_SCRIPT,
    OakCamera,
    calibration_from,
    gravity_from_imu,
    steady_to_clock_ns,
)


def test_still_script_compiles_and_host_nodes_build() -> None:
    compile(STILL_SCRIPT, "still_script", "exec")
    pipeline = dai.Pipeline(False)  # host-only: device nodes are refused without a device
    assert pipeline is not None


def test_no_device_is_one_clear_error() -> None:
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK is plugged in")
    t = time.monotonic()
    with pytest.raises(CameraError, match="no OAK device found"):
        OakCamera({}, ScaledClock()).open()
    assert time.monotonic() - t < 5, "must not sit in depthai's 11 s device search"


def test_unknown_setting_is_an_error() -> None:
    with pytest.raises(CameraError, match="unknown .* oak: iso"):
        OakCamera({"iso": 100}, ScaledClock())


def test_timestamp_mapping() -> None:
    clock = ScaledClock(start_ns=10**18)
    now = time.monotonic()
    stamp = timedelta(seconds=now - 0.25)  # a frame 250 ms ago on the steady clock
    got = steady_to_clock_ns(stamp, clock, steady_now_s=now)
    assert abs((clock.now_ns() - got) / 1e9 - 0.25) < 0.01


def test_calibration_from_device_handler() -> None:
    handler = dai.CalibrationHandler()
    socket = dai.CameraBoardSocket.CAM_A
    K = [[3000.0, 0, 2028], [0, 3001.0, 1520], [0, 0, 1]]
    handler.setCameraIntrinsics(socket, K, 4056, 3040)
    handler.setDistortionCoefficients(socket, [-0.1, 0.02, 0.001, -0.001, 0.0, 0, 0, 0, 0, 0,
                                               0, 0, 0, 0])
    cal = calibration_from(handler, socket, 4056, 3040)
    assert cal.distortion_model == "rational_polynomial" and len(cal.D) == 8
    assert cal.fx == pytest.approx(3000.0) and cal.cy == pytest.approx(1520.0, abs=1)
    assert cal.D[0] == pytest.approx(-0.1)


def test_gravity_from_imu() -> None:
    # camera looking forward, level: gravity points along camera +y (down)
    R_camera_imu = np.eye(3)
    g = gravity_from_imu(np.array([0.0, -9.81, 0.0]), R_camera_imu)
    assert np.allclose(g, [0, 1, 0])
    with pytest.raises(CameraError):
        gravity_from_imu(np.zeros(3), R_camera_imu)
