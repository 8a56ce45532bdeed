"""`wirescan import`: real photo folders, DJI XMP, tlog, DataFlash, ULog -> a flight log."""

from __future__ import annotations

import datetime as dt
import math
import re
import shutil
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
from pymavlink import mavutil
from pyulog import ULog

from capture.cli import main
from capture.flightlog import FlightLog
from capture.geo import EnuFrame
from capture.rotations import R_BODY_CAMERA_FORWARD, R_ENU_NED, euler_to_matrix, quat_to_matrix
from process.importer.attitude import R_enu_camera_from_gimbal, gimbal_angles_deg
from process.importer.dji_xmp import DjiXmp, dji_xmp_packet, parse_dji_xmp
from process.importer.exif import read_photo_meta
from process.importer.export import exif_bytes, with_metadata
from process.importer.intrinsics import DIAGONAL_35MM_MM
from process.importer.to_flightlog import ImportOptions, import_photos

DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
LUND = DATA / "opensfm-lund" / "images"
# lund's photos 17-24 (consecutive): a walk down one street past a parked car and into
# the next, where the incremental mapper starts (on all 29 it started from 20 and 23 and
# registered 1-24). Measured with run_sfm on the imported photos (session 8, 18:09 UTC,
# load 4-5): 8 of 8 registered, mean reprojection 0.54 px, 269 points, 22.3 s (SIFT
# 14.4 s doubled, 28 pairs 7.1 s, mapping 0.7 s). Other subsets, same run: 19-24 6/6
# (0.57 px, 21.8 s), 15-24 10/10 (0.65 px, 33.3 s); the mapper could not start on 01-10,
# 13-20, 20-29 nor on every third photo 01-28.
LUND_SFM = [f"{i:02d}.jpg" for i in range(17, 25)]
DJI = DATA / "dji-metadata"
TLOG = DATA / "flightlogs" / "cuav-cmac-2016-arduplane.tlog"
ULG = DATA / "flightlogs" / "px4-pyulog-sample-events.ulg"


def _need(path: Path) -> None:
    if not path.exists():
        pytest.skip(f"{path} not present")


