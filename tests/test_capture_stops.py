"""Capture stops cleanly: on a full disk, on SIGTERM and SIGINT."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mavlink_helpers import free_port, scene_trajectory

from capture.cameras import PatternCamera
from capture.clock import SystemClock
from capture.errors import WirescanError
from capture.flightlog import CameraMount, FlightLog
from capture.link import VehicleLink
from capture.recorder import CaptureSession, Trigger
from sim.autopilot import EmulatedAutopilot

MOUNT = CameraMount((0.5, 0.5, 0.5, 0.5))


@pytest.fixture
def tiny_disk(tmpfs) -> Path:
    return tmpfs("4m")


def session_on(out: Path, **kw):
    scene, world, traj, frame = scene_trajectory()
    port = free_port()
    clock = SystemClock()
    ap = EmulatedAutopilot(traj, f"udpout:127.0.0.1:{port}", frame=frame, loop=True)
    link = VehicleLink(f"udpin:127.0.0.1:{port}", clock=clock)
    session = CaptureSession(link, PatternCamera({"width": 800, "height": 600}, clock), out,
                             clock=clock, trigger=Trigger("interval", 0.1), mount=MOUNT, **kw)
    return ap, link, session


def test_disk_low_stops_triggering_and_finishes_the_file(tiny_disk: Path) -> None:
    ap, link, session = session_on(tiny_disk, min_free_bytes=2_500_000)
    with ap:
        link.start()
        try:
            assert link.wait_connected(10)
            session.run(duration_s=30.0)  # stops long before, on the disk
        finally:
            link.stop()
    log = FlightLog.open(tiny_disk / "flight.mcap")
    assert log.recovery is None, "the file is finished cleanly"
    assert len(log.photos) >= 3
    assert any("disk low" in e.data.message for e in log.events)


def test_not_enough_disk_to_start(tmp_path: Path) -> None:
    ap, link, session = session_on(tmp_path, min_free_bytes=10**18)
    with pytest.raises(WirescanError, match="disk low.*not starting"):
        session.run(duration_s=1.0)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_finishes_the_file(tmp_path: Path, sig: int) -> None:
    port = free_port()
    ap = subprocess.Popen([sys.executable, "-m", "capture.cli", "sim", "autopilot", "--scene",
                           "drone-3wire", "--connect", f"udpout:127.0.0.1:{port}", "--loop",
                           "--duration", "40"], stderr=subprocess.DEVNULL)
    cap = subprocess.Popen([sys.executable, "-m", "capture.cli", "capture", "--connect",
                            f"udpin:127.0.0.1:{port}", "--camera", "pattern", "--trigger",
                            "interval:0.5s", "--out", str(tmp_path)], stderr=subprocess.PIPE,
                           stdout=subprocess.PIPE, text=True)
    try:
        path = tmp_path / "flight.mcap"
        end = time.monotonic() + 30
        while time.monotonic() < end:
            if path.exists():
                try:
                    if len(FlightLog.open(path).photos) >= 3:
                        break
                except Exception:
                    pass
            time.sleep(0.3)
        cap.send_signal(sig)
        out, err = cap.communicate(timeout=20)
    finally:
        ap.kill()
        ap.wait()
    assert cap.returncode == 0, err
    assert "recorded" in out
    log = FlightLog.open(path)
    assert log.recovery is None and len(log.photos) >= 3
