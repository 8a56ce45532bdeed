"""A recording survives a killed process: everything written a second before is there."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import run_cli, write_full_log

from capture.flightlog import FlightLog, contract

HERE = Path(__file__).parent


def record_then_signal(path: Path, sig: int, seconds: float = 3.0) -> tuple[dict[int, float], float]:
    """Run the recording child, send ``sig`` after ``seconds``; return photo return times."""
    env = {**os.environ, "PYTHONPATH": str(HERE) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    child = subprocess.Popen([sys.executable, str(HERE / "recording_child.py"), str(path)],
                             stdout=subprocess.PIPE, text=True, env=env)
    assert child.stdout is not None
    assert child.stdout.readline().strip() == "ready"
    returned: dict[int, float] = {}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        line = child.stdout.readline().split()
        if line and line[0] == "photo":
            returned[int(line[1])] = float(line[2])
    child.send_signal(sig)
    killed_at = time.monotonic()
    for line in child.stdout:  # drain what it printed before it died
        parts = line.split()
        if parts and parts[0] == "photo":
            returned[int(parts[1])] = float(parts[2])
    child.wait(timeout=30)
    return returned, killed_at


def test_sigkill_keeps_every_photo_older_than_a_second(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    returned, killed_at = record_then_signal(path, signal.SIGKILL)
    assert len(returned) >= 20
    log = FlightLog.open(path)
    assert log.recovery is not None, "a killed writer leaves no footer"
    kept = {p.seq: p for p in log.iter_photos()}
    must = [seq for seq, t in returned.items() if t < killed_at - 1.0]
    assert len(must) >= 15
    missing = [seq for seq in must if seq not in kept]
    assert missing == []
    for seq in must:
        assert kept[seq].capture is not None and kept[seq].capture.seq == seq
        kept[seq].decode()
    assert log.topics["/mavlink/ATTITUDE"].count > 50
    assert any("file was cut" in w for w in log.warnings)
    assert log.recovery.approx_lost_s is not None and log.recovery.approx_lost_s < 2.0


def test_inspect_reports_a_killed_recording(tmp_path: Path) -> None:
    path = tmp_path / "killed.mcap"
    returned, _ = record_then_signal(path, signal.SIGKILL, seconds=2.0)
    result = run_cli("inspect", str(path))
    assert result.returncode == 0, result.stderr
    assert "CUT AND RECOVERED" in result.stdout
    kept = len(FlightLog.open(path).photos)
    assert kept >= len(returned) - 2
    assert f"Photos: {kept} " in result.stdout
    js = run_cli("inspect", "--json", str(path))
    import json

    summary = json.loads(js.stdout)
    assert summary["recovery"]["recovered"] is True
    assert summary["photos"]["count"] == kept
    assert summary["photos"]["decoded_ok"] == kept


def test_sigterm_finishes_the_file(tmp_path: Path) -> None:
    path = tmp_path / "terminated.mcap"
    returned, _ = record_then_signal(path, signal.SIGTERM, seconds=1.5)
    log = FlightLog.open(path)
    assert log.recovery is None, "SIGTERM must leave a finished file with its footer"
    assert sorted(p.seq for p in log.photos) == sorted(returned)


@pytest.mark.parametrize("keep_fraction", [0.999, 0.9, 0.75, 0.5, 0.25, 0.1])
def test_any_cut_reads_back_a_prefix(tmp_path: Path, keep_fraction: float) -> None:
    """Cut a finished log anywhere: the reader keeps a prefix of the photos, never garbage."""
    whole = tmp_path / "whole.mcap"
    write_full_log(whole, photos=8)
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep_fraction)])
    try:
        log = FlightLog.open(cut)
    except Exception as exc:  # only "nothing left to process" is allowed, typed
        from capture.errors import MissingTopicError

        assert isinstance(exc, MissingTopicError), exc
        assert keep_fraction < 0.3
        return
    assert log.recovery is not None
    seqs = [p.seq for p in log.iter_photos()]
    assert seqs == list(range(len(seqs)))
    for p in log.iter_photos():
        p.decode()
    assert log.recovery.kept_bytes + log.recovery.lost_bytes == len(data[: int(len(data) * keep_fraction)])
    assert contract.TOPIC_CALIBRATION in log.topics