def _jpeg(w: int = 64, h: int = 48, seed: int = 0) -> bytes:
    img = np.random.default_rng(seed).integers(0, 255, (h, w, 3), dtype=np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


def _camera_toml(tmp: Path, w: int = 64, h: int = 48, extra: str = "") -> Path:
    p = tmp / "camera.toml"
    p.write_text(f"[camera]\nwidth = {w}\nheight = {h}\nfocal_px = 50.0\n{extra}")
    return p


# ----------------------------------------------------------------------------- lund (real)
def test_lund_folder_imports_every_photo_placed(tmp_path):
    _need(LUND)
    out = tmp_path / "lund.mcap"
    res = import_photos([LUND], out)
    assert (res.total, res.written, res.placed) == (29, 29, 29)
    assert res.lines == []
    log = FlightLog.open(out)
    assert len(log.photos) == 29
    frame = EnuFrame(log.origin.lat_deg, log.origin.lon_deg, log.origin.alt_m)
    for ref in log.iter_photos():
        rec = ref.capture
        assert rec is not None
        meta = read_photo_meta(LUND / rec.extra["file"])
        # the position is the photo's own EXIF GPS, its sigma its GPSDOP x 1.5 m
        assert np.allclose(rec.position_enu_m, frame.to_enu(meta.lat_deg, meta.lon_deg,
                                                            meta.alt_m), atol=1e-6)
        assert rec.position_sigma_m[0] == pytest.approx(meta.gps_dop * 1.5)
        assert rec.extra["no_attitude"] and rec.gravity_camera is None
    # sigmas follow the data: lund's DOPs differ from photo to photo
    assert len({r.capture.position_sigma_m[0] for r in log.iter_photos()}) > 1
    # intrinsics from the 35 mm equivalent (35 mm on the 43.27 mm diagonal)
    assert log.calibration.fx == pytest.approx(35 * math.hypot(1024, 768) / DIAGONAL_35MM_MM)


@pytest.mark.slow
def test_process_on_lund_folder_ends_in_one_line_and_nonzero(tmp_path, capfd):
    """The photo folder goes through import into OUT/flight.mcap, then process; lund shows
    no power line, so the run ends with one line and a non-zero exit. (Which line depends
    on the segmentation: it said "no wire found" at first; the curve classifier since then
    takes a few building edges, and the priors, GPS without attitude, cannot stand in for
    SfM where it fails, as it did on lund's photos 01-10: so these are photos it registers.)"""
    _need(LUND)
    # 8 of its 29 photos (LUND_SFM): the same path through import, SfM and the error; all
    # 29 took 99 s on an idle machine and 426 s at load 9 (228 pairs matched), 01-10 70 s
    # at load 8 (45 pairs, the mapper could not start), these 8 33.5 s at load 4 (28 pairs,
    # 8 of 8 registered, the error "no wire was seen in two photos")
    folder = tmp_path / "lund"
    folder.mkdir()
    for name in LUND_SFM:
        shutil.copy(LUND / name, folder / name)
    rc = main(["process", str(folder), "-o", str(tmp_path / "out")])
    err = capfd.readouterr().err
    assert (tmp_path / "out" / "flight.mcap").exists()
    assert rc != 0
    last = [ln for ln in err.splitlines() if ln.startswith("wirescan: error")]
    assert len(last) == 1, err[-2000:]
    assert "no wire" in last[0] or "with an attitude" in last[0], last[0]
    assert "Traceback" not in err
    assert "RuntimeWarning" not in err, err[-2000:]  # numpy's words are not the user's
    # the report of the failed run: the SfM summary and the error in words
    report = (tmp_path / "out" / "report.html").read_text()
    assert re.search(rf"\d+ of {len(LUND_SFM)} photos registered", report), \
        "no SfM summary in the report"
    assert ("no wire was seen in two photos" in report or "no wire passed the checks" in report
            or "with an attitude" in report)


@pytest.mark.slow
def test_sfm_registers_real_lund_photos(tmp_path):
    """Structure from Motion on real phone photos (1024 px, EXIF GPS, no attitude) through
    the import: most are registered, with a sub-pixel mean reprojection error, and the model
    is geo-referenced to the photos' GPS (to their sigmas)."""
    from process.sfm import SfmConfig, run_sfm

    _need(LUND)
    folder = tmp_path / "lund"
    folder.mkdir()
    for name in LUND_SFM:
        shutil.copy(LUND / name, folder / name)
    res = import_photos([folder], tmp_path / "lund.mcap")
    assert res.placed == len(LUND_SFM)
    log = FlightLog.open(tmp_path / "lund.mcap")
    photos = list(log.iter_photos())
    records = {p.seq: p.capture for p in photos}
    sfm = run_sfm([(p.seq, p.data) for p in photos], log.calibration_at(photos[0].stamp_ns),
                  records, tmp_path / "sfm", SfmConfig())
    # bounds with margin on the 8/8 and 0.54 px measured: one photo may drop out, and a
    # mean reprojection error over 1 px on fixed EXIF intrinsics would be a broken model
    assert len(sfm.registered) >= len(LUND_SFM) - 1, sfm.unregistered
    assert sfm.mean_reprojection_px < 1.0
    assert len(sfm.points_enu) >= 100  # 269 measured
    assert sfm.alignment is not None
    # the registered centres, moved into enu, lie on the photos' GPS to within 3 of its
    # sigmas (lund's GPSDOP x 1.5 m: 7.5 m on these 8)
    for seq in sfm.registered:
        rec = records[seq]
        off_m = np.linalg.norm(sfm.poses[seq].position_enu_m - np.asarray(rec.position_enu_m))
        assert off_m < 3 * rec.position_sigma_m[0], (seq, off_m)  # 1.0-5.6 m measured


# ----------------------------------------------------------------------------- DJI (real)
def test_dji_samples_import_with_their_xmp_angles(tmp_path):
    _need(DJI)
    out = tmp_path / "dji.mcap"
    res = import_photos([DJI], out)
    assert res.placed == 2
    log = FlightLog.open(out)
    by_file = {r.capture.extra["file"]: r.capture for r in log.iter_photos()}
    expect = {
        "Area2_metadata-only.JPG": dict(gimbal_yaw_deg=-91.71, gimbal_pitch_deg=-54.80,
                                        gimbal_roll_deg=0.0, flight_yaw_deg=-94.40,
                                        flight_pitch_deg=-0.10, flight_roll_deg=0.0,
                                        relative_altitude_m=0.70),
        "DJI_0001_metadata-only.JPG": dict(gimbal_yaw_deg=-137.60, gimbal_pitch_deg=-0.11,
                                           gimbal_roll_deg=0.0, flight_yaw_deg=-115.60,
                                           flight_pitch_deg=0.0, flight_roll_deg=0.30,
                                           relative_altitude_m=7.60),
    }
    abs_alt = {"Area2_metadata-only.JPG": 1779.27, "DJI_0001_metadata-only.JPG": 1850.44}
    for name, values in expect.items():
        rec = by_file[name]
        for key, v in values.items():
            assert rec.extra[key] == pytest.approx(v), (name, key)
        assert parse_dji_xmp(read_photo_meta(DJI / name).xmp).absolute_altitude_m == \
            pytest.approx(abs_alt[name])
        # the camera frame from the gimbal angles: optical axis pitch and heading
        R = quat_to_matrix(rec.q_enu_camera_xyzw)
        axis = R[:, 2]
        pitch = math.degrees(math.asin(axis[2]))
        heading = math.degrees(math.atan2(axis[0], axis[1]))  # clockwise from north
        assert pitch == pytest.approx(values["gimbal_pitch_deg"], abs=1e-6)
        assert heading == pytest.approx(values["gimbal_yaw_deg"], abs=1e-6)
        assert R[2, 0] == pytest.approx(0.0, abs=1e-9)  # roll 0: the image x axis is level
        assert np.allclose(rec.gravity_camera, R.T @ [0, 0, -1])
    # EXIF GPS altitude of DJI_0001 minus its RelativeAltitude: the take-off point
    first = by_file["DJI_0001_metadata-only.JPG"]
    assert log.origin.alt_m in (pytest.approx(1850.436 - 7.60), pytest.approx(1779.267 - 0.70))
    # 4.49 mm, 24 mm equivalent: intrinsics from the 35 mm equivalent on the diagonal
    assert log.calibration.fx == pytest.approx(24 * 2500 / DIAGONAL_35MM_MM)
    assert first.position_sigma_m[0] > 0


def test_gimbal_pitch_minus_90_looks_straight_down():
    for yaw in (-170.0, -91.71, 0.0, 45.0, 120.0):
        R = R_enu_camera_from_gimbal(yaw, -90.0, 0.0)
        assert np.allclose(R[:, 2], [0, 0, -1], atol=1e-12)
        assert np.allclose(gimbal_angles_deg(R_enu_camera_from_gimbal(yaw, -30, 5)),
                           (yaw, -30, 5), atol=1e-9)
    # level, facing north: the image's x axis points east, its y axis down
    R = R_enu_camera_from_gimbal(0.0, 0.0, 0.0)
    assert np.allclose(R, [[1, 0, 0], [0, 0, 1], [0, -1, 0]], atol=1e-12)


def test_dji_style_nadir_photo_with_rtk_imports_its_sigmas_and_frame(tmp_path):
    """A photo written as a DJI RTK drone writes it (EXIF by piexif, XMP in DJI's form):
    RTK std and DewarpData are read, gimbal pitch -90 gives the optical axis -z in enu."""
    x = DjiXmp(gimbal_yaw_deg=33.0, gimbal_pitch_deg=-90.0, gimbal_roll_deg=0.0,
               flight_yaw_deg=33.0, flight_pitch_deg=-2.0, flight_roll_deg=1.0,
               relative_altitude_m=40.0, absolute_altitude_m=140.0, rtk_flag=50,
               rtk_std_lon_m=0.011, rtk_std_lat_m=0.012, rtk_std_hgt_m=0.025,
               dewarp=(52.0, 51.0, 1.5, -2.0, -0.1, 0.01, 0.001, -0.002, 0.0))
    folder = tmp_path / "photos"
    folder.mkdir()
    t0 = 1_780_000_000_000_000_000
    for i in range(3):
        exif = exif_bytes(stamp_ns=t0 + i * 2_000_000_000, lat_deg=46.5 + i * 1e-5,
                          lon_deg=6.6, alt_m=140.0, h_error_m=None, focal_mm=4.0,
                          px_per_mm=12.0, width=64, height=48, make="DJI", model="FC6310R")
        data = with_metadata(_jpeg(seed=i), exif, dji_xmp_packet(x))
        (folder / f"DJI_{i:04d}.JPG").write_bytes(data)
    out = tmp_path / "f.mcap"
    res = import_photos([folder], out)
    assert res.placed == 3 and res.calibration_source == "DJI DewarpData"
    log = FlightLog.open(out)
    cal = log.calibration
    assert (cal.fx, cal.fy, cal.cx, cal.cy) == pytest.approx((52.0, 51.0, 31.5 + 1.5,
                                                             23.5 - 2.0))
    assert cal.D == pytest.approx((-0.1, 0.01, 0.001, -0.002, 0.0))
    for ref in log.iter_photos():
        rec = ref.capture
        assert rec.position_sigma_m == pytest.approx((0.011, 0.012, 0.025))
        R = quat_to_matrix(rec.q_enu_camera_xyzw)
        assert np.allclose(R[:, 2], [0, 0, -1], atol=1e-9)
        assert rec.stamp_ns == t0 + ref.seq * 2_000_000_000  # SubSec + OffsetTime read
    # the mount: the gimbal relative to the aircraft's own angles
    R_ned_body = euler_to_matrix(*np.radians([1.0, -2.0, 33.0]))
    R_body_camera = R_ned_body.T @ R_ENU_NED @ R_enu_camera_from_gimbal(33.0, -90.0, 0.0)
    assert np.allclose(quat_to_matrix(log.camera_mount.q_body_camera_xyzw), R_body_camera,
                       atol=1e-9)


def test_exif_positioning_error_is_the_sigma_and_bad_files_are_one_line(tmp_path):
    folder = tmp_path / "p"
    folder.mkdir()
    for i, err in enumerate((0.8, 2.5)):
        exif = exif_bytes(stamp_ns=1_780_000_000_000_000_000 + i * 10 ** 9, lat_deg=-33.9,
                          lon_deg=151.2, alt_m=60.0, h_error_m=err, focal_mm=4.0,
                          px_per_mm=12.0, width=64, height=48)
        (folder / f"a{i}.jpg").write_bytes(with_metadata(_jpeg(seed=i), exif, None))
    (folder / "broken.jpg").write_bytes(b"not a jpeg at all")
    nogps = folder / "nogps.jpg"
    nogps.write_bytes(_jpeg(seed=9))
    res = import_photos([folder], tmp_path / "f.mcap", ImportOptions(
        camera_toml=_camera_toml(tmp_path)))
    assert res.total == 4 and res.written == 3 and res.placed == 2
    assert len(res.lines) == 2
    assert any("broken.jpg" in ln and "left out" in ln for ln in res.lines)
    assert any("nogps.jpg" in ln and "cannot place" in ln for ln in res.lines)
    log = FlightLog.open(tmp_path / "f.mcap")
    sig = sorted(r.capture.position_sigma_m for r in log.iter_photos() if r.capture)
    assert sig == [pytest.approx((0.8, 0.8, 1.2)), pytest.approx((2.5, 2.5, 3.75))]


def test_no_focal_length_is_one_line_exit_2(tmp_path, capfd):
    (tmp_path / "x.jpg").write_bytes(_jpeg())
    rc = main(["import", str(tmp_path / "x.jpg"), "-o", str(tmp_path / "f.mcap")])
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--camera" in err[0]


# ----------------------------------------------------------------------------- tlog (real)
def _tlog_samples():
    conn = mavutil.mavlink_connection(str(TLOG))
    pos, att = [], []
    while True:
        m = conn.recv_match(type=["GLOBAL_POSITION_INT", "ATTITUDE"])
        if m is None:
            break
        if m.get_type() == "GLOBAL_POSITION_INT" and m.lat != 0:
            pos.append((m._timestamp, m.lat / 1e7, m.lon / 1e7, m.alt / 1e3))
        elif m.get_type() == "ATTITUDE":
            att.append((m._timestamp, m.roll, m.pitch, m.yaw))
    return np.array(pos), np.array(att)


def test_tlog_and_photos_timed_by_name(tmp_path):
    """18 photos named by their UTC time (as cuav names them) over the real ArduPlane tlog:
    each prior is GLOBAL_POSITION_INT and ATTITUDE interpolated at the photo's time (this
    tlog was recorded from a replay, so its receipt times are the clock). One photo taken
    after the log ends cannot be placed; the others go on."""
    _need(TLOG)
    pos, att = _tlog_samples()
    folder = tmp_path / "photos"
    folder.mkdir()
    times = np.linspace(pos[0, 0] + 5, pos[-1, 0] - 5, 18)
    times = np.r_[times, pos[-1, 0] + 60.0]
    for i, t in enumerate(times):
        stamp = dt.datetime.fromtimestamp(t, dt.UTC)
        name = stamp.strftime("raw%Y%m%d%H%M%S") + f"{stamp.microsecond // 1000:03d}Z.jpg"
        (folder / name).write_bytes(_jpeg(seed=i))
    toml = _camera_toml(tmp_path, extra="[mount]\ntilt_deg = -90\n")
    res = import_photos([folder], tmp_path / "f.mcap",
                        ImportOptions(log=TLOG, time_offset_s=0.0, camera_toml=toml))
    assert res.total == 19 and res.placed == 18
    assert len(res.lines) == 1 and "after the log" in res.lines[0]
    log = FlightLog.open(tmp_path / "f.mcap")
    recs = [r.capture for r in log.iter_photos() if r.capture is not None]
    assert len(recs) == 18
    ms = (times[:18] * 1000).astype(np.int64) / 1000.0  # the names keep milliseconds
    for rec, t in zip(recs, ms):
        assert rec.stamp_ns == pytest.approx(t * 1e9, abs=2000)
        assert rec.lat_deg == pytest.approx(np.interp(t, pos[:, 0], pos[:, 1]), abs=2e-7)
        assert rec.lon_deg == pytest.approx(np.interp(t, pos[:, 0], pos[:, 2]), abs=2e-7)
        assert rec.alt_m == pytest.approx(np.interp(t, pos[:, 0], pos[:, 3]), abs=2e-3)
        # attitude: the two ATTITUDE samples around t, slerped; camera tilted 90 deg down
        j = int(np.searchsorted(att[:, 0], t))
        f = (t - att[j - 1, 0]) / (att[j, 0] - att[j - 1, 0])
        Ra, Rb = (euler_to_matrix(*att[k, 1:]) for k in (j - 1, j))
        from scipy.spatial.transform import Rotation, Slerp
        R_ned_body = Slerp([0, 1], Rotation.from_matrix([Ra, Rb]))(f).as_matrix()
        R_cam = R_BODY_CAMERA_FORWARD @ np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0.0]])
        expect = R_ENU_NED @ R_ned_body @ R_cam
        got = quat_to_matrix(rec.q_enu_camera_xyzw)
        angle = math.degrees(math.acos(np.clip((np.trace(expect.T @ got) - 1) / 2, -1, 1)))
        assert angle < 1e-3
        assert rec.position_sigma_m[0] > 0  # from GPS_RAW_INT's eph


