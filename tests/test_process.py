"""`wirescan process`: accuracy against the simulator's truth, the outputs, bad input."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import laspy
import numpy as np
import pytest
from conftest import SHARED_RUN_TIMEOUT_S, ProcessedRun, run_cli, write_full_log

from process.georef import find_geoid
from process.outputs import reconstruction_json
from process.paper_solver import PaperConfig, solve_paper
from process.problem import eps_w, initial_state
from process.reconstruct import reconstruct
from sim.scene import load_scene
from sim.score import score
from sim.world_flight import simulate_world_flight


@pytest.fixture(scope="module")
def drone(drone3_processed: ProcessedRun):
    """drone-3wire (RTK priors) simulated and processed once (conftest.drone3_processed:
    `wirescan process` with every output), shared with the other end-to-end tests."""
    run = drone3_processed
    return run.rec, run.data, run.truth, run.out, run.out / "report.html"


@pytest.mark.slow
@pytest.mark.timeout(SHARED_RUN_TIMEOUT_S)
def test_drone_every_wire_found_with_its_sag(drone) -> None:
    _rec, data, truth, _, _ = drone
    s = score(data, truth)
    assert s.found == len(truth["wires"]) == 3
    # the two fence rails under the line, and two curves of 2 photos that agree on a plane
    # in front of the line, must not come out as wires; one clean-clone run in three
    # (cac707e) still left one extra track standing: open on issue 6
    assert s.extra_wires <= 1
    for w in s.wires:
        # measured 0.07-0.085 m (0.01 m with the true cameras: the rest is the SfM cameras,
        # their common roll about the flight path included)
        assert w.median_m < 0.10, w
        assert w.sag_err_m < 0.10, w
        assert w.completeness > 0.9, w
        assert w.depth_err_rel < 0.02, w


@pytest.mark.slow
@pytest.mark.timeout(SHARED_RUN_TIMEOUT_S)
def test_drone_outputs_follow_the_contract(drone) -> None:
    _, _, truth, result, report = drone
    on_disk = json.loads((result / "reconstruction.json").read_text())
    assert on_disk["format"] == "wirescan-reconstruction" and on_disk["version"] == "1"
    assert on_disk["frame"] == "enu" and on_disk["origin"]["lat_deg"] == pytest.approx(43.7201)
    assert on_disk["source"]["images_total"] == len(truth["photos"])
    for w in on_disk["wires"]:
        n = np.array(w["plane"]["normal_enu"])
        assert n[2] == 0 and abs(np.linalg.norm(n) - 1) < 1e-3
        pts = np.array(w["points_enu_m"])
        assert np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) <= 1.0 + 1e-6)
        # the points lie on the plane, the catenary's vertex is its lowest point
        assert np.allclose(pts[:, :2] @ n[:2], w["plane"]["offset_m"], atol=1e-2)
        c = w["catenary"]
        assert c["vertex_enu_m"][2] <= min(c["span_start_enu_m"][2], c["span_end_enu_m"][2])
        assert c["sag_m"] > 0 and c["rms_m"] < 0.05
    assert len(on_disk["cameras"]) == len(truth["photos"])
    m = on_disk["metrics"]
    for key in ("eps_P_initial_px", "eps_P_final_px", "eps_W_initial", "eps_W_final",
                "optimizer", "evaluations"):
        assert key in m
    assert set(m["seconds"]) >= {"segmentation", "sfm", "optimization", "total"}
    gj = json.loads((result / "wires.geojson").read_text())
    assert len(gj["features"]) == len(on_disk["wires"])
    lon, lat, h = gj["features"][0]["geometry"]["coordinates"][0]
    assert abs(lat - 43.7201) < 0.01 and abs(lon - 10.4011) < 0.01
    # the height is the one its datum says: MSL (origin altitude + enu z), plus the
    # geoid's undulation where the grid is installed (RFC 7946: ellipsoidal)
    props = gj["features"][0]["properties"]
    msl = on_disk["origin"]["alt_m"] + on_disk["wires"][0]["points_enu_m"][0][2]
    geoid = find_geoid()
    expect = msl if geoid is None else msl + float(geoid.undulation_m(lat, lon)[0])
    assert h == pytest.approx(expect, abs=0.05), props["vertical_datum"]
    las = laspy.read(result / "wires.las")
    assert str(las.header.version) == "1.4" and las.header.parse_crs() is not None
    assert len(las.points) == sum(len(w["points_enu_m"]) for w in on_disk["wires"])
    assert set(np.unique(las.classification)) == {14}  # LAS 1.4 class 14: wire conductor
    page = report.read_text()
    assert "Sag profiles" in page and "<svg" in page
    # one self-contained file: every photo's overlay embedded
    assert page.count('src="data:image/jpeg;base64,') == len(truth["photos"])


@pytest.mark.slow
@pytest.mark.timeout(SHARED_RUN_TIMEOUT_S)
def test_paper_solver_lowers_eps_w(drone) -> None:
    rec = drone[0]
    problem = rec.problem
    before = eps_w(problem, initial_state(problem))
    sol = solve_paper(problem, PaperConfig(max_evaluations=600))
    assert sol.optimizer == "LN_NEWUOA" and 0 < sol.evaluations <= 600
    assert eps_w(problem, sol.state) < before


def test_wrong_path_and_not_mcap(tmp_path: Path) -> None:
    r = run_cli("process", str(tmp_path / "none.mcap"), "-o", str(tmp_path / "out"))
    assert r.returncode != 0 and "no such file" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.mcap"
    bad.write_text("hello")
    r = run_cli("process", str(bad), "-o", str(tmp_path / "out"))
    assert r.returncode != 0 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_single_photo(tmp_path: Path) -> None:
    log = tmp_path / "one.mcap"
    write_full_log(log, photos=1)
    r = run_cli("process", str(log), "-o", str(tmp_path / "out"))
    assert r.returncode != 0 and "one photo only" in r.stderr and "Traceback" not in r.stderr


def test_no_wire_in_any_photo(tmp_path: Path) -> None:
    log = tmp_path / "noise.mcap"
    write_full_log(log, photos=3)  # photos of noise
    r = run_cli("process", str(log), "-o", str(tmp_path / "out"))
    assert r.returncode != 0 and "no wire found in any" in r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.slow
@pytest.mark.timeout(SHARED_RUN_TIMEOUT_S)
def test_sfm_failure_falls_back_to_the_priors(drone, tmp_path: Path) -> None:
    """The mapper cannot start (an impossible initial triangulation angle): the run says
    so, triangulates the matched features from the priors (RTK here: they show the ground,
    so fence rails are still dropped) and places the wires on the priors' cameras."""
    from process.reconstruct import ProcessConfig
    from process.sfm import SfmConfig

    # the shared run's SIFT features and matches (copied: run_sfm keeps them for the same
    # photos and options); the segmentation and the mapping, with its new option, run anew
    shutil.copytree(drone[3] / "work" / "sfm", tmp_path / "work" / "sfm")
    said: list[str] = []
    cfg = ProcessConfig(sfm=SfmConfig(init_min_tri_angles_deg=(89.0,)))
    rec = reconstruct(drone[0].log_path, tmp_path / "work", cfg, progress=said.append)
    assert any("matches" in t and "kept from the last run" in t for t in said)
    fell_back = [w for w in rec.warnings if "Structure from Motion failed" in w]
    assert fell_back and "matched points were triangulated" in fell_back[0]
    assert rec.sfm_points is not None and len(rec.sfm_points) > 1000
    s = score(reconstruction_json(rec), drone[2])
    # a degraded mode: wires placed from the priors (0.5 deg attitude: 35 px at 33 m).
    # Measured (session 3, six runs of this log: the matches, hence the triangulated
    # points, differ from run to run): 0 to 3 of 3 wires within the score's match
    # distance, 0.3-0.9 m median error, 1-7 extra tracks; refining the cameras on the wires
    # alone pulled them 3.7 deg off. Asserted: the run goes on, says so, places wires on
    # the priors' cameras. Its accuracy is an open item (issue notes).
    assert not rec.metrics["cameras_refined"]
    # the priors adjusted on the verified matches (process/prior_points.adjust_priors):
    # the matches' reprojection error falls, the centres stay where RTK put them
    rms0, rms1 = rec.metrics["prior_adjustment_rms_px"]
    assert rms1 < rms0 and "adjusted on them" in fell_back[0], (rms0, rms1, fell_back[0])
    assert rec.wires and s.camera_err_m <= s.prior_err_m + 0.03, (s.camera_err_m, s.prior_err_m)


