"""Ground control points: ODM's gcp_list.txt read through pyproj, triangulation, the fit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from capture.flightlog import CaptureRecord, Origin
from capture.geo import EnuFrame
from capture.rotations import axis_angle_matrix
from process.camera_model import CameraModel, Pose
from process.gcp import GcpError, GroundPoint, align_to_gcps, read_gcp_file, triangulate, umeyama
from process.sfm import image_name

GCPS = Path(__file__).resolve().parents[2] / "shared" / "data" / "gcp-examples"


def _need() -> None:
    if not GCPS.exists():
        pytest.skip("gcp-examples not present")


def test_odm_utm_file_through_pyproj():
    """ODM's 'WGS84 UTM 16N' line is EPSG:32616 (checked against pyproj's own transform of
    that EPSG code, and by hand: 609925.8 E is 110 km east of 87 W, about 85.61 W)."""
    from pyproj import Transformer
    _need()
    origin = Origin(44.70, -85.61, 170.0)
    pts = read_gcp_file(GCPS / "gcp_utm_north_valid.txt", origin)
    assert len(pts) == 1 and len(pts[0].observations) == 3  # unnamed: grouped by coordinates
    lat, lon, alt = EnuFrame(44.70, -85.61, 170.0).to_geodetic(pts[0].enu_m)
    lon_e, lat_e = Transformer.from_crs("EPSG:32616", "EPSG:4326", always_xy=True).transform(
        609925.8180680283, 4950688.771811823)
    assert (lat, lon) == pytest.approx((lat_e, lon_e), abs=1e-9)
    assert (lat, lon) == pytest.approx((44.701, -85.612), abs=2e-3)
    assert alt == pytest.approx(171.662982, abs=1e-3)  # z passes through a horizontal CRS
    named = read_gcp_file(GCPS / "gcp_extras.txt", origin)
    assert [p.name for p in named] == ["gcp1"] and not named[0].check
    # the other file's point is 1 m further in UTM easting: 1 m in enu, turned by the grid
    # convergence (sin(lat) x 1.39 deg from the zone's central meridian 87 W = 0.98 deg)
    d = pts[0].enu_m - named[0].enu_m
    assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-3)
    assert np.degrees(np.arctan2(d[1], d[0])) == pytest.approx(-0.98, abs=0.05)


def test_odm_latlon_files_and_southern_hemisphere():
    _need()
    pts = read_gcp_file(GCPS / "gcp_latlon_valid.txt", Origin(44.7011, -85.6130, 150.0))
    frame = EnuFrame(44.7011, -85.6130, 150.0)
    assert [frame.to_geodetic(p.enu_m)[:2] for p in pts] == [
        pytest.approx((44.701151842605441, -85.61322729531112), abs=1e-9),
        pytest.approx((44.701023803183617, -85.612848642726888), abs=1e-9)]
    south = read_gcp_file(GCPS / "gcp_latlon_south.txt", Origin(-5.2327, 105.035, 20.0))
    assert EnuFrame(-5.2327, 105.035, 20.0).to_geodetic(south[0].enu_m)[:2] == \
        pytest.approx((-5.23270, 105.03506), abs=1e-9)


def test_check_points_marked_by_name_or_column(tmp_path):
    f = tmp_path / "gcp_list.txt"
    f.write_text("EPSG:4326\n"
                 "10.0 45.0 100 10 20 a.jpg g1\n"
                 "10.001 45.0 100 10 20 a.jpg chk1\n"
                 "10.002 45.0 100 10 20 a.jpg CHECK_7\n"
                 "10.003 45.0 100 10 20 a.jpg g4 check\n")
    pts = read_gcp_file(f, Origin(45.0, 10.0, 100.0))
    assert {p.name: p.check for p in pts} == {"g1": False, "chk1": True, "CHECK_7": True,
                                              "g4": True}


@pytest.mark.parametrize("text, words", [
    ("EPSG:99999999\n1 2 3 4 5 a.jpg\n", "not a CRS"),
    ("EPSG:4326\n1 2 three 4 5 a.jpg\n", "line 2"),
    ("EPSG:4326\n", "at least one point"),
])
def test_bad_gcp_files_are_one_sentence(tmp_path, text, words):
    f = tmp_path / "g.txt"
    f.write_text(text)
    with pytest.raises(GcpError, match=words):
        read_gcp_file(f, Origin(0, 0, 0))


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(1)
    a = rng.normal(0, 20, (6, 3))
    R = axis_angle_matrix([0.2, -0.4, 1.0], 0.3)
    b = 1.07 * a @ R.T + [7.0, -3.0, 1.5]
    sim = umeyama(a, b)
    assert sim.s == pytest.approx(1.07) and np.allclose(sim.R, R) and \
        np.allclose(sim.t, [7.0, -3.0, 1.5])


SIGMA_PX = 0.3


def _cameras(n: int = 12):
    cam = CameraModel.simple(800, 600, 700.0, (-0.05, 0.01, 0, 0, 0))
    poses = {}
    for i in range(n):  # a pass at 30 m looking down and forward
        R_down = np.array([[1, 0, 0], [0, -1, 0], [0, 0, -1.0]])  # camera z = -up
        poses[i] = Pose(axis_angle_matrix([1, 0, 0], 0.2) @ R_down,
                        np.array([i * 4.0 - 22, -5.0, 30.0]))
    return cam, poses


def test_gcps_bring_a_shifted_model_onto_the_survey():
    """Cameras 7 m and 1.5 % off (a biased prior): 5 control points observed with 0.3 px
    noise bring them back; every point then agrees within 4 sigma of what triangulation
    can do (depth sigma = Z^2 sigma_px / (f B), B the baseline of the photos seeing it; the
    fit's own error, from the control points, is of the same order)."""
    cam, truth = _cameras()
    rng = np.random.default_rng(4)
    ground = np.column_stack([rng.uniform(-25, 25, 9), rng.uniform(-10, 15, 9),
                              rng.uniform(-1, 1, 9)])
    points = []
    for k, X in enumerate(ground):
        gp = GroundPoint(f"chk{k}" if k >= 5 else f"g{k}", X, k >= 5)
        for s, pose in truth.items():
            uv, front = cam.project(pose, X.reshape(1, 3))
            if front[0] and cam.in_image(uv)[0]:
                gp.observations.append((image_name(s), *(uv[0] + rng.normal(0, SIGMA_PX, 2))))
        points.append(gp)
    R_off = axis_angle_matrix([0, 0, 1], np.radians(0.5))
    off = {s: Pose(R_off @ p.R_enu_camera, 1.015 * (R_off @ p.position_enu_m)
                   + [7.0, -2.0, 1.0]) for s, p in truth.items()}
    # unaligned, the check points are metres off
    assert min(np.linalg.norm(triangulate([(off[s], np.array(o[1:])) for o in p.observations
                                           for s in [int(o[0][:6])]], cam) - p.enu_m)
               for p in points[5:]) > 5.0
    rec = {s: CaptureRecord(s, s, (0, 0, 0), (0, 0, 0, 1)) for s in off}
    res = align_to_gcps(points, off, cam, rec)
    rows = {r["name"]: r for r in res.rows}
    for p in points:
        seen = np.array([truth[int(o[0][:6])].position_enu_m for o in p.observations])
        B = max(np.linalg.norm(a - b) for a in seen for b in seen)
        Z = 30.0 - p.enu_m[2]
        assert rows[p.name]["error_m"] < 4 * Z**2 * SIGMA_PX / (700.0 * B), p.name
    assert res.transform.s == pytest.approx(1 / 1.015, abs=2e-3)
    s = res.summary()
    assert s["check_points"] == 4 and s["control_points"] == 5 and s["check_rms_m"] < 0.05


def test_too_few_control_points_is_one_sentence():
    cam, poses = _cameras()
    pts = [GroundPoint("g0", np.zeros(3), False, [(image_name(0), 400, 300),
                                                   (image_name(1), 300, 300)])]
    with pytest.raises(GcpError, match="needs 3"):
        align_to_gcps(pts, poses, cam, {})


# ----------------------------------------------------------------------------- end to end
def biased_copy(src: Path, dst: Path, bias_enu_m: np.ndarray) -> None:
    """``src``'s photos, calibration and priors with every prior position shifted by
    ``bias_enu_m`` (a standalone receiver's bias), written with FlightLogWriter."""
    from dataclasses import replace

    from capture.flightlog import FlightLog, FlightLogWriter

    log = FlightLog.open(src)
    frame = EnuFrame(log.origin.lat_deg, log.origin.lon_deg, log.origin.alt_m)
    with FlightLogWriter(dst, origin=log.origin, camera_mount=log.camera_mount,
                         writer_name="test biased copy", queue_size=100_000) as w:
        w.write_calibration(log.calibration, log.calibration.stamp_ns)
        for ph in log.iter_photos():
            rec = ph.capture
            p = np.asarray(rec.position_enu_m) + bias_enu_m
            lat, lon, alt = frame.to_geodetic(p)
            w.write_photo(ph.data, replace(rec, position_enu_m=tuple(p), lat_deg=lat,
                                           lon_deg=lon, alt_m=alt), seq=ph.seq,
                          stamp_ns=ph.stamp_ns)


def synthetic_gcps(truth: dict, world, n_control: int, n_check: int, sigma_px: float,
                   rng: np.random.Generator) -> tuple[str, dict[str, np.ndarray]]:
    """Points on the simulated ground seen by >= 5 true cameras, their pixels projected
    with the true cameras plus noise; as ODM's gcp_list.txt in EPSG:4326 (lon lat alt).
    (Seen by 3, far off to the side, a point's own depth sigma was 0.09 m at 0.5 px: a
    check point there measures the clicks more than the model. Surveyors put targets
    where many photos see them.)"""
    cam = truth["camera"]
    model = CameraModel(cam["width"], cam["height"], np.array(cam["K"]).reshape(3, 3),
                        np.array(cam["D"]))
    poses = {p["seq"]: Pose.from_quat(p["q_enu_camera_xyzw"], p["position_enu_m"])
             for p in truth["photos"]}
    o = truth["origin"]
    frame = EnuFrame(o["lat_deg"], o["lon_deg"], o["alt_m"])
    centres = np.array([p.position_enu_m for p in poses.values()])
    lo, hi = centres[:, :2].min(0) - 40, centres[:, :2].max(0) + 40
    cands = []
    for xy in rng.uniform(lo, hi, (400, 2)):
        X = np.array([xy[0], xy[1], world.ground_z(xy)])
        seen = []
        for s, pose in poses.items():
            uv, front = model.project(pose, X.reshape(1, 3))
            if front[0] and model.in_image(uv, margin=-50)[0]:
                seen.append((s, uv[0]))
        if len(seen) >= 5:
            cands.append((X, seen))
    assert len(cands) >= n_control + n_check
    # spread out: farthest-point order
    pick = [0]
    while len(pick) < n_control + n_check:
        d = [min(np.linalg.norm(c[0][:2] - cands[j][0][:2]) for j in pick) for c in cands]
        pick.append(int(np.argmax(d)))
    lines, surveyed = ["EPSG:4326"], {}
    for k, j in enumerate(pick):
        X, seen = cands[j]
        name = f"gcp{k}" if k < n_control else f"chk{k}"
        lat, lon, alt = frame.to_geodetic(X)
        surveyed[name] = X
        for s, uv in seen:
            u, v = uv + rng.normal(0, sigma_px, 2)
            lines.append(f"{lon:.9f} {lat:.9f} {alt:.4f} {u:.2f} {v:.2f} {image_name(s)} "
                         f"{name}")
    return "\n".join(lines) + "\n", surveyed


GCP_SCENE_MEGAPIXELS = 1.1  # drone-noisy's 4.3 MP photos scaled down: 4x less work


@pytest.mark.slow
@pytest.mark.timeout(1800)  # a simulation and a full process
def test_simulated_flight_with_7_m_bias_and_5_gcps(tmp_path):
    """drone-noisy (standalone GNSS, 2 deg attitude) at 1.1 MP with every prior shifted a
    further 7 m: 5 control points (0.5 px clicks) bring the model onto the ground truth; the
    3 check points end within 0.10 m (measured at 1.1 MP: 0.012-0.045 m, control residuals
    15-44 mm, 290 s at load 14 on 2 cores; at the full 4.3 MP in two runs: 0.010-0.018 m,
    2-13 mm, 207 s near idle). The wires (median) came out 0.08 m at 1.1 MP, 0.06-0.10 m
    and 0.16-0.24 m in two full-size runs: drone-noisy's own run-to-run spread in the wire
    solve, not the GCPs'; they are held to 0.5 m, a tenth of the 5 m the GCPs moved the
    model."""
    import json

    from process.outputs import reconstruction_json
    from process.reconstruct import ProcessConfig, reconstruct
    from sim.scene import cap_megapixels, load_scene
    from sim.score import score
    from sim.world import build_world
    from sim.world_flight import simulate_world_flight

    # the same field of view, the wires as many pixels wide (sim.scene.cap_megapixels)
    scene = cap_megapixels(load_scene("drone-noisy"), GCP_SCENE_MEGAPIXELS, keep_wire_px=True)
    log, truth_path = simulate_world_flight(scene, tmp_path / "sim", progress=lambda t: None)
    truth = json.loads(truth_path.read_text())
    bias = np.array([6.0, -3.0, 2.0]) * 7.0 / np.linalg.norm([6.0, -3.0, 2.0])
    biased = tmp_path / "biased.mcap"
    biased_copy(log, biased, bias)
    text, _surveyed = synthetic_gcps(truth, build_world(scene), 5, 3, 0.5,
                                    np.random.default_rng(7))
    gcp_file = tmp_path / "gcp_list.txt"
    gcp_file.write_text(text)
    rec = reconstruct(biased, tmp_path / "work", ProcessConfig(gcp_file=str(gcp_file)),
                      progress=lambda t: None)
    g = rec.metrics["gcp"]
    print(json.dumps({k: v for k, v in g.items() if k != "points"}, indent=1))
    for row in g["points"]:
        print(row)
    assert g["control_points"] == 5 and g["check_points"] == 3
    assert np.linalg.norm(g["transform"]["translation_m"]) > 5.0  # the bias was there
    assert all(r["error_m"] < 0.10 for r in g["points"] if r["check"]), g["points"]
    sc = score(reconstruction_json(rec), truth)
    meds = [w.median_m for w in sc.wires if w.median_m is not None]
    print("wires found", sc.found, "median", meds)
    assert meds and max(meds) < 0.5
