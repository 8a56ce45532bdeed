"""A log written by someone else's minimal writer (plain mcap + protobuf) reads back.

Nothing of wirescan's writer is used here: the contract alone must be enough.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
from conftest import run_cli
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from capture.flightlog import FlightLog

T = 1_700_000_000_000_000_000


def write_minimal(path: Path, image_sequence=lambda seq: seq, capture_offset_ns: int = 0,
                  calibrations: tuple[tuple[int, float], ...] = ((T, 70.0),),
                  captures: bool = True, camera_poses: bool = False,
                  capture_seq=lambda seq: seq) -> bytes:
    """Two photos (seq 7, 8) with their captures; ``image_sequence``: the MCAP sequence
    the writer gives each image (the contract: the photo's seq); ``capture_offset_ns``:
    the captures' stamp_ns that far from their image's timestamp (the contract: 0);
    ``camera_poses``: also each photo's /camera/pose (foxglove.PoseInFrame in enu)."""
    img = np.full((60, 80, 3), 200, np.uint8)
    cv2.line(img, (0, 30), (79, 25), (20, 20, 20), 2)
    jpeg = cv2.imencode(".jpg", img)[1].tobytes()
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.LZ4)
        w.start(profile="", library="someone-else 0.0.1")
        w.add_metadata("flight", {"format": "wirescan-flightlog", "version": "1.3",
                                  "writer": "minimal"})
        w.add_metadata("origin", {"lat_deg": "45.0", "lon_deg": "7.5", "alt_m": "300"})
        cal_schema = w.register_schema(
            "foxglove.CameraCalibration", "protobuf",
            build_file_descriptor_set(CameraCalibration).SerializeToString())
        img_schema = w.register_schema(
            "foxglove.CompressedImage", "protobuf",
            build_file_descriptor_set(CompressedImage).SerializeToString())
        cap_schema = w.register_schema("wirescan.Capture", "jsonschema", b"{}")
        cal_ch = w.register_channel("/camera/calibration", "protobuf", cal_schema)
        img_ch = w.register_channel("/camera/image", "protobuf", img_schema)
        cap_ch = w.register_channel("/camera/capture", "json", cap_schema)
        pose_ch = w.register_channel("/camera/pose", "protobuf", w.register_schema(
            "foxglove.PoseInFrame", "protobuf",
            build_file_descriptor_set(PoseInFrame).SerializeToString()))
        for when, fx in calibrations:  # (stamp, focal length px): a zoom changes it
            cal = CameraCalibration(width=80, height=60, distortion_model="plumb_bob",
                                    D=[0, 0, 0, 0, 0], K=[fx, 0, 40, 0, fx, 30, 0, 0, 1],
                                    frame_id="camera")
            cal.timestamp.FromNanoseconds(when)
            w.add_message(cal_ch, log_time=when, data=cal.SerializeToString(),
                          publish_time=when)
        for seq in (7, 8):
            stamp = T + seq * 10**9
            msg = CompressedImage(frame_id="camera", format="jpeg", data=jpeg)
            msg.timestamp.FromNanoseconds(stamp)
            w.add_message(img_ch, log_time=stamp, data=msg.SerializeToString(),
                          publish_time=stamp, sequence=image_sequence(seq))
            cap = {"seq": capture_seq(seq), "stamp_ns": stamp + capture_offset_ns,
                   "position_enu_m": [seq, 0, 2], "q_enu_camera_xyzw": [0, 0, 0, 1],
                   "their_own_field": "kept"}
            if captures:
                w.add_message(cap_ch, log_time=stamp, data=json.dumps(cap).encode(),
                              publish_time=stamp, sequence=seq)
            if camera_poses:
                pose = PoseInFrame(frame_id="enu")
                pose.timestamp.FromNanoseconds(stamp)
                pose.pose.position.x, pose.pose.position.z = seq, 2.0
                pose.pose.orientation.w = 1.0
                w.add_message(pose_ch, log_time=stamp, data=pose.SerializeToString(),
                              publish_time=stamp, sequence=seq)
        w.finish()
    return jpeg