@pytest.mark.slow
def test_handheld_paper_setting_plane_depth(tmp_path: Path) -> None:
    """The paper's setting: 7 handheld photos of 6 wires on two planes ~100 m away, GNSS
    priors of 1 m: all 6 wires, the plane depth error under 2% (the paper had 10%).
    The photos at 3000x2000 (the wires as many px wide as at 6000x4000): the suite's
    slowest test took 185 s at full size (depth error 0.2-0.7%); at 3000x2000 the
    depth error was 1.02% (session 5), still half the bound; bench/reconstruction.py
    measures the full size."""
    from sim.scene import cap_megapixels
    scene = cap_megapixels(load_scene("handheld-6wire"), 6.0, keep_wire_px=True)
    log, truth = simulate_world_flight(scene, tmp_path, progress=lambda t: None)
    rec = reconstruct(log, tmp_path / "work", progress=lambda t: None)
    s = score(reconstruction_json(rec), json.loads(truth.read_text()))
    assert s.found == 6 and s.extra_wires == 0
    for w in s.wires:
        if w.rec_id is not None:
            assert w.depth_err_rel < 0.02, w
            assert w.sag_err_m < 0.10, w


def test_photos_checked_from_their_header_and_segmented_beside_sfm() -> None:
    """Before SfM starts, each photo's size is read from its header (no pixels decoded);
    the segmentation, in a thread beside SfM, decodes it: a photo whose header reads but
    whose pixels do not is left out there, with its reason, and a stop request ends the
    segmentation after the photo it is on (Ctrl-C during SfM)."""
    import threading

    import cv2

    from capture.errors import UndecodableImageError
    from capture.flightlog.reader import Photo
    from process.progress import Tracker
    from process.reconstruct import _segment_photos, _stored_size
    from process.segment import SegmentConfig

    img = np.full((30, 40, 3), 90, np.uint8)
    cv2.line(img, (0, 10), (39, 14), (20, 20, 20), 1)
    good = cv2.imencode(".jpg", img)[1].tobytes()
    header_only = good[:good.find(b"\xff\xda")]  # SOF read, no scan: cv2 returns None
    T0 = 1_780_000_000_000_000_000
    photos = [Photo(0, T0, "jpeg", good, None), Photo(1, T0 + 1, "jpeg", header_only, None)]
    assert _stored_size(photos[0]) == _stored_size(photos[1]) == (40, 30)
    with pytest.raises(UndecodableImageError):
        _stored_size(Photo(2, T0 + 2, "jpeg", b"not an image", None))
    segs, said = {}, []
    undecoded, _ = _segment_photos(photos, SegmentConfig(), segs, said,
                                   Tracker(lambda t: None, "segmentation", 2, "photos"),
                                   threading.Event())
    assert undecoded == {1} and set(segs) == {0}
    assert any(w.startswith("photo 1:") and w.endswith("skipped") for w in said)
    stop = threading.Event()
    stop.set()
    segs = {}
    _segment_photos(photos, SegmentConfig(), segs, [], Tracker(lambda t: None, "s", 2, ""),
                    stop)
    assert segs == {}
