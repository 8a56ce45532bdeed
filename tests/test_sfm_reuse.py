"""SfM with real pycolmap on small photos: progress per photo and per pair, features
and matches kept for a second run on the same photos and options, redone otherwise."""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np

from capture.flightlog import Calibration
from process import sfm
from process.progress import Tracker, Update
from process.sfm import SfmConfig, SfmError, run_sfm

CAL = Calibration(480, 360, (400.0, 0, 239.5, 0, 400.0, 179.5, 0, 0, 1.0))


def _photos(n: int = 4) -> list[tuple[int, bytes]]:
    """Overlapping crops of one textured scene (blobs of every size)."""
    rng = np.random.default_rng(0)
    scene = np.zeros((400, 800), np.uint8)
    for _ in range(900):
        cv2.circle(scene, (int(rng.integers(0, 800)), int(rng.integers(0, 400))),
                   int(rng.integers(2, 14)), int(rng.integers(30, 255)), -1)
    scene = cv2.GaussianBlur(scene, (3, 3), 0)
    return [(i, cv2.imencode(".jpg", scene[20:380, 40 * i:40 * i + 480])[1].tobytes())
            for i in range(n)]


def _run(workdir: Path, cfg: SfmConfig) -> tuple[list[str], float]:
    seen: list[str] = []
    try:
        res = run_sfm(_photos(), CAL, {}, workdir, cfg, progress=seen.append)
        seconds = res.stats["extraction_s"]
    except SfmError:  # crops of a flat scene need not make a model: the stages ran
        seconds = float("nan")
    return seen, seconds


def test_progress_per_photo_and_pair_then_reuse(tmp_path: Path, monkeypatch) -> None:
    # every step reported, not only those 1 s apart: on an idle machine 2 small photos
    # take less than the bar's 1 s refresh interval, and the 2-of-4 line was (rightly) skipped
    monkeypatch.setattr(sfm, "Tracker", functools.partial(Tracker, min_interval_s=0.0))
    cfg = SfmConfig(max_num_features=2000)
    seen, _ = _run(tmp_path, cfg)
    counts = [(u.stage, u.done, u.total) for u in seen if isinstance(u, Update)]
    assert ("SfM features", 4, 4) in counts and ("SfM features", 2, 4) in counts
    assert ("SfM matching", 6, 6) in counts  # 4 photos, no priors: every pair
    assert not any("kept from the last run" in s for s in seen)

    again, _ = _run(tmp_path, cfg)
    assert any(s.startswith("SfM features of 4 photos: kept") for s in again)
    assert any(s.startswith("SfM matches of 6 pairs: kept") for s in again)
    assert not any(isinstance(u, Update) and u.stage == "SfM features" for u in again)

    fewer, _ = _run(tmp_path, SfmConfig(max_num_features=2000, matching="sequential",
                                        sequential_overlap=1))  # other pairs, same SIFT
    assert any(s.startswith("SfM features of 4 photos: kept") for s in fewer)
    assert ("SfM matching", 3, 3) in [(u.stage, u.done, u.total) for u in fewer
                                      if isinstance(u, Update)]
    import pycolmap

    with pycolmap.Database.open(str(tmp_path / "database.db")) as d:
        assert len(d.read_all_matches()[0]) == 3  # the other run's pairs are gone

    other, _ = _run(tmp_path, SfmConfig(max_num_features=1000))  # another SIFT option
    assert not any("kept from the last run" in s for s in other)
    assert ("SfM features", 4, 4) in [(u.stage, u.done, u.total) for u in other
                                      if isinstance(u, Update)]
