"""The drone's install: the base package alone, in a fresh environment, runs
every command the companion computer needs (issue #10: `pip install wirescan`
crashed on `wirescan --help` because the CLI imported `process`, hence scipy).

It builds a fresh virtual environment, installs this checkout without extras
(a real wheel build, not editable) and runs the commands from a folder outside
the tree, so nothing of the checkout or the test environment leaks in.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PEER = Path(__file__).resolve().parent / "base_install" / "mavlink_peer.py"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def base_env(tmp_path_factory: pytest.TempPathFactory) -> Path:
    env_dir = tmp_path_factory.mktemp("base-venv")
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    result = subprocess.run([str(py), "-m", "pip", "install", "--quiet", str(ROOT)],
                            capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stderr[-2000:]
    return env_dir


def run(env_dir: Path, *args: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    env["PATH"] = f"{env_dir / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    return subprocess.run(list(args), capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=timeout, stdin=subprocess.DEVNULL)


@pytest.mark.slow
def test_base_install_runs_the_drone_commands(base_env: Path, tmp_path: Path) -> None:
    py = str(base_env / "bin" / "python")
    # it really is the base install: none of the office's packages are there
    probe = run(base_env, py, "-c", "import importlib.util as u; "
                "print([m for m in ('scipy', 'pycolmap', 'nlopt') if u.find_spec(m)])",
                cwd=tmp_path)
    assert probe.stdout.strip() == "[]", probe.stdout + probe.stderr

    helped = run(base_env, "wirescan", "--help", cwd=tmp_path)
    assert helped.returncode == 0, helped.stderr
    assert "capture" in helped.stdout and "inspect" in helped.stdout
    assert "not installed here: pip install 'wirescan[process]'" in helped.stdout

    assert run(base_env, "wirescan", "capture", "--help", cwd=tmp_path).returncode == 0

    office = run(base_env, "wirescan", "process", "x.mcap", "-o", "out", cwd=tmp_path)
    assert office.returncode == 2
    assert office.stderr.strip().count("\n") == 0, office.stderr
    assert "wirescan[process]" in office.stderr and "Traceback" not in office.stderr

    # a short capture against a MAVLink peer that needs no `sim`
    port = free_udp_port()
    peer = subprocess.Popen([py, str(PEER), str(port), "30"], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        cap = run(base_env, "wirescan", "capture", "--connect", f"udpout:127.0.0.1:{port}",
                  "--camera", "pattern", "--trigger", "interval:0.5s", "--out",
                  str(tmp_path / "flight"), "--duration", "4", "--link-timeout", "15",
                  cwd=tmp_path, timeout=60)
    finally:
        peer.kill()
        peer.wait()
    assert cap.returncode == 0, cap.stderr[-2000:]
    log = tmp_path / "flight" / "flight.mcap"
    assert log.is_file()

    inspected = run(base_env, "wirescan", "inspect", str(log), "--json", cwd=tmp_path)
    assert inspected.returncode == 0, inspected.stderr
    summary = json.loads(inspected.stdout)
    assert summary["photos"]["count"] >= 4, summary["photos"]
