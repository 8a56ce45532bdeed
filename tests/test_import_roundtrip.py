"""A simulated flight exported as a drone's photos (EXIF + DJI XMP), imported back and
processed, gives the wires that processing the original log gives."""

from __future__ import annotations

import io
import json

import cv2
import numpy as np
import pytest
from conftest import DRONE3_SCENE, SHARED_RUN_TIMEOUT_S, ProcessedRun
from PIL import Image
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from capture.flightlog import (
    Calibration,
    CameraMount,
    CaptureRecord,
    FlightLog,
    FlightLogWriter,
    Origin,
)
from capture.geo import EnuFrame
from capture.rotations import (
    R_BODY_CAMERA_FORWARD,
    axis_angle_matrix,
    matrix_to_quat,
    quat_to_matrix,
)
from process.importer.dji_xmp import parse_dji_xmp
from process.importer.exif import read_photo_meta
from process.importer.export import export_photos
from process.importer.to_flightlog import ImportOptions, import_photos
from process.outputs import reconstruction_json
from process.reconstruct import reconstruct
from sim.scene import load_scene


def _sampled(points: np.ndarray, step_m: float = 0.02) -> np.ndarray:
    """The polyline through ``points`` sampled every ``step_m`` (distances to it, not to
    its vertices)."""
    out = [points[:1]]
    for a, b in zip(points[:-1], points[1:]):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step_m)), 1)
        out.append(a + (b - a) * (np.arange(1, n + 1)[:, None] / n))
    return np.vstack(out)


def _small_log(path, rng: np.random.Generator) -> None:
    """Six 160x120 photos with priors as a drone's (tilted camera, RTK sigmas), a
    distorted calibration with an off-centre principal point."""
    origin = Origin(47.3977, 8.5456, 488.0)
    frame = EnuFrame(origin.lat_deg, origin.lon_deg, origin.alt_m)
    cal = Calibration(160, 120, (150.0, 0.0, 81.2, 0.0, 149.0, 58.7, 0.0, 0.0, 1.0),
                      (-0.08, 0.02, 0.0005, -0.0003, 0.0))
    mount = CameraMount(tuple(matrix_to_quat(R_BODY_CAMERA_FORWARD @ axis_angle_matrix(
        [1, 0, 0], np.radians(-22.0)))), (0.08, 0.0, 0.06))
    t0 = 1_780_308_000_000_000_000
    with FlightLogWriter(path, origin=origin, camera_mount=mount, queue_size=1000) as w:
        w.write_calibration(cal, t0)
        for i in range(6):
            R = axis_angle_matrix(rng.normal(0, 1, 3), rng.uniform(0, 3.1))
            p = np.array([7.0 * i, 32.0, 27.0]) + rng.normal(0, 0.3, 3)
            lat, lon, alt = frame.to_geodetic(p)
            stamp = t0 + i * 1_750_000_000
            img = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
            w.write_photo(cv2.imencode(".jpg", img)[1].tobytes(), CaptureRecord(
                seq=i, stamp_ns=stamp, position_enu_m=tuple(p), q_enu_camera_xyzw=tuple(
                    matrix_to_quat(R)), position_sigma_m=(0.02, 0.02, 0.03),
                attitude_sigma_deg=1.0, gravity_camera=tuple(R.T @ [0, 0, -1.0]),
                lat_deg=lat, lon_deg=lon, alt_m=alt), seq=i, stamp_ns=stamp)


