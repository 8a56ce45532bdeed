"""`wirescan sim world`: a contract-true flight log whose priors carry the stated noise."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import SHARED_RUN_TIMEOUT_S, ProcessedRun, run_cli

from capture.flightlog import FlightLog
from capture.rotations import quat_to_matrix, rotation_angle_deg


@pytest.fixture(scope="module")
def drone3(drone3_sim: Path) -> Path:
    """`wirescan sim world --scene drone-3wire` (conftest.drone3_sim: the session's one
    simulation, shared with the processing tests)."""
    return drone3_sim


def test_inspect_reads_it_without_warnings(drone3: Path) -> None:
    result = run_cli("inspect", "--json", str(drone3 / "flight.mcap"))
    assert result.returncode == 0, result.stderr
    s = json.loads(result.stdout)
    assert s["warnings"] == []
    assert s["photos"]["count"] == s["photos"]["with_capture_record"] == 11
    rates = {t["topic"]: t["rate_hz"] for t in s["topics"]}
    assert abs(rates["/mavlink/ATTITUDE"] - 50) < 1 and abs(rates["/vehicle/pose"] - 10) < 0.5
    assert s["telemetry_gaps"] == []


def test_priors_carry_the_recorded_noise(drone3: Path) -> None:
    truth = json.loads((drone3 / "truth.json").read_text())
    log = FlightLog.open(drone3 / "flight.mcap")
    assert len(truth["photos"]) == len(log.captures)
    by_seq = {p["seq"]: p for p in truth["photos"]}
    for cap in log.captures:
        t = by_seq[cap.seq]
        assert cap.stamp_ns == t["stamp_ns"]
        err = np.subtract(cap.position_enu_m, t["position_enu_m"])
        assert np.allclose(err, t["prior_position_error_m"], atol=1e-4)
        assert np.all(np.abs(err) < 5 * np.array(cap.position_sigma_m))  # RTK: centimetres
        ang = rotation_angle_deg(quat_to_matrix(cap.q_enu_camera_xyzw),
                                 quat_to_matrix(t["q_enu_camera_xyzw"]))
        assert abs(ang - t["prior_rotation_error_deg"]) < 1e-3
        assert ang < 4 * cap.attitude_sigma_deg
        g = np.array(cap.gravity_camera)
        down = quat_to_matrix(cap.q_enu_camera_xyzw).T @ [0, 0, -1]
        assert np.allclose(g, down, atol=1e-6)
        assert t["visible_wire_ids"] == [0, 1, 2]
    assert truth["origin"]["lat_deg"] == log.origin.lat_deg


def test_truth_wires(drone3: Path) -> None:
    truth = json.loads((drone3 / "truth.json").read_text())
    assert len(truth["wires"]) == 3
    for w in truth["wires"]:
        pts = np.array(w["points_enu_m"])
        assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= 0.26
        assert math.isclose(w["catenary"]["sag_m"], 1.2, abs_tol=1e-3)
        assert w["plane_enu"]["normal_enu"][2] == 0.0


@pytest.mark.slow
@pytest.mark.timeout(SHARED_RUN_TIMEOUT_S)
def test_pycolmap_registers_every_photo(drone3: Path, drone3_processed: ProcessedRun,
                                        tmp_path: Path) -> None:
    """pycolmap (through process.sfm) registers every photo of drone-3wire, and the model,
    aligned to the priors' positions and gravity, puts each camera where truth has it.
    The SIFT features and matches are the shared `wirescan process` run's (copied: run_sfm
    keeps them for the same photos and options); the mapping and alignment run here."""
    import shutil

    from process.sfm import run_sfm

    shutil.copytree(drone3_processed.out / "work" / "sfm", tmp_path / "sfm")
    log = FlightLog.open(drone3 / "flight.mcap")
    truth = json.loads((drone3 / "truth.json").read_text())
    photos = [(p.seq, p.data) for p in log.iter_photos()]
    said: list[str] = []
    result = run_sfm(photos, log.calibration, {c.seq: c for c in log.captures},
                     tmp_path / "sfm", progress=said.append)
    assert any("features" in t and "kept from the last run" in t for t in said), said
    assert any("matches" in t and "kept from the last run" in t for t in said), said
    assert result.registered == [p["seq"] for p in truth["photos"]]
    assert result.unregistered == [] and result.warnings == []
    assert result.mean_reprojection_px < 1.0
    for p in truth["photos"]:
        pose = result.poses[p["seq"]]
        assert np.linalg.norm(pose.position_enu_m - p["position_enu_m"]) < 0.10
        assert rotation_angle_deg(pose.R_enu_camera, quat_to_matrix(p["q_enu_camera_xyzw"])) < 0.3
    assert len(result.points_enu) > 1000