# ----------------------------------------------------------------------------- DataFlash
def _dataflash(path: Path, gps: list, att: list, cam: list) -> None:
    """A minimal ArduPilot DataFlash log: FMT records, then GPS, ATT and CAM messages in
    ArduPilot's own formats (AP_Logger LogStructure.h)."""
    formats = {
        "GPS": (130, "QBBIHBcLLeffffB",
                "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U"),
        "ATT": (131, "QccccCCCCB",
                "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF"),
        "CAM": (132, "QBHIHLLeeeccC", "TimeUS,I,Img,GPSTime,GPSWeek,Lat,Lng,Alt,RelAlt,"
                "GPSAlt,R,P,Y"),
    }
    to_struct = {"Q": "Q", "B": "B", "I": "I", "H": "H", "c": "h", "C": "H", "L": "i",
                 "e": "i", "f": "f"}
    out = bytearray()

    def record(mtype: int, fmt: str, values) -> bytes:
        return bytes([0xA3, 0x95, mtype]) + struct.pack("<" + "".join(to_struct[c]
                                                                     for c in fmt), *values)

    for name, (mtype, fmt, cols) in formats.items():
        length = 3 + struct.calcsize("<" + "".join(to_struct[c] for c in fmt))
        out += bytes([0xA3, 0x95, 0x80]) + struct.pack(
            "<BB4s16s64s", mtype, length, name.encode(), fmt.encode(), cols.encode())
    rows = [(r[0], "GPS", r) for r in gps] + [(r[0], "ATT", r) for r in att] + \
        [(r[0], "CAM", r) for r in cam]
    for _, name, values in sorted(rows, key=lambda r: r[0]):
        mtype, fmt, _ = formats[name]
        out += record(mtype, fmt, values)
    path.write_bytes(bytes(out))