def test_minimal_foreign_log_reads_back(tmp_path: Path) -> None:
    path = tmp_path / "foreign.mcap"
    jpeg = write_minimal(path)
    log = FlightLog.open(path)
    assert log.library == "someone-else 0.0.1"
    assert log.calibration.width == 80 and log.calibration.fx == 70
    assert log.origin is not None and log.origin.alt_m == 300
    photos = list(log.iter_photos())
    assert [p.seq for p in photos] == [7, 8]
    assert all(p.data == jpeg for p in photos)
    assert photos[1].capture is not None
    assert photos[1].capture.position_enu_m == (8.0, 0.0, 2.0)
    assert photos[1].capture.position_sigma_m is None
    assert photos[1].capture.extra == {"their_own_field": "kept"}
    assert photos[0].decode().shape == (60, 80, 3)
    assert "no camera_mount metadata" in log.warnings
    # the sigmas are optional: what they are taken to be is one stand-in, said once
    from capture.flightlog.records import ASSUMED_POSITION_SIGMA_M
    assert photos[1].capture.position_sigma_or_assumed_m == ASSUMED_POSITION_SIGMA_M
    assert [w for w in log.warnings if "no position_sigma_m" in w] == [
        ("2 of 2 capture records have no position_sigma_m (seq 7-8): taken as 5/5/10 m "
         "(standalone GNSS)")]
    assert sum("no attitude_sigma_deg" in w for w in log.warnings) == 1
    result = run_cli("inspect", str(path))
    assert result.returncode == 0, result.stderr
    assert "Photos: 2 (seq 7..8), 2 with pose prior, 2 decode" in result.stdout


def test_images_numbered_otherwise_join_their_captures_on_the_timestamp(tmp_path: Path
                                                                        ) -> None:
    """A writer that leaves the images' MCAP sequence 0 (the mcap writer's default),
    counts them on its own, or rounds a stamp through float seconds: each photo still gets
    its capture, numbered by its seq, and the repair is said once."""
    cases = (("zero", lambda seq: 0, 0, "joined to it on the timestamp alone"),
             ("own-count", lambda seq: seq - 6, 0, "joined to it on the timestamp alone"),
             ("rounded", lambda seq: seq, 300, "by up to 0 us"),
             ("both", lambda seq: 0, -700, "joined to it on the timestamp alone"))
    for name, numbering, offset_ns, said_text in cases:
        path = tmp_path / f"{name}.mcap"
        write_minimal(path, numbering, offset_ns)
        log = FlightLog.open(path)
        photos = list(log.iter_photos())
        assert [p.seq for p in photos] == [7, 8], name
        assert [p.seq for p in log.photos] == [7, 8], name
        assert all(p.capture is not None and p.capture.seq == p.seq for p in photos), name
        assert log.capture_for(8, photos[1].stamp_ns) is photos[1].capture, name
        said = [w for w in log.warnings if "2 photo(s)" in w]
        assert len(said) == 1 and said_text in said[0], (name, log.warnings)
        assert not any("no capture record" in w or "without a photo" in w
                       for w in log.warnings), (name, log.warnings)
    # a writer that numbers images and captures all 0: joined exactly, then numbered apart
    write_minimal(tmp_path / "all0.mcap", lambda seq: 0, capture_seq=lambda seq: 0)
    all0 = FlightLog.open(tmp_path / "all0.mcap")
    photos = list(all0.iter_photos())
    assert sorted(p.seq for p in photos) == [0, 1] == sorted(p.seq for p in all0.photos)
    assert all(p.capture is not None and p.capture.seq == p.seq for p in photos)
    assert photos[1].capture.position_enu_m == (8.0, 0.0, 2.0)  # photo 8's own prior
    assert "1 photo(s) shared a seq with another photo: numbered anew in time order" \
        in all0.warnings
    assert not any("without a photo" in w or "no capture record" in w
                   for w in all0.warnings), all0.warnings
    # a capture 2 ms away is another moment (photos are >= 100 ms apart): not joined
    write_minimal(tmp_path / "far.mcap", capture_offset_ns=2_000_000)
    far = FlightLog.open(tmp_path / "far.mcap")
    assert all(p.capture is None for p in far.iter_photos())
    assert "capture records without a photo (seq 7-8)" in far.warnings
    # as the contract has it: nothing renumbered, nothing said
    write_minimal(tmp_path / "ok.mcap")
    ok = FlightLog.open(tmp_path / "ok.mcap")
    assert not any("photo(s)" in w for w in ok.warnings), ok.warnings


