"""Shared test helpers: a flight log with every topic, written by our writer; drone-3wire
simulated and processed once for the slow end-to-end tests."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from contextlib import redirect_stderr, redirect_stdout
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from capture.flightlog import Calibration, CameraMount, CaptureRecord, FlightLogWriter, Origin

T0_NS = 1_765_555_200_000_000_000
CAL = Calibration(320, 240, (300.0, 0.0, 160.0, 0.0, 301.0, 120.5, 0.0, 0.0, 1.0),
                  (-0.1, 0.01, 0.001, -0.002, 0.0))
ORIGIN = Origin(43.7201, 10.4011, 12.0)
MOUNT = CameraMount((0.5, 0.5, 0.5, 0.5), (0.1, 0.0, 0.05))


def jpeg(seed: int, shape: tuple[int, int] = (240, 320)) -> bytes:
    rng = np.random.default_rng(seed)
    img = rng.integers(0, 255, (*shape, 3), dtype=np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


def capture_record(seq: int, stamp_ns: int) -> CaptureRecord:
    return CaptureRecord(
        seq=seq, stamp_ns=stamp_ns, position_enu_m=(1.0 * seq, -4.02, 31.7),
        q_enu_camera_xyzw=(0.5, -0.5, 0.5, -0.5), position_sigma_m=(1.5, 1.5, 3.0),
        attitude_sigma_deg=1.0, gravity_camera=(0.0, 0.9998, 0.0175), lat_deg=43.7201,
        lon_deg=10.4011, alt_m=45.2, attitude_age_ms=3.1, fix_age_ms=120.0,
        extra={"exposure_s": 0.002})


class SimClock:
    def __init__(self, t_ns: int = T0_NS) -> None:
        self.t_ns = t_ns

    def __call__(self) -> int:
        return self.t_ns


def write_full_log(path: Path, photos: int = 3, gap_at: int | None = None) -> None:
    """A log with every topic of the contract; telemetry at 10 Hz, a photo every second.

    ``gap_at``: the telemetry stops for 3 s after that photo (a link drop).
    """
    clock = SimClock()
    with FlightLogWriter(path, vehicle="test vehicle sysid 1", camera="test cam",
                         origin=ORIGIN, camera_mount=MOUNT, clock=clock) as w:
        w.write_calibration(CAL, T0_NS)
        for i in range(photos):
            base = T0_NS + i * 1_000_000_000 + (3_000_000_000 if gap_at is not None
                                                 and i > gap_at else 0)
            for k in range(10):
                clock.t_ns = base + k * 100_000_000
                w.write_mavlink("ATTITUDE", {"time_boot_ms": clock.t_ns // 1_000_000 % 10**9,
                                             "roll": 0.01 * k, "pitch": -0.02, "yaw": 1.5},
                                sysid=1, compid=1)
                w.write_vehicle_pose(clock.t_ns, (1.0, 2.0, 30.0), (0.0, 0.0, 0.0, 1.0))
            clock.t_ns = base + 50_000_000
            w.write_fix(clock.t_ns, 43.7201, 10.4011, 45.2, [2.25, 0, 0, 0, 2.25, 0, 0, 0, 9.0])
            stamp = base + 500_000_000
            clock.t_ns = stamp + 20_000_000
            w.write_photo(jpeg(i), capture_record(i, stamp), seq=i, stamp_ns=stamp)
        w.write_event("warning", "disk below 1 GB")


@pytest.fixture
def full_log(tmp_path: Path) -> Path:
    path = tmp_path / "flight.mcap"
    write_full_log(path)
    return path


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """Run the real `wirescan` entry point in a child process."""
    return subprocess.run([sys.executable, "-m", "capture.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


SHARED = Path(__file__).resolve().parents[2] / "shared"


def shared_data(relative: str) -> Path:
    """A path in ../shared/data. Missing: a skip on a developer's machine, a failure in CI."""
    path = SHARED / "data" / relative
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"{path} is missing: CI must have ../shared beside the checkout")
        pytest.skip(f"needs {path}")
    return path


# `python3 dev.py test` runs the suite in two parts. First everything but the real-time
# tests on pytest-xdist workers (--dist loadgroup): each test file on one worker, so that
# its module fixtures (a simulated flight, a processed run) are built once, not once per
# worker; the tests that share the drone-3wire run (below) all on one worker, for the
# same reason across files. Then the real-time tests (marked `realtime` here: MAVLink
# over UDP at flight speed, capture killed at moments, time sync within milliseconds)
# in one process: beside a worker's SfM a clock jump was measured 13 ms off (two runs on
# 2 workers). (The STATUSTEXT chunks once blamed on it too were a race on the text id in
# capture/link.py, mended in session 10: tests/test_link_statustext.py.)
SHARED_RUN_GROUP = "drone3"
REALTIME_FILES = ("test_capture", "test_camera_protocol.py", "test_mavproxy.py",
                  "test_sim_autopilot.py", "test_sim_replay_camera.py",
                  "test_flightlog_recovery.py", "test_base_install.py")