GPS_EPOCH = dt.datetime(1980, 1, 6, tzinfo=dt.UTC)
LEAP_S = 18  # GPS - UTC since 2017 (pymavlink's DFReader subtracts the same)


def test_dataflash_cam_messages_give_the_priors(tmp_path):
    """A .bin with FMT, GPS, ATT and CAM (read back by pymavlink's DFReader): 5 photos whose
    camera clock runs 3.2 s behind pair with the 5 CAM messages in order; each prior is the
    CAM position and attitude at the shutter, stamped on the log's UNIX time."""
    week, gms0 = 2400, 100_000_000  # GPS week 2400 (2026), 27:46:40 into it
    lat0, lon0 = -35.3632621, 149.1652374
    gps, att, cam = [], [], []
    for k in range(200):  # 10 Hz for 20 s
        us = 10_000_000 + k * 100_000
        gps.append((us, 0, 6 if k > 5 else 3, gms0 + k * 100, week, 14, 70,
                    int((lat0 + k * 1e-6) * 1e7), int(lon0 * 1e7), 58400 + k, 0, 0, 0, 0, 1))
        att.append((us, 0, 100 + k, 0, -50, 0, 9000 + k * 10, 0, 0, 0))
    shutters_us = [12_000_000 + i * 3_000_000 for i in range(5)]
    for i, us in enumerate(shutters_us):
        cam.append((us, 0, i + 1, gms0 + (us - 10_000_000) // 1000, week,
                    int((lat0 + i * 3e-5) * 1e7), int((lon0 + 1e-5) * 1e7), 60000 + i * 50,
                    2000, 60010, 150 - i * 20, -300, 4500 + i * 100))
    binlog = tmp_path / "00000042.BIN"
    _dataflash(binlog, gps, att, cam)

    folder = tmp_path / "photos"
    folder.mkdir()
    unix = [(GPS_EPOCH + dt.timedelta(weeks=week, milliseconds=gms0 + (us - 10_000_000)
                                      / 1000) - dt.timedelta(seconds=LEAP_S)).timestamp()
            for us in shutters_us]
    for i, t in enumerate(unix):
        exif = exif_bytes(stamp_ns=int((t - 3.2) * 1e9), lat_deg=0.0, lon_deg=0.0,
                          alt_m=0.0, h_error_m=None, focal_mm=4.0, px_per_mm=12.0, width=64,
                          height=48)
        (folder / f"IMG_{i:04d}.jpg").write_bytes(with_metadata(_jpeg(seed=i), exif, None))
    res = import_photos([folder], tmp_path / "f.mcap", ImportOptions(log=binlog))
    assert res.placed == 5, res.lines
    assert "+3.200 s" in res.clock and "paired in order" in res.clock
    log = FlightLog.open(tmp_path / "f.mcap")
    frame = EnuFrame(log.origin.lat_deg, log.origin.lon_deg, log.origin.alt_m)
    for ref, row, t in zip(log.iter_photos(), cam, unix):
        rec = ref.capture
        assert rec.stamp_ns == pytest.approx(t * 1e9, abs=2e6)
        assert (rec.lat_deg, rec.lon_deg) == pytest.approx((row[5] / 1e7, row[6] / 1e7),
                                                           abs=1e-9)
        assert rec.alt_m == pytest.approx(row[7] / 100, abs=1e-6)
        assert np.allclose(rec.position_enu_m, frame.to_enu(row[5] / 1e7, row[6] / 1e7,
                                                            row[7] / 100), atol=1e-6)
        R_ned_body = euler_to_matrix(*np.radians([row[10] / 100, row[11] / 100,
                                                  row[12] / 100]))
        got = quat_to_matrix(rec.q_enu_camera_xyzw)
        assert np.allclose(got, R_ENU_NED @ R_ned_body @ R_BODY_CAMERA_FORWARD, atol=1e-9)
        assert rec.extra["event"] == "CAM" and rec.extra["event_index"] == ref.seq + 1
        # GPS status 6 (RTK fixed) with HDop 0.7: capture's RTK range error x HDOP
        assert rec.position_sigma_m[0] == pytest.approx(0.7 * 0.02)