def test_export_writes_what_the_import_reads(tmp_path):
    """The metadata round trip alone (no processing): every prior and the calibration."""
    log_path = tmp_path / "flight.mcap"
    _small_log(log_path, np.random.default_rng(5))
    photos = export_photos(log_path, tmp_path / "photos")
    meta = read_photo_meta(photos[0])
    dji = parse_dji_xmp(meta.xmp)
    assert dji is not None and dji.has_gimbal and dji.dewarp is not None
    assert (meta.taken_local is not None and meta.utc_offset_s == 0)
    with Image.open(photos[0]) as im, Image.open(io.BytesIO(
            next(FlightLog.open(log_path).iter_photos()).data)) as orig:
        assert np.array_equal(np.asarray(im), np.asarray(orig))  # pixels untouched
    res = import_photos([tmp_path / "photos"], tmp_path / "imported.mcap")
    original, imported = FlightLog.open(log_path), FlightLog.open(tmp_path / "imported.mcap")
    assert res.placed == len(original.photos) == len(imported.photos)
    assert imported.calibration.K == pytest.approx(original.calibration.K, abs=1e-6)
    assert imported.calibration.D == pytest.approx(original.calibration.D, abs=1e-9)
    # one enu frame to the other
    fo, fi = (EnuFrame(lg.origin.lat_deg, lg.origin.lon_deg, lg.origin.alt_m)
              for lg in (original, imported))
    R, t = fi.transform_to(fo)
    for a, b in zip(original.iter_photos(), imported.iter_photos()):
        ra, rb = a.capture, b.capture
        assert abs(ra.stamp_ns - rb.stamp_ns) < 1_000_000  # SubSecTimeOriginal: ms
        assert R @ np.asarray(rb.position_enu_m) + t == pytest.approx(ra.position_enu_m,
                                                                       abs=1e-3)
        Ra, Rb = quat_to_matrix(ra.q_enu_camera_xyzw), R @ quat_to_matrix(rb.q_enu_camera_xyzw)
        assert np.degrees(np.linalg.norm(Rotation.from_matrix(Ra.T @ Rb).as_rotvec())) < 1e-3
        assert rb.position_sigma_m == pytest.approx(ra.position_sigma_m, rel=1e-6)
        assert len(b.data) > len(a.data)  # the metadata added


@pytest.mark.slow
@pytest.mark.timeout(SHARED_RUN_TIMEOUT_S)  # the shared run, then one more full process
def test_exported_photos_process_to_the_same_wires(drone3_processed: ProcessedRun, tmp_path):
    """drone-3wire processed from its log (the suite's shared run, conftest.drone3_processed)
    and from its photos exported and imported back: every wire within 0.02 m of its twin
    (measured: 1.5-2.2 mm median, the same sags to 0.1 mm). Tried small (1.1 MP, 7 photos,
    conftest.small_drone3) to save time, the twins came out 18-19 mm apart (sags within
    0.3 mm, one run): too close to the bound, so the full-size run is shared instead."""
    scene = load_scene(DRONE3_SCENE)
    log_path = drone3_processed.log
    a = drone3_processed.data
    export_photos(log_path, tmp_path / "photos")
    toml = tmp_path / "camera.toml"
    toml.write_text(f"[prior]\nattitude_sigma_deg = {scene.priors.attitude_sigma_deg}\n")
    import_photos([tmp_path / "photos"], tmp_path / "imported.mcap",
                  ImportOptions(camera_toml=toml))
    b = reconstruction_json(reconstruct(tmp_path / "imported.mcap", tmp_path / "work_b",
                                        progress=lambda t: None))
    oa, ob = a["origin"], b["origin"]
    R, t = EnuFrame(ob["lat_deg"], ob["lon_deg"], ob["alt_m"]).transform_to(
        EnuFrame(oa["lat_deg"], oa["lon_deg"], oa["alt_m"]))
    assert len(a["wires"]) == len(b["wires"]) >= 3
    wb = [np.asarray(w["points_enu_m"]) @ R.T + t for w in b["wires"]]
    trees = [cKDTree(_sampled(p)) for p in wb]
    meds = []
    for w in a["wires"]:
        pa = np.asarray(w["points_enu_m"])
        d = [float(np.median(tr.query(pa)[0])) for tr in trees]
        meds.append(min(d))
    print("median distance of each wire to its imported twin (m):", np.round(meds, 4))
    print(json.dumps({"sag_a": [w["catenary"]["sag_m"] for w in a["wires"] if w["catenary"]],
                      "sag_b": [w["catenary"]["sag_m"] for w in b["wires"] if w["catenary"]]}))
    assert max(meds) < 0.02
