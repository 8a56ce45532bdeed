"""The `wirescan` entry point and the one-way dependencies between the parts."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import pytest
from conftest import run_cli, small_drone3, write_scene

ROOT = Path(__file__).resolve().parents[1]


def imported_top_levels(package: str) -> set[str]:
    names: set[str] = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return names


def test_dependencies_point_one_way() -> None:
    assert not imported_top_levels("capture") & {"process", "sim", "scipy", "pycolmap",
                                                  "nlopt"}
    assert "sim" not in imported_top_levels("process")


def test_help_lists_the_subcommands() -> None:
    result = run_cli("--help")
    assert result.returncode == 0
    for command in ("inspect", "demo", "sim", "segment"):
        assert command in result.stdout


def test_usage_mistake_is_one_line() -> None:
    result = run_cli("inspect")
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    result = run_cli("no-such-command")
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_demo_runs_end_to_end(tmp_path: Path) -> None:
    """`wirescan demo` (simulate, inspect, process, score) on drone-3wire made small with the
    demo's own --scene option: what the demo itself does, its printout and files."""
    scene = write_scene(small_drone3(photos=7), tmp_path / "scene.json")
    result = run_cli("demo", "--out", str(tmp_path / "demo"), "--scene", str(scene),
                     timeout=600)
    assert result.returncode == 0, result.stderr
    last = result.stdout.splitlines()[-1]
    assert "result:" in last and "report.html" in last
    inspect = run_cli("inspect", str(tmp_path / "demo" / "flight.mcap"))
    assert inspect.returncode == 0 and "Warnings:" not in inspect.stdout
    out = tmp_path / "demo" / "result"
    truth = json.loads((tmp_path / "demo" / "truth.json").read_text())
    assert len(truth["photos"]) == 7  # the scene given, not the built-in one
    assert truth["camera"]["width"] * truth["camera"]["height"] <= 1.1e6
    # the report is one self-contained file: every photo's overlay embedded in it
    html = (out / "report.html").read_text()
    assert html.count('<img src="data:image/jpeg;base64,') == len(truth["photos"])
    rec = json.loads((out / "reconstruction.json").read_text())
    assert len(rec["wires"]) >= 3
    assert "3/3 true wires found" in result.stderr