# ----------------------------------------------------------------------------- ULog (real)
def test_ulog_positions_interpolated_at_photo_times(tmp_path):
    """The real PX4 sample has no camera_capture: photos timed by name are placed on its
    vehicle_global_position, interpolated, with its eph/epv as the sigmas."""
    _need(ULG)
    u = ULog(str(ULG), message_name_filter_list=["vehicle_global_position",
                                                 "vehicle_gps_position"])
    gp = u.get_dataset("vehicle_global_position").data
    g = u.get_dataset("vehicle_gps_position").data
    ok = g["time_utc_usec"] > 0
    off = np.median(g["time_utc_usec"][ok].astype(float) - g["timestamp"][ok])
    t_s = (gp["timestamp"] + off) / 1e6
    folder = tmp_path / "photos"
    folder.mkdir()
    times = np.linspace(t_s[3] + 0.013, t_s[-3] - 0.017, 6)  # between fixes
    for i, t in enumerate(times):
        stamp = dt.datetime.fromtimestamp(t, dt.UTC)
        (folder / (stamp.strftime("IMG_%Y%m%d_%H%M%S_") + f"{stamp.microsecond:06d}.jpg")
         ).write_bytes(_jpeg(seed=i))
    res = import_photos([folder], tmp_path / "f.mcap",
                        ImportOptions(log=ULG, time_offset_s=0.0,
                                      camera_toml=_camera_toml(tmp_path)))
    assert res.placed == 6, res.lines
    log = FlightLog.open(tmp_path / "f.mcap")
    for ref, t in zip(log.iter_photos(), times):
        rec = ref.capture
        assert rec.lat_deg == pytest.approx(np.interp(t, t_s, gp["lat"]), abs=1e-8)
        assert rec.lon_deg == pytest.approx(np.interp(t, t_s, gp["lon"]), abs=1e-8)
        assert rec.alt_m == pytest.approx(np.interp(t, t_s, gp["alt"]), abs=1e-3)
        j = int(np.searchsorted(t_s, t))
        # the worse of the two fixes' eph, plus what capture's interpolation adds (the
        # track's bend between fixes: centimetres at this walking pace)
        worse = max(gp["eph"][j - 1], gp["eph"][j])
        assert worse - 1e-9 <= rec.position_sigma_m[0] <= worse + 0.1


