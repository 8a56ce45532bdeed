"""One output-folder check for every command: the same one-line refusal whichever you typed."""

from __future__ import annotations

import subprocess
import sys

import pytest

from capture.errors import WirescanError
from capture.out_dir import output_folder
from sim.scene import SceneError


def test_made_with_parents_and_returned(tmp_path):
    out = output_folder(tmp_path / "a" / "b")
    assert out.is_dir() and out == tmp_path / "a" / "b"
    assert output_folder(out) == out  # an existing folder is fine


@pytest.mark.parametrize("case, expect", [
    ("", "empty path"),
    ("file", "exists and is not a folder"),
    ("file/sub", "cannot create the folder"),
])
def test_refused_in_words(tmp_path, case, expect):
    (tmp_path / "file").write_text("x")
    text = str(tmp_path / case) if case else ""
    with pytest.raises(WirescanError, match=expect):
        output_folder(text)


def test_callers_error_class_and_option_name(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(SceneError, match=r"^-o .*file: exists and is not a folder$"):
        output_folder(tmp_path / "file", option="-o", error=SceneError)


@pytest.mark.parametrize("argv", [
    ["process", "FLIGHT", "-o", "{file}"],
    ["segment", "FLIGHT", "-o", "{file}"],
    ["sim", "world", "--scene", "drone-3wire", "--out", "{file}"],
])
def test_each_command_says_it_in_one_line(tmp_path, argv):
    target = tmp_path / "file"
    target.write_text("x")
    flight = tmp_path / "flight.mcap"
    flight.write_bytes(b"")
    args = [a.replace("{file}", str(target)).replace("FLIGHT", str(flight)) for a in argv]
    r = subprocess.run([sys.executable, "-m", "capture.cli", *args],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "exists and is not a folder" in lines[0], r.stderr
    assert "Traceback" not in r.stderr
