"""The report: one self-contained HTML file that a real browser renders without errors,
also when copied alone; written by every run, also one that ends in an error."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from browser import needs_chromium, open_in_chromium
from conftest import run_cli, write_full_log
from synthetic_reconstruction import synthetic_reconstruction

from process.outputs import OutputOptions, assess, reconstruction_json
from process.reconstruct import ProcessConfig
from process.report import config_words, nice_ticks, write_report


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    rec = synthetic_reconstruction(tmp)
    opts = OutputOptions(clearance_min_m=5.0, dense_surface=False)
    a = assess(rec, opts)
    path = write_report(tmp / "out", rec, reconstruction_json(rec, opts, a), a, None, opts)
    return rec, path


def test_the_page_says_what_a_person_needs(report) -> None:
    _, path = report
    page = path.read_text()
    assert "<img" in page and 'src="data:image/jpeg;base64,' in page
    assert not re.search(r'src="(?!data:)', page)  # nothing linked from outside the file
    # the implausible wire, in words and apart
    assert "Implausible wires" in page and "476,874 m" in page
    # every warning once (the run's one came twice)
    assert page.count("photo 2: no wire found") == 1 and "(2 times)" in page
    # plots with axes and units
    for label in ("east (m, enu)", "north (m, enu)", "along the wire s (m)", "clearance (m)"):
        assert label in page
    # sag with its uncertainty, the clearance minimum, the datum
    assert "0.900 ± 0.00" in page and "SfM points" in page and "EGM96" in page
    # the configuration in words, not JSON
    assert '{"solver"' not in page and "a wire must be seen in at least 3 photos" in page


def test_config_words_cover_every_setting() -> None:
    html = config_words(ProcessConfig())
    assert "solver: fast" in html and "min confidence" in html and "{" not in html


def test_nice_ticks() -> None:
    assert nice_ticks(0.0, 10.0) == [0, 2, 4, 6, 8, 10]
    assert nice_ticks(-3.2, 41.0)[:2] == [0, 10]
    assert nice_ticks(12.31, 12.9) == pytest.approx([12.4, 12.6, 12.8])  # 0.59 m / 5: 0.2


@needs_chromium
def test_chromium_renders_it_also_copied_alone(report, tmp_path) -> None:
    _, path = report
    alone = tmp_path / "elsewhere" / "copy.html"
    alone.parent.mkdir()
    shutil.copy(path, alone)
    for p in (path, alone):
        r = open_in_chromium(p)
        assert r.console_errors == [] and r.page_errors == [] and r.failed_requests == []
        assert r.images == 3 and r.broken_images == []
        assert r.svgs >= 4
        assert "1 wire(s) reconstructed, 1 more found implausible" in r.text


@needs_chromium
def test_report_assets_folder(report, tmp_path) -> None:
    rec, _ = report
    opts = OutputOptions(report_assets=True, dense_surface=False)
    a = assess(rec, opts)
    path = write_report(tmp_path, rec, reconstruction_json(rec, opts, a), a, None, opts)
    assert sorted(p.name for p in (tmp_path / "report-assets").iterdir()) == [
        "photo_0000.jpg", "photo_0001.jpg", "photo_0002.jpg"]
    r = open_in_chromium(path)
    assert r.images == 3 and r.broken_images == [] and r.console_errors == []


def test_a_run_without_any_wire_ends_in_an_error_and_a_report(tmp_path) -> None:
    """Three photos of noise: no wire anywhere. Exit 2, one line, and the report says so."""
    log = tmp_path / "flight.mcap"
    write_full_log(log, photos=3)
    out = tmp_path / "out"
    res = run_cli("process", str(log), "-o", str(out), timeout=300)
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    page = (out / "report.html").read_text()
    assert "The run ended in an error" in page and "no wire found in any of the 3 photos" in page
    assert "wire segmentation</td><td>ran" in page
    assert "the run stopped here" in page
    assert page.count("<img") == 3  # the segmented photos are there
    assert "photo 0: no wire found" in page


def test_a_one_photo_log_still_gets_a_report(tmp_path) -> None:
    log = tmp_path / "flight.mcap"
    write_full_log(log, photos=1)
    out = tmp_path / "out"
    res = run_cli("process", str(log), "-o", str(out))
    assert res.returncode == 2
    page = (out / "report.html").read_text()
    assert "one photo only" in page and "Structure from Motion did not run" in page


@needs_chromium
def test_the_failure_report_renders(tmp_path) -> None:
    log = tmp_path / "flight.mcap"
    write_full_log(log, photos=3)
    res = run_cli("process", str(log), "-o", str(tmp_path / "out"), timeout=300)
    assert res.returncode == 2
    r = open_in_chromium(tmp_path / "out" / "report.html")
    assert r.console_errors == [] and r.page_errors == [] and r.broken_images == []
    assert "no wire found in any" in r.text


def test_a_wrong_crs_is_refused_before_the_run(tmp_path) -> None:
    log = tmp_path / "flight.mcap"
    write_full_log(log, photos=3)
    res = run_cli("process", str(log), "-o", str(tmp_path / "out"), "--crs", "EPSG:999999")
    assert res.returncode == 2 and "--crs EPSG:999999" in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


def test_a_failure_after_sfm_shows_its_summary(tmp_path) -> None:
    """What the lund photo folder ended in: 25 of 29 photos registered, no wire."""
    from types import SimpleNamespace

    from process.report import write_failure_report
    from process.run_record import RunRecord, sfm_summary

    sfm = SimpleNamespace(registered=list(range(25)), unregistered=[25, 26, 27],
                          points_enu=np.zeros((5321, 3)), mean_reprojection_px=0.84,
                          alignment=object())
    warnings = ["photo 28: 4000x3000 does not match the calibration (6000x4000); skipped"]
    summary = sfm_summary(sfm, list(range(29)), warnings)
    assert summary["total"] == 29 and summary["registered"] == 25
    assert summary["left_out"][28].startswith("4000x3000 does not match")
    assert "could not register" in summary["left_out"][26]
    rec = RunRecord("lund.mcap", seconds={"segmentation": 40.0, "sfm": 130.0},
                    warnings=warnings, sfm=summary, photos_total=29)
    err = RuntimeError("lund.mcap: no wire was seen in two photos; the photos do not overlap "
                       "on a wire")
    page = write_failure_report(tmp_path, rec, err).read_text()
    assert "25 of 29 photos registered, 5321 points, mean reprojection error 0.84 px" in page
    assert "photo 26: SfM could not register it" in page
    assert "no wire was seen in two photos" in page
    assert "which curve is which wire</td><td><b>the run stopped here" in page