def test_clock_offset_estimated_from_the_photos_own_positions(tmp_path):
    """Photos with their own GPS (as the aircraft logged it) but a camera clock 37.4 s
    behind: the offset that puts the tlog's track on the photos' positions is found."""
    _need(TLOG)
    pos, _ = _tlog_samples()
    folder = tmp_path / "photos"
    folder.mkdir()
    times = np.linspace(pos[0, 0] + 20, pos[-1, 0] - 20, 10)
    for i, t in enumerate(times):
        lat, lon, alt = (np.interp(t, pos[:, 0], pos[:, k]) for k in (1, 2, 3))
        exif = exif_bytes(stamp_ns=int((t - 37.4) * 1e9), lat_deg=lat, lon_deg=lon,
                          alt_m=alt, h_error_m=3.0, focal_mm=4.0, px_per_mm=12.0, width=64,
                          height=48)
        (folder / f"P{i:03d}.jpg").write_bytes(with_metadata(_jpeg(seed=i), exif, None))
    res = import_photos([folder], tmp_path / "f.mcap", ImportOptions(log=TLOG))
    assert res.placed == 10
    offset = float(res.clock.split("=")[1].split("s")[0])
    # the aircraft moves ~20 m/s: 0.1 s is 2 m, well within what the positions tell apart
    assert offset == pytest.approx(37.4, abs=0.1), res.clock


