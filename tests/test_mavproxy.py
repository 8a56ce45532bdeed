"""MAVProxy, a real ground station from the registry, triggers capture with DO_DIGICAM_CONTROL.

MAVProxy pulls the non-headless OpenCV, so it lives in its own virtual
environment (``.venv-mavproxy/``, made on first use).
"""

from __future__ import annotations

import os
import subprocess
import time
import venv
from pathlib import Path

import pytest
from test_camera_protocol import Rig

from capture.flightlog import FlightLog

ROOT = Path(__file__).resolve().parents[1]
MAVPROXY_VENV = ROOT / ".venv-mavproxy"


@pytest.fixture(scope="session")
def mavproxy() -> Path:
    exe = MAVPROXY_VENV / "bin" / "mavproxy.py"
    if not exe.exists():
        venv.EnvBuilder(with_pip=True).create(MAVPROXY_VENV)
        pip = [str(MAVPROXY_VENV / "bin" / "python"), "-m", "pip", "install", "--quiet"]
        subprocess.run(pip + ["MAVProxy>=1.8,<2"], check=True, timeout=900)
    return exe


@pytest.mark.slow
def test_mavproxy_digicam_control_takes_a_photo(tmp_path: Path, mavproxy: Path) -> None:
    with Rig(tmp_path, seconds=25.0) as rig:
        env = {**os.environ, "PYTHONUNBUFFERED": "1", "MAVLINK20": "1"}
        proc = subprocess.Popen(
            [str(mavproxy), f"--master=udpout:127.0.0.1:{rig.port}",
             "--source-system=255", "--streamrate=-1", "--nowait"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, env=env, cwd=tmp_path)
        try:
            time.sleep(4.0)  # let it hear the camera's heartbeat
            assert proc.stdin is not None
            for _ in range(2):
                proc.stdin.write("long DO_DIGICAM_CONTROL 0 0 0 0 1 0 0\n")
                proc.stdin.flush()
                time.sleep(2.0)
            end = time.monotonic() + 10
            while time.monotonic() < end and rig.session.stats.photos < 2:
                time.sleep(0.2)
        finally:
            proc.terminate()
            out = proc.communicate(timeout=20)[0]
        assert rig.session.stats.photos >= 2, out[-2000:]
    assert len(FlightLog.open(tmp_path / "flight.mcap").photos) >= 2