def test_photos_decode_as_stored_whatever_their_exif_orientation() -> None:
    """A phone held upright tags its JPEG 'rotate 90' (EXIF orientation 6) and stores the
    pixels landscape; the calibration and COLMAP take the stored pixels, so must we (OpenCV
    on its own turns the image: the photo then 'does not match the calibration')."""
    import io

    from PIL import Image

    from capture.flightlog.reader import Photo

    stored = np.zeros((30, 80, 3), np.uint8)
    stored[:, :8] = 255  # a bright band on the left, as stored
    for tag in (1, 3, 6, 8):
        im = Image.fromarray(stored)
        exif = im.getexif()
        exif[0x0112] = tag
        buf = io.BytesIO()
        im.save(buf, "JPEG", exif=exif.tobytes(), quality=95)
        img = Photo(1, T, "jpeg", buf.getvalue(), None).decode()
        assert img.shape == (30, 80, 3), tag
        assert img[:, :8].mean() > 200 and img[:, -8:].mean() < 50, tag


def test_the_calibration_in_force_for_each_photo(tmp_path: Path) -> None:
    """A calibration sent again only when it changes (the contract): each photo has the
    one in force at its time, and the log's calibration is the one most photos share."""
    path = tmp_path / "zoom.mcap"
    # photos at T + 7 s and T + 8 s; the camera zoomed between them, and again later
    write_minimal(path, calibrations=((T, 70), (T + int(7.5e9), 90), (T + 20 * 10**9, 100)))
    log = FlightLog.open(path)
    assert [c.fx for c in log.calibrations] == [70, 90, 100]
    assert log.calibration_at(T + 7 * 10**9).fx == 70
    assert log.calibration_at(T + 8 * 10**9).fx == 90
    assert log.calibration_at(T - 1).fx == 70  # before any: the earliest
    assert log.calibration.fx == 70  # one photo each: the first of the tie
    write_minimal(path, calibrations=((T, 70), (T + int(7.5e9), 90)))
    assert FlightLog.open(path).calibration.fx == 70
    write_minimal(path, calibrations=((T, 70), (T + int(6.5e9), 90)))  # both photos zoomed
    assert FlightLog.open(path).calibration.fx == 90


def test_process_skips_a_photo_under_another_calibration(tmp_path: Path) -> None:
    """`process` solves with one calibration: a photo taken after a zoom is left out and
    said, never measured with the wrong K."""
    from capture.errors import WirescanError
    from process.reconstruct import reconstruct
    from process.run_record import RunRecord

    path = tmp_path / "zoom.mcap"
    write_minimal(path, calibrations=((T, 70), (T + int(7.5e9), 90)))
    record = RunRecord(str(path))
    try:  # two 80x60 photos, one left: the run ends early, its warnings kept
        reconstruct(path, tmp_path / "work", record=record, progress=lambda t: None)
    except WirescanError:
        pass
    assert any(w.startswith("photo 8: taken under another camera calibration")
               for w in record.warnings), record.warnings
    assert not any(w.startswith("photo 7: taken under") for w in record.warnings)


def test_a_photo_without_capture_takes_its_prior_from_camera_pose(tmp_path: Path) -> None:
    """A writer that sends the viewers' /camera/pose (the contract: the same prior) but
    no /camera/capture: the photos still have their priors, sigmas assumed, said once."""
    path = tmp_path / "poses.mcap"
    write_minimal(path, captures=False, camera_poses=True)
    log = FlightLog.open(path)
    photos = list(log.iter_photos())
    assert all(p.capture is not None for p in photos)
    assert photos[1].capture.position_enu_m == (8.0, 0.0, 2.0)
    assert photos[1].capture.q_enu_camera_xyzw == (0.0, 0.0, 0.0, 1.0)
    assert photos[1].capture.extra == {"prior_source": "/camera/pose"}
    said = [w for w in log.warnings if "/camera/pose" in w]
    assert len(said) == 1 and said[0].startswith("2 photo(s) without a capture record"), said
    assert not any("no capture record: no pose prior" in w for w in log.warnings)
    # with both, the capture record is the prior (its fields, its sigmas)
    write_minimal(path, camera_poses=True)
    log = FlightLog.open(path)
    assert list(log.iter_photos())[1].capture.extra == {"their_own_field": "kept"}
    assert not any("/camera/pose" in w for w in log.warnings)