def test_camera_file_of_another_size_is_one_line(tmp_path, capfd):
    (tmp_path / "x.jpg").write_bytes(_jpeg())
    toml = _camera_toml(tmp_path, w=640, h=480)
    rc = main(["import", str(tmp_path / "x.jpg"), "-o", str(tmp_path / "f.mcap"),
               "--camera", str(toml)])
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "640x480" in err[0]
    toml.write_text("[camera]\nfocal = 3\n")
    rc = main(["import", str(tmp_path / "x.jpg"), "-o", str(tmp_path / "f.mcap"),
               "--camera", str(toml)])
    err = capfd.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "unknown key" in err[0]


def _ulog_with_camera_capture(dst: Path, rows: list[tuple]) -> None:
    """The real PX4 sample plus camera_capture messages (PX4's own message definition),
    written by pyulog's ULog.write_ulog."""
    ulog = ULog(str(ULG))
    spec = [("timestamp", "uint64_t"), ("timestamp_utc", "uint64_t"), ("seq", "uint32_t"),
            ("lat", "double"), ("lon", "double"), ("alt", "float"),
            ("ground_distance", "float"), ("q[0]", "float"), ("q[1]", "float"),
            ("q[2]", "float"), ("q[3]", "float"), ("result", "int8_t")]
    ulog._message_formats["camera_capture"] = ULog.MessageFormat(
        b"camera_capture:uint64_t timestamp;uint64_t timestamp_utc;uint32_t seq;double lat;"
        b"double lon;float alt;float ground_distance;float[4] q;int8_t result;", None)
    d = object.__new__(ULog.Data)
    d.multi_id, d.name, d.timestamp_idx = 0, "camera_capture", 0
    d.msg_id = max(x.msg_id for x in ulog.data_list) + 1
    d.field_data = [ULog._FieldData(n, t) for n, t in spec]
    dtypes = {"uint64_t": np.uint64, "uint32_t": np.uint32, "double": np.float64,
              "float": np.float32, "int8_t": np.int8}
    cols = list(zip(*rows))
    d.data = {n: np.array(c, dtypes[t]) for (n, t), c in zip(spec, cols)}
    ulog._data_list.append(d)
    ulog.write_ulog(str(dst))


def test_ulog_camera_capture_gives_the_priors(tmp_path):
    """The sample has no camera_capture: three are added with pyulog's writer; three photos
    with no time of their own pair with them in order, each prior the capture's own
    position and attitude (q: w, x, y, z, NED), on the log's UTC."""
    _need(ULG)
    start = ULog(str(ULG), message_name_filter_list=[]).start_timestamp
    qs = [(0.9659258, 0.0, 0.0, 0.258819), (0.9238795, 0.0, 0.0382683, 0.3826834),
          (1.0, 0.0, 0.0, 0.0)]
    rows = [(start + 4_000_000 * (i + 1), 0, i, 47.3977 + i * 1e-5, 8.5456, 490.0 + i, 0.0,
             *q, 1) for i, q in enumerate(qs)]
    ulg = tmp_path / "with_capture.ulg"
    _ulog_with_camera_capture(ulg, rows)
    folder = tmp_path / "photos"
    folder.mkdir()
    for i in range(3):
        (folder / f"P{i}.jpg").write_bytes(_jpeg(seed=i))
    res = import_photos([folder], tmp_path / "f.mcap", ImportOptions(
        log=ulg, camera_toml=_camera_toml(tmp_path)))
    assert res.placed == 3 and "paired in order" in res.clock, (res.lines, res.clock)
    g = ULog(str(ULG), message_name_filter_list=["vehicle_gps_position"]).get_dataset(
        "vehicle_gps_position").data
    ok = g["time_utc_usec"] > 0
    off_us = np.median(g["time_utc_usec"][ok].astype(float) - g["timestamp"][ok])
    for ref, row in zip(FlightLog.open(tmp_path / "f.mcap").iter_photos(), rows):
        rec = ref.capture
        assert rec.stamp_ns == pytest.approx((row[0] + off_us) * 1000, abs=1000)
        assert (rec.lat_deg, rec.lon_deg, rec.alt_m) == pytest.approx(
            (row[3], row[4], row[5]), abs=1e-7)
        w, x, y, z = row[7:11]
        expect = R_ENU_NED @ quat_to_matrix((x, y, z, w)) @ R_BODY_CAMERA_FORWARD
        assert np.allclose(quat_to_matrix(rec.q_enu_camera_xyzw), expect, atol=1e-6)
        assert rec.extra["event"] == "camera_capture"


