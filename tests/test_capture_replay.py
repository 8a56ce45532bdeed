"""A real vehicle's telemetry (an ArduPlane .tlog) replayed into capture."""

from __future__ import annotations

import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import shared_data
from mavlink_helpers import free_port

from capture.cameras import PatternCamera
from capture.clock import SystemClock
from capture.flightlog import CameraMount, FlightLog
from capture.link import VehicleLink
from capture.recorder import CaptureSession, Trigger
from capture.rotations import (
    R_ENU_NED,
    euler_to_matrix,
    matrix_to_quat,
    quat_to_matrix,
    rotation_angle_deg,
    slerp,
)
from sim.replay import replay

MOUNT = CameraMount((0.5, 0.5, 0.5, 0.5))  # forward camera


@pytest.mark.slow
def test_replayed_tlog_is_recorded_with_interpolated_attitudes(tmp_path: Path) -> None:
    tlog = shared_data("flightlogs/cuav-cmac-2016-arduplane.tlog")
    port = free_port()
    clock = SystemClock()
    link = VehicleLink(f"udpin:127.0.0.1:{port}", clock=clock).start()
    session = CaptureSession(link, PatternCamera({}, clock), tmp_path, clock=clock,
                             trigger=Trigger("interval", 0.5), mount=MOUNT)
    player = threading.Thread(target=replay, args=(tlog, f"udpout:127.0.0.1:{port}"),
                              kwargs={"speed": 2.0, "start_s": 70.0, "end_s": 130.0})
    player.start()
    try:
        assert link.wait_connected(15), "capture never synced to the replayed vehicle"
        session.run(duration_s=12.0)
    finally:
        player.join()
        link.stop()
    log = FlightLog.open(tmp_path / "flight.mcap")
    assert len(log.captures) >= 15
    att = []
    for m in log.messages(["/mavlink/ATTITUDE"]):  # as capture buffers them: increasing time
        if not att or m.data["time_boot_ms"] > att[-1].data["time_boot_ms"]:
            att.append(m)
    t = np.array([m.data["time_boot_ms"] * 1_000_000 for m in att])
    q = [matrix_to_quat(euler_to_matrix(m.data["roll"], m.data["pitch"], m.data["yaw"]))
         for m in att]
    interpolated = 0
    for cap in log.captures:
        assert cap.extra["sync"] == "arrival"  # a recording answers no TIMESYNC
        b = cap.extra["boot_ns"]
        i = int(np.searchsorted(t, b))
        assert 0 < i < len(t)
        f = (b - t[i - 1]) / (t[i] - t[i - 1])
        want = quat_to_matrix(slerp(q[i - 1], q[i], f)) @ quat_to_matrix(MOUNT.q_body_camera_xyzw)
        got = quat_to_matrix(cap.q_enu_camera_xyzw)
        assert rotation_angle_deg(R_ENU_NED @ want, got) < 0.03
        # where the nearest sample would be clearly off, the prior must not be it
        nearest = quat_to_matrix(q[i - 1] if f < 0.5 else q[i]) @ \
            quat_to_matrix(MOUNT.q_body_camera_xyzw)
        if rotation_angle_deg(R_ENU_NED @ nearest, got) > 0.2:
            interpolated += 1
    assert interpolated >= 3, "priors must be interpolated, not the nearest sample"
    spacing_ms = float(np.median(np.diff(t))) / 1e6
    assert max(c.attitude_age_ms for c in log.captures) <= spacing_ms / 2 + 60
    assert log.origin is not None
