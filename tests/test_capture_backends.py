"""Camera backends and stream fallback, without hardware."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from mavlink_helpers import free_port, scene_trajectory

from capture.camera import CameraError
from capture.cameras import UvcCamera, camera_names, make_camera
from capture.clock import SystemClock
from capture.link import VehicleLink
from sim.autopilot import EmulatedAutopilot


def test_registered_backends() -> None:
    assert {"oak", "uvc", "pattern", "sim"} <= set(camera_names())
    with pytest.raises(CameraError, match="no camera backend"):
        make_camera("nope", {}, SystemClock())


def test_uvc_backend_reads_a_video_source(tmp_path: Path) -> None:
    """OpenCV's VideoCapture takes a file where a device index would go: the same code path."""
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (320, 240))
    for i in range(5):
        writer.write(np.full((240, 320, 3), 40 * i, np.uint8))
    writer.release()
    cam = UvcCamera({"device": str(video), "K": [300, 0, 160, 0, 300, 120, 0, 0, 1]},
                    SystemClock())
    cam.open()
    frame = cam.trigger()
    assert frame.format == "jpeg" and (frame.width, frame.height) == (320, 240)
    assert cv2.imdecode(np.frombuffer(frame.data, np.uint8), cv2.IMREAD_COLOR).shape == (240, 320, 3)
    assert cam.calibration().fx == 300
    cam.close()
    with pytest.raises(CameraError, match="cannot be opened"):
        UvcCamera({"device": str(tmp_path / "none.avi")}, SystemClock()).open()


def test_refused_stream_falls_back() -> None:
    scene, world, traj, frame = scene_trajectory()
    port = free_port()
    events = []
    ap = EmulatedAutopilot(traj, f"udpout:127.0.0.1:{port}", frame=frame,
                           refuse=("ATTITUDE_QUATERNION",))
    link = VehicleLink(f"udpin:127.0.0.1:{port}", on_event=lambda lv, t: events.append(t))
    with ap:
        link.start()
        try:
            assert link.wait_connected(10)
            import time

            end = time.monotonic() + 5
            while time.monotonic() < end and link.status.streams.get("ATTITUDE") != "ok":
                time.sleep(0.05)
        finally:
            link.stop()
    assert link.status.streams["ATTITUDE_QUATERNION"] == "refused"
    assert link.status.streams["ATTITUDE"] == "ok"
    assert any("ATTITUDE_QUATERNION refused" in e for e in events)
