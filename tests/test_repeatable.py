"""The same flight log processed twice gives the same wires within 1 mm (issue 11, item 4).

The chain run twice in child processes (each its own SIFT, matching and mapping, and
another PYTHONHASHSEED, so neither set order nor COLMAP's time-seeded sampling nor
the order in which two SIFT threads finish can hide): every wire point of one run lies
within 1 mm of the same wire (same id) of the other."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from tests.conftest import run_cli, small_drone3, write_scene

REPEAT_TOLERANCE_M = 0.001  # the "within 1 mm"


def _densified(points: np.ndarray, step_m: float = 1e-4) -> np.ndarray:
    """A polyline as points ``step_m`` apart (so that a distance to it is to the line)."""
    out = [points[:1]]
    for a, b in pairwise(points):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / step_m)))
        out.append(a + (b - a) * np.linspace(0.0, 1.0, n + 1)[1:, None])
    return np.vstack(out)


def wire_distances_m(first: dict, second: dict) -> dict[int, float]:
    """Per wire id of ``first``: the largest distance of its points to the same id's
    polyline in ``second`` (inf where ``second`` has no such wire)."""
    other = {w["id"]: np.asarray(w["points_enu_m"], float) for w in second["wires"]}
    out = {}
    for w in first["wires"]:
        if w["id"] not in other:
            out[w["id"]] = float("inf")
            continue
        d, _ = cKDTree(_densified(other[w["id"]])).query(np.asarray(w["points_enu_m"], float))
        out[w["id"]] = float(d.max())
    return out


def test_distances_between_polylines() -> None:
    line = {"wires": [{"id": 0, "points_enu_m": [[0, 0, 10], [50, 0, 9], [100, 0, 10]]}]}
    moved = {"wires": [{"id": 0, "points_enu_m": [[0, 0.002, 10], [50, 0.002, 9],
                                                 [100, 0.002, 10]]}]}
    resampled = {"wires": [{"id": 0, "points_enu_m": [[0, 0, 10], [25, 0, 9.5], [50, 0, 9],
                                                     [75, 0, 9.5], [100, 0, 10]]}]}
    assert wire_distances_m(line, line)[0] == 0.0
    assert wire_distances_m(line, moved)[0] == pytest.approx(0.002, abs=1e-6)
    assert wire_distances_m(resampled, line)[0] < 1e-4  # the same line, other samples
    assert wire_distances_m(line, {"wires": []})[0] == float("inf")


# one run of the chain (segmentation, SfM, association, solver: what makes the wires) in a
# child process, its wires written at full precision: reconstruction.json rounds the
# points to 1 mm, too coarse to show a 1 mm difference
CHILD = """
import json, sys
from pathlib import Path
from process.reconstruct import reconstruct
rec = reconstruct(sys.argv[1], Path(sys.argv[2]), progress=lambda s: None)
Path(sys.argv[3]).write_text(json.dumps({"wires": [
    {"id": i, "points_enu_m": w.points_enu.tolist()} for i, w in enumerate(rec.wires)]}))
"""


@pytest.mark.slow
def test_the_same_log_twice_gives_the_same_wires(tmp_path: Path) -> None:
    scene = write_scene(small_drone3(), tmp_path / "scene.json")
    sim = run_cli("sim", "world", "--scene", str(scene), "--out", str(tmp_path / "sim"),
                  timeout=600)
    assert sim.returncode == 0, sim.stderr
    runs = []
    for hash_seed in ("1", "2"):
        out = tmp_path / f"wires{hash_seed}.json"
        env = dict(os.environ, PYTHONHASHSEED=hash_seed)
        done = subprocess.run([sys.executable, "-c", CHILD, str(tmp_path / "sim" / "flight.mcap"),
                               str(tmp_path / f"work{hash_seed}"), str(out)],
                              capture_output=True, text=True, timeout=1800, env=env,
                              check=False)
        assert done.returncode == 0, done.stderr[-2000:]
        runs.append(json.loads(out.read_text()))
    first, second = runs
    assert first["wires"], "no wire: nothing to compare"
    assert len(first["wires"]) == len(second["wires"])
    for apart in (wire_distances_m(first, second), wire_distances_m(second, first)):
        assert max(apart.values()) <= REPEAT_TOLERANCE_M, apart