def test_tlog_camera_feedback_gives_the_priors(tmp_path):
    """A tlog (8-byte big-endian UNIX microseconds, then the MAVLink 2 packet, as ground
    stations record it; packets encoded by pymavlink) with CAMERA_FEEDBACK: photos whose
    camera clock runs 2.5 s behind pair with the feedback in order, each prior the
    feedback's own position and attitude."""
    from pymavlink.dialects.v20 import ardupilotmega as mavlink

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    t0 = 1_780_000_000.0
    out = bytearray()

    def put(t: float, msg) -> None:
        out.extend(struct.pack(">Q", int(t * 1e6)) + msg.pack(mav))

    lat0, lon0 = 46.5191, 6.5668
    for k in range(300):  # 10 Hz, 30 s
        t = t0 + k * 0.1
        put(t, mavlink.MAVLink_gps_raw_int_message(int(t * 1e6), 3, int(lat0 * 1e7),
                                                   int(lon0 * 1e7), 500_000, 120, 200, 0, 0,
                                                   12))
        put(t, mavlink.MAVLink_global_position_int_message(
            k * 100, int((lat0 + k * 1e-6) * 1e7), int(lon0 * 1e7), 500_000 + k * 10, 0, 0,
            0, 0, 0))
        put(t, mavlink.MAVLink_attitude_message(k * 100, 0.01, -0.02, 1.0 + k * 1e-3, 0, 0, 0))
    shutters = [t0 + 3.0 + 5.0 * i for i in range(5)]
    feedback = []
    for i, t in enumerate(shutters):
        fb = mavlink.MAVLink_camera_feedback_message(
            int(t * 1e6), 1, 0, i + 1, int((lat0 + i * 4e-5) * 1e7), int((lon0 + 1e-5) * 1e7),
            503.0 + i, 3.0 + i, 2.0 - i, -4.0 + i, 60.0 + 5 * i, 4.5, 0)
        feedback.append(fb)
        put(t + 0.05, fb)  # heard 50 ms after the shutter
    tlog = tmp_path / "flight.tlog"
    tlog.write_bytes(bytes(out))
    folder = tmp_path / "photos"
    folder.mkdir()
    for i, t in enumerate(shutters):
        exif = exif_bytes(stamp_ns=int((t - 2.5) * 1e9), lat_deg=0.0, lon_deg=0.0, alt_m=0.0,
                          h_error_m=None, focal_mm=4.0, px_per_mm=12.0, width=64, height=48)
        (folder / f"IMG_{i:04d}.jpg").write_bytes(with_metadata(_jpeg(seed=i), exif, None))
    res = import_photos([folder], tmp_path / "f.mcap", ImportOptions(log=tlog))
    assert res.placed == 5 and "paired in order" in res.clock, (res.lines, res.clock)
    offset = float(res.clock.split("=")[1].split("s")[0])
    assert offset == pytest.approx(2.55, abs=1e-3)  # 2.5 s clock + 50 ms link delay
    for ref, fb in zip(FlightLog.open(tmp_path / "f.mcap").iter_photos(), feedback):
        rec = ref.capture
        assert (rec.lat_deg, rec.lon_deg, rec.alt_m) == pytest.approx(
            (fb.lat / 1e7, fb.lng / 1e7, fb.alt_msl), abs=1e-7)
        R_ned_body = euler_to_matrix(*np.radians([fb.roll, fb.pitch, fb.yaw]))
        assert np.allclose(quat_to_matrix(rec.q_enu_camera_xyzw),
                           R_ENU_NED @ R_ned_body @ R_BODY_CAMERA_FORWARD, atol=1e-6)
        assert rec.extra["event"] == "CAMERA_FEEDBACK" and rec.extra["event_index"] == fb.img_idx
        assert rec.position_sigma_m[0] == pytest.approx(1.2 * 1.5)  # eph 1.20 x 1.5 m
