#!/usr/bin/env python3
"""Set up wirescan in its own virtual environment and run the demo or the tests.

    python3 dev.py demo      # install, run the built-in simulated flight, print the result path
    python3 dev.py test      # install, run the whole test suite (what CI runs)
    python3 dev.py test -q -m "not slow"   # extra arguments go to pytest

Needs nothing but Python 3.11+. The environment lives in ``.venv/`` and is
re-installed only when ``pyproject.toml`` changes.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
# One environment for both tasks: the demo's needs, pytest, and the companion extras
# (depthai, mavsdk) whose code paths the tests exercise.
EXTRAS = "process,test,companion"
TASKS = ("demo", "test")


def venv_python() -> Path:
    return VENV / ("Scripts/python.exe" if os.name == "nt" else "bin/python")


def ensure_env(extras: str) -> Path:
    if sys.version_info < (3, 11):
        sys.exit(f"wirescan needs Python 3.11 or newer; this is {sys.version.split()[0]}")
    py = venv_python()
    stamp = VENV / ".wirescan-installed"
    want = hashlib.sha256((ROOT / "pyproject.toml").read_bytes() + extras.encode()).hexdigest()
    if py.exists() and stamp.exists() and stamp.read_text().strip() == want:
        return py
    if not py.exists():
        print(f"creating virtual environment in {VENV} ...", flush=True)
        venv.EnvBuilder(with_pip=True).create(VENV)
    print(f"installing wirescan[{extras}] (first run takes a few minutes) ...", flush=True)
    run([str(py), "-m", "pip", "install", "--quiet", "--upgrade", "pip"])
    run([str(py), "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[{extras}]"])
    stamp.write_text(want + "\n")
    return py


def run(cmd: list[str]) -> None:
    result = subprocess.run(cmd)
    if result.returncode != 0:
        sys.exit(f"command failed ({result.returncode}): {' '.join(cmd)}")


def main(argv: list[str]) -> int:
    if not argv or argv[0] not in TASKS:
        print(__doc__)
        return 2
    task, rest = argv[0], argv[1:]
    py = ensure_env(EXTRAS)
    if task == "demo":
        return subprocess.call([str(py), "-m", "capture.cli", "demo", *rest], cwd=ROOT)
    codes = [subprocess.call([str(py), "-m", "pytest", *args], cwd=ROOT)
             for args in pytest_runs(rest)]
    if all(c == 5 for c in codes):
        print("dev.py: pytest collected no tests: that is a failure", file=sys.stderr)
        return 1
    return next((c for c in codes if c not in (0, 5)), 0)


def pytest_runs(rest: list[str]) -> list[list[str]]:
    """The whole suite in two runs: all but the real-time tests on pytest-xdist workers,
    one per core (tests/conftest.py keeps each file on one worker), then the real-time
    tests (MAVLink at flight speed, millisecond timing) alone in one process. A selection
    of the user's own (-n, -m, -k, paths) is one plain run."""
    # a path of tests (not the value of an option such as "--durations 0")
    own = any(a.startswith(("-n", "-m", "-k")) or (ROOT / a.split("::")[0]).exists()
              for a in rest if a)
    if own:
        return [rest]
    return [["-n", "auto", "--dist", "loadgroup", "-m", "not realtime", *rest],
            ["-m", "realtime", *rest]]


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
