"""Replay of real telemetry, and the simulated camera behind capture's interface."""

from __future__ import annotations

import socket
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli, shared_data
from mavlink_helpers import free_port, scene_trajectory

from capture.camera import Camera
from capture.clock import ScaledClock
from capture.mavlink_io import connect
from sim.camera import SimCamera
from sim.replay import ReplayError, recorded_messages, replay
from sim.world_flight import camera_model


@pytest.fixture
def tlog() -> Path:
    return shared_data("flightlogs/cuav-cmac-2016-arduplane.tlog")


class Listener:
    """Receives everything sent to a loopback UDP port, in a thread, with arrival times."""

    def __init__(self) -> None:
        self.port = free_port()
        self.conn = connect(f"udpin:127.0.0.1:{self.port}", source_system=1, source_component=100)
        # a big receive buffer: the test's Python receiver must not be the bottleneck.
        # SO_RCVBUF is capped by net.core.rmem_max (4 MiB here: 8% of a 10x replay was
        # dropped under load); as root SO_RCVBUFFORCE (Linux's 33, not in Python's socket
        # module) passes the cap
        try:
            self.conn.port.setsockopt(socket.SOL_SOCKET, getattr(socket, "SO_RCVBUFFORCE", 33),
                                      32 * 1024 * 1024)
        except OSError:
            self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 32 * 1024 * 1024)
        self.got: list[tuple[float, str, object]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run)

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA":
                self.got.append((time.monotonic(), msg.get_type(), msg))

    def __enter__(self) -> Listener:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        time.sleep(0.3)
        self._stop.set()
        self._thread.join()


def test_tlog_replay_reproduces_sequence_and_timing(tlog: Path) -> None:
    """The first 12 s of a real ArduPlane flight at 3x: same messages, same order, same pace."""
    recorded = [r for r in recorded_messages(tlog) if r.t_s <= 12.0]
    assert len(recorded) > 5000
    speed = 3.0
    with Listener() as rx:
        sent = replay(tlog, f"udpout:127.0.0.1:{rx.port}", speed=speed, end_s=12.0)
    assert sent == len(recorded)
    assert [name for _, name, _ in rx.got] == [r.name for r in recorded]
    for name in ("ATTITUDE", "GLOBAL_POSITION_INT", "SYSTEM_TIME"):
        rec = np.array([r.t_s for r in recorded if r.name == name]) / speed
        got = np.array([t for t, n, _ in rx.got if n == name])
        assert abs((got[-1] - got[0]) - (rec[-1] - rec[0])) / (rec[-1] - rec[0]) < 0.10
        gaps_rec, gaps_got = np.diff(rec), np.diff(got)
        assert abs(np.median(gaps_got) - np.median(gaps_rec)) < 0.1 * np.median(gaps_rec) + 0.005


def test_replay_whole_log_fast_and_bad_input(tmp_path: Path, tlog: Path) -> None:
    with Listener() as rx:
        sent = replay(tlog, f"udpout:127.0.0.1:{rx.port}", speed=10.0, end_s=60.0)
    recorded = Counter(r.name for r in recorded_messages(tlog) if r.t_s <= 60.0)
    counts = Counter(name for _, name, _ in rx.got)
    assert sent == sum(recorded.values())
    assert counts["ATTITUDE"] >= 0.95 * recorded["ATTITUDE"]  # ~2.5k msg/s into Python
    assert "PARAM_REQUEST_LIST" not in counts  # the ground station's messages are not replayed
    port = rx.port
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    with pytest.raises(ReplayError):
        list(recorded_messages(bad))
    result = run_cli("sim", "replay", str(bad), "--connect", f"udpout:127.0.0.1:{port}")
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1


def test_flight_log_replays(tmp_path: Path) -> None:
    from conftest import write_full_log

    path = tmp_path / "f.mcap"
    write_full_log(path, photos=2)
    rec = list(recorded_messages(path))
    assert [r.name for r in rec] == ["ATTITUDE"] * 20
    assert rec[-1].t_s == pytest.approx(1.9, abs=1e-6)
    from capture.mavlink_io import mavlink

    parsed = mavlink.MAVLink(None).parse_char(rec[3].packet)
    assert parsed.get_type() == "ATTITUDE" and parsed.roll == pytest.approx(0.03)


def test_sim_camera_renders_true_pose_at_exposure() -> None:
    scene, world, traj, frame = scene_trajectory()
    clock = ScaledClock(start_ns=1_000_000_000_000_000_000, speed=1.0)
    cam = SimCamera(traj, camera_model(scene), scene.camera, clock,
                    flight_start_ns=clock.now_ns() - int(5e9), latency_s=0.05,
                    stamp_jitter_s=0.002, seed=1)
    assert isinstance(cam, Camera)
    cam.open()
    asked = clock.now_ns()
    f = cam.trigger()
    assert f.format == "jpeg" and (f.width, f.height) == (2400, 1800)
    e = cam.exposures[0]
    assert e.true_mid_ns - asked >= 0.05e9  # the latency passed before the exposure
    assert abs(f.mid_exposure_ns - e.true_mid_ns) < 0.01e9
    assert e.reported_mid_ns == f.mid_exposure_ns
    want = traj.camera_pose(e.flight_t_s)
    assert np.allclose(e.pose.position_enu_m, want.position_enu_m)
    assert cam.calibration().width == 2400
    cam.close()
