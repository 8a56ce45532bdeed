"""Capture against the emulated autopilot and the simulated camera, over real UDP."""

from __future__ import annotations

import dataclasses
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli
from mavlink_helpers import free_port

from capture.flightlog import FlightLog
from sim.autopilot import Faults
from sim.fly import fly
from sim.scene import load_scene, scene_to_dict


def small_scene():
    """drone-3wire with a small camera, so rendering does not dominate the test."""
    scene = load_scene("drone-3wire")
    return dataclasses.replace(scene, camera=dataclasses.replace(
        scene.camera, width=640, height=480, focal_px=533.0))


def photos_expected(scene) -> int:
    from sim.trajectory import Trajectory
    from sim.world import build_world

    return len(Trajectory(build_world(scene), scene.seed).photo_times_s)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    scene = small_scene()
    out = tmp_path_factory.mktemp("fly")
    fly(scene, out, speed=2.0, unix_offset_s=0.15, progress=lambda s: None)
    return scene, out


@pytest.mark.slow
def test_priors_match_truth(flown) -> None:
    scene, out = flown
    log = FlightLog.open(out / "flight.mcap")
    truth = json.loads((out / "truth.json").read_text())
    assert len(log.photos) == photos_expected(scene) == len(truth["photos"])
    assert log.warnings == []
    for cap, t, e in zip(log.captures, truth["photos"], truth["exposures"]):
        # position: RTK noise only (2 cm / 3 cm sigma)
        assert np.all(np.abs(t["prior_position_error_m"]) < 5 * np.array(cap.position_sigma_m))
        # attitude: no noise injected, so interpolation and sync error only
        assert t["prior_rotation_error_deg"] < 0.2
        # the exposure on the autopilot's timeline, although SYSTEM_TIME is 150 ms off.
        # 5 ms: within 2 ms on a quiet machine, 2.02 ms once at load 14 (the camera's and
        # the link's threads scheduled late); 5 ms is 1.5 cm at this pass's 3 m/s, under the RTK
        # sigma, and 30x under the offset this checks is taken out
        assert abs(cap.extra["boot_ns"] - e["true_boot_ns"]) < 5_000_000
        assert cap.extra["sync"] == "timesync"
        assert cap.attitude_age_ms < 25 and cap.fix_age_ms < 110
        g = np.array(cap.gravity_camera)
        assert abs(np.linalg.norm(g) - 1) < 1e-9
    assert log.origin is not None


@pytest.mark.slow
def test_link_drop_loses_no_photo(tmp_path: Path) -> None:
    scene = small_scene()
    fly(scene, tmp_path, speed=2.0, faults=Faults(link_drops=[(8.0, 5.0)]),
        progress=lambda s: None)
    log = FlightLog.open(tmp_path / "flight.mcap")
    assert len(log.photos) == photos_expected(scene)
    assert len(log.captures) == len(log.photos)
    events = [e.data.message for e in log.events]
    assert any(m.startswith("link lost") for m in events), events
    assert "link regained" in events
    # photos in the silence carry a stale attitude, and say so
    ages = [c.attitude_age_ms for c in log.captures]
    assert max(ages) > 1000 and min(ages) < 25


@pytest.mark.slow
def test_sigkill_mid_flight_keeps_every_photo_taken(tmp_path: Path) -> None:
    scene_file = tmp_path / "small.json"
    scene_file.write_text(json.dumps(scene_to_dict(small_scene())))
    out = tmp_path / "killed"
    child = subprocess.Popen([sys.executable, "-m", "capture.cli", "sim", "fly", "--scene",
                              str(scene_file), "--out", str(out), "--speed", "2"],
                             stderr=subprocess.PIPE, text=True)
    reported = 0
    assert child.stderr is not None
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        line = child.stderr.readline()
        if "| photos " in line:  # the pilot's status line
            reported = int(line.split("| photos ")[1].split()[0])
            if reported >= 4:
                break
    assert reported >= 4
    time.sleep(1.2)
    child.send_signal(signal.SIGKILL)
    child.wait()
    result = run_cli("inspect", "--json", str(out / "flight.mcap"))
    assert result.returncode == 0, result.stderr
    s = json.loads(result.stdout)
    assert s["recovery"]["recovered"] is True
    assert s["photos"]["count"] >= reported
    assert s["photos"]["with_capture_record"] == s["photos"]["count"]


def test_dead_link_is_one_line(tmp_path: Path) -> None:
    port = free_port()
    result = run_cli("capture", "--connect", f"udpin:127.0.0.1:{port}", "--camera", "pattern",
                     "--out", str(tmp_path / "o"), "--link-timeout", "1.5")
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "no heartbeat" in lines[-1]


def test_config_unknown_key_is_an_error(tmp_path: Path) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text("[mount]\ntilt_deg = -20\ntlit = 3\n")
    result = run_cli("capture", "--connect", "udpin:127.0.0.1:9", "--camera", "pattern",
                     "--out", str(tmp_path / "o"), "--config", str(cfg))
    assert result.returncode == 2 and "unknown key(s) in [mount]: tlit" in result.stderr
    result = run_cli("capture", "--connect", "udpin:127.0.0.1:9", "--camera", "nope",
                     "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "no camera backend 'nope'" in result.stderr
    result = run_cli("capture", "--connect", "udpin:127.0.0.1:9", "--camera", "pattern",
                     "--trigger", "every:2", "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and "interval:2s" in result.stderr


@pytest.mark.slow
def test_distance_trigger(tmp_path: Path) -> None:
    from capture.recorder import Trigger

    scene = small_scene()
    fly(scene, tmp_path, speed=2.0, trigger=Trigger("distance", 10.0), progress=lambda s: None)
    log = FlightLog.open(tmp_path / "flight.mcap")
    pos = np.array([c.position_enu_m for c in log.captures])
    steps = np.linalg.norm(np.diff(pos[:, :2], axis=0), axis=1)
    assert len(pos) >= 5  # a 60 m pass
    assert np.all(np.abs(steps - 10.0) < 1.5), steps