def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        path = item.nodeid.split("::")[0]
        if Path(path).name.startswith(REALTIME_FILES):
            item.add_marker(pytest.mark.realtime)
        shared = {"drone3_sim", "drone3_processed"} & set(getattr(item, "fixturenames", ()))
        item.add_marker(pytest.mark.xdist_group(SHARED_RUN_GROUP if shared else path))


@pytest.fixture
def tmpfs(tmp_path: Path):
    """A factory of small real file systems (tmpfs) to fill up: ``tmpfs("1m")``."""
    mounts: list[Path] = []

    def make(size: str) -> Path:
        mnt = tmp_path / f"tmpfs{len(mounts)}"
        mnt.mkdir()
        if os.geteuid() != 0:
            pytest.skip("mounting a tmpfs needs root (CI runs as root)")
        done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mnt)],
                              capture_output=True)
        if done.returncode != 0:
            pytest.skip(f"cannot mount tmpfs here: {done.stderr.decode().strip()}")
        mounts.append(mnt)
        return mnt

    yield make
    for mnt in mounts:
        subprocess.run(["umount", str(mnt)], check=False)


# ------------------------------------------------------- drone-3wire, simulated and processed once
# The slow end-to-end tests that check the same run share it (the demo, the outputs, the
# contract, the accuracy, the import round trip): each simulated and processed the scene
# anew before, 3-7 min apiece on 2 busy cores. Tests read these folders; a test that
# writes must do so into its own tmp_path (copy first).
DRONE3_SCENE = "drone-3wire"
SHARED_RUN_TIMEOUT_S = 1800  # whichever test comes first also waits for the shared run


def small_drone3(max_megapixels: float = 1.1, photos: int = 7):
    """drone-3wire with its photos scaled down to ``max_megapixels`` (same field of view,
    the wires as many pixels wide: sim.scene.cap_megapixels) and the pass cut to ``photos``
    photos at the same spacing: the same detection problem for a few times less work, for
    the tests that check a command's own behaviour rather than the full scene's accuracy."""
    from dataclasses import replace

    from sim.scene import cap_megapixels, load_scene

    scene = cap_megapixels(load_scene(DRONE3_SCENE), max_megapixels, keep_wire_px=True)
    sv = scene.survey
    return replace(scene, name=f"{DRONE3_SCENE}-small", survey=replace(
        sv, along_end_m=sv.along_start_m + (photos - 1) * sv.photo_spacing_m + 1.0))


def write_scene(scene, path: Path) -> Path:
    """``scene`` as a scene file (JSON) any `--scene` option reads."""
    from sim.scene import scene_to_dict

    path.write_text(json.dumps(scene_to_dict(scene)))
    return path


@pytest.fixture(scope="session")
def drone3_sim(tmp_path_factory) -> Path:
    """drone-3wire simulated once by `wirescan sim world` (a child process, the real entry
    point): ``flight.mcap`` and ``truth.json`` in the returned folder."""
    out = tmp_path_factory.mktemp("drone3-sim")
    result = run_cli("sim", "world", "--scene", DRONE3_SCENE, "--out", str(out), timeout=600)
    assert result.returncode == 0, result.stderr
    assert "flight log:" in result.stdout
    return out


@dataclass(frozen=True)
class ProcessedRun:
    log: Path  # the simulated flight.mcap
    truth: dict  # its truth.json
    out: Path  # `wirescan process -o` folder
    rc: int
    stdout: str
    stderr: str
    rec: Any  # the process.reconstruct.Reconstruction the command wrote out

    @property
    def data(self) -> dict:
        return json.loads((self.out / "reconstruction.json").read_text())


@pytest.fixture(scope="session")
def drone3_processed(drone3_sim: Path, tmp_path_factory) -> ProcessedRun:
    """`wirescan process FLIGHT -o OUT --clearance-min 8 --mcap OUT/result.mcap` on
    drone3_sim, once: every output (reconstruction.json, GeoJSON, LAS, KML, colmap/, the
    report, the result MCAP, clearance with the dense surface). Run in this process through
    the CLI's own ``main`` (argument parsing, the command's code, its exit code and
    printout) so that the Reconstruction it computed can be kept for the tests of the
    solvers: ``process_cmd.reconstruct`` is wrapped to remember its result, unchanged."""
    from process import process_cmd
    from capture.cli import main

    log = drone3_sim / "flight.mcap"
    out = tmp_path_factory.mktemp("drone3-process") / "out"
    real, kept = process_cmd.reconstruct, []

    def keep(*args, **kwargs):
        rec = real(*args, **kwargs)
        kept.append(rec)
        return rec

    stdout, stderr = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as mp, redirect_stdout(stdout), redirect_stderr(stderr):
        mp.setattr(process_cmd, "reconstruct", keep)
        rc = main(["process", str(log), "-o", str(out), "--clearance-min", "8",
                   "--mcap", str(out / "result.mcap")])
    run = ProcessedRun(log, json.loads((drone3_sim / "truth.json").read_text()), out, rc,
                       stdout.getvalue(), stderr.getvalue(), kept[0] if kept else None)
    assert rc == 0 and len(kept) == 1, run.stderr[-3000:]
    return run
