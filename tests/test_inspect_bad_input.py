"""`wirescan inspect` on odd and bad logs: never a crash, the summary wherever it can.

Every case runs the real command in a child process. A log that cannot be read
at all ends in one line on stderr and exit 2; a log that can be read but holds
something that cannot be trusted (a photo that does not decode, a 1x1 photo, a
damaged origin) prints its summary, names the problem, and exits 2; a log that
is odd but sound (a JSON-encoded image topic) exits 0.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import CAL, T0_NS, capture_record, jpeg, run_cli
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from mcap.writer import Writer
from mcap_protobuf.schema import build_file_descriptor_set

from capture.flightlog import FlightLogWriter

FLIGHT = {"format": "wirescan-flightlog", "version": "1", "writer": "test"}


def assert_one_line(result, rc: int = 2, *words: str) -> None:
    assert result.returncode == rc, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    for w in words:
        assert w in lines[0], lines[0]


def write_photos(path: Path, photos: list[bytes], fmt: str = "jpeg") -> None:
    with FlightLogWriter(path) as w:
        w.write_calibration(CAL, T0_NS)
        for seq, data in enumerate(photos):
            stamp = T0_NS + seq * 10**9
            w.write_photo(data, capture_record(seq, stamp), seq=seq, stamp_ns=stamp, fmt=fmt)


def foreign_log(path: Path, *, flight=FLIGHT, origin=None, image_encoding="json",
                images: list = (), calibration: bytes | None = None,
                calibration_json: dict | None = None) -> None:
    """A log by a minimal writer of someone else: plain mcap, any encoding."""
    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="other")
        w.add_metadata("flight", flight)
        if origin is not None:
            w.add_metadata("origin", origin)
        cal_schema = w.register_schema(
            "foxglove.CameraCalibration", "protobuf",
            build_file_descriptor_set(CameraCalibration).SerializeToString())
        cal_ch = w.register_channel("/camera/calibration",
                                    "protobuf" if calibration_json is None else "json",
                                    cal_schema)
        msg = CameraCalibration(width=80, height=60, distortion_model="plumb_bob",
                                D=[0, 0, 0, 0, 0], K=[70, 0, 40, 0, 70, 30, 0, 0, 1],
                                frame_id="camera")
        data = msg.SerializeToString() if calibration is None else calibration
        if calibration_json is not None:
            data = json.dumps(calibration_json).encode()
        w.add_message(cal_ch, log_time=T0_NS, publish_time=T0_NS, data=data)
        img_schema = w.register_schema("foxglove.CompressedImage", "jsonschema", b"{}")
        img_ch = w.register_channel("/camera/image", image_encoding, img_schema)
        for seq, payload in enumerate(images):
            t = T0_NS + (seq + 1) * 10**9
            w.add_message(img_ch, log_time=t, publish_time=t, sequence=seq, data=payload)
        w.finish()


def small_jpeg(w: int = 80, h: int = 60) -> bytes:
    img = np.full((h, w, 3), 128, np.uint8)
    return cv2.imencode(".jpg", img)[1].tobytes()


def json_image(data: bytes, seq: int) -> bytes:
    t = T0_NS + (seq + 1) * 10**9
    return json.dumps({"timestamp": {"sec": t // 10**9, "nsec": t % 10**9},
                       "frame_id": "camera", "format": "jpeg",
                       "data": base64.b64encode(data).decode()}).encode()


def test_one_bad_photo_of_three_still_gives_the_summary(tmp_path: Path) -> None:
    path = tmp_path / "one_bad.mcap"
    write_photos(path, [jpeg(0), b"\xff\xd8 not a jpeg at all", jpeg(2)])
    result = run_cli("inspect", str(path))
    assert "Photos: 3 (seq 0..2), 3 with pose prior, 2 decode" in result.stdout
    assert "BAD PHOTO: photo seq 1" in result.stdout
    assert_one_line(result, 2, "photo seq 1", "does not decode")
    js = json.loads(run_cli("inspect", "--json", str(path)).stdout)
    assert js["photos"]["decoded_ok"] == 2
    assert [b["seq"] for b in js["photos"]["bad"]] == [1]


@pytest.mark.parametrize("ext", [".jpg", ".png"])
def test_a_1x1_photo_is_reported_not_a_crash(tmp_path: Path, ext: str) -> None:
    path = tmp_path / "tiny.mcap"
    tiny = cv2.imencode(ext, np.zeros((1, 1, 3), np.uint8))[1].tobytes()
    write_photos(path, [jpeg(0), tiny], fmt=ext[1:].replace("jpg", "jpeg"))
    result = run_cli("inspect", str(path))
    assert "Photos: 2" in result.stdout and "1 decode" in result.stdout
    assert_one_line(result, 2, "photo seq 1 is 1x1 px", "320x240")


def test_json_encoded_image_topic_reads(tmp_path: Path) -> None:
    """Foxglove's JSON form of CompressedImage (data in base64) is read, and said."""
    path = tmp_path / "json_images.mcap"
    foreign_log(path, images=[json_image(small_jpeg(), 0), json_image(small_jpeg(), 1)])
    result = run_cli("inspect", str(path))
    assert result.returncode == 0, result.stderr
    assert "Photos: 2 (seq 0..1), 0 with pose prior, 2 decode" in result.stdout
    assert "json-encoded (the contract says protobuf)" in result.stdout


def test_json_calibration_reads(tmp_path: Path) -> None:
    path = tmp_path / "json_cal.mcap"
    cal = {"timestamp": {"sec": 1, "nsec": 0}, "frame_id": "camera", "width": 80, "height": 60,
           "distortion_model": "plumb_bob", "D": [0, 0, 0, 0, 0],
           "K": [70, 0, 40, 0, 70, 30, 0, 0, 1]}
    foreign_log(path, images=[json_image(small_jpeg(), 0)], calibration_json=cal)
    result = run_cli("inspect", str(path))
    assert result.returncode == 0, result.stderr
    assert "Calibration: 80x60 fx 70.0" in result.stdout and "1 decode" in result.stdout


def test_json_image_topic_with_nonsense_is_reported(tmp_path: Path) -> None:
    path = tmp_path / "json_nonsense.mcap"
    foreign_log(path, images=[json_image(small_jpeg(), 0), b'{"hello": 1}', b"not json"])
    result = run_cli("inspect", str(path))
    assert "Photos: 1" in result.stdout
    assert_one_line(result, 2, "photo seq 1")


# Logs that cannot be read at all, or whose one required part is unusable.
def _text(p: Path) -> None:
    p.write_text("this is a CSV\n1,2,3\n")


def _random(p: Path) -> None:
    p.write_bytes(np.random.default_rng(1).integers(0, 256, 5000, dtype=np.uint8).tobytes())


def _jpeg_file(p: Path) -> None:
    p.write_bytes(jpeg(1))


def _mcap_magic_then_garbage(p: Path) -> None:
    p.write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 20)


def _zeroed_first_sector(p: Path) -> None:
    write_photos(p.with_suffix(".whole"), [jpeg(0), jpeg(1)])
    data = p.with_suffix(".whole").read_bytes()
    p.write_bytes(bytes(4096) + data[4096:])


def _flight_record_damaged(p: Path) -> None:
    write_photos(p.with_suffix(".whole"), [jpeg(0)])
    data = bytearray(p.with_suffix(".whole").read_bytes())
    data[data.index(b"wirescan-flightlog")] ^= 0x04  # its format value: cannot be trusted
    p.write_bytes(bytes(data))


def _version_words(p: Path) -> None:
    foreign_log(p, flight={**FLIGHT, "version": "one"}, images=[json_image(small_jpeg(), 0)])


def _no_format(p: Path) -> None:
    foreign_log(p, flight={"version": "1"}, images=[json_image(small_jpeg(), 0)])


def _calibration_garbage(p: Path) -> None:
    foreign_log(p, calibration=b"\xff\xff\xff garbage", images=[json_image(small_jpeg(), 0)])


def _no_images(p: Path) -> None:
    foreign_log(p, images=[])


def _origin_words(p: Path) -> None:
    foreign_log(p, origin={"lat_deg": "north", "lon_deg": "7", "alt_m": "3"},
                images=[json_image(small_jpeg(), 0)])


def _origin_out_of_range(p: Path) -> None:
    foreign_log(p, origin={"lat_deg": "430.7", "lon_deg": "7", "alt_m": "3"},
                images=[json_image(small_jpeg(), 0)])


def _empty_image_data(p: Path) -> None:
    write_photos(p, [b""])


BAD = [
    (_text, "not an MCAP file"),
    (_random, "not an MCAP file"),
    (_jpeg_file, "not an MCAP file"),
    (_mcap_magic_then_garbage, "no header record"),
    (_zeroed_first_sector, "start of the file is damaged"),
    (_flight_record_damaged, "'flight' metadata record"),
    (_version_words, "not a version number"),
    (_no_format, "flight.format"),
    (_calibration_garbage, "/camera/calibration"),
    (_no_images, "/camera/image"),
    (_origin_words, "origin"),
    (_origin_out_of_range, "out of range"),
    (_empty_image_data, "photo seq 0"),
]


@pytest.mark.parametrize("make,words", BAD, ids=[b[0].__name__.strip("_") for b in BAD])
def test_bad_log_is_one_line_and_exit_2(tmp_path: Path, make, words: str) -> None:
    path = tmp_path / "bad.mcap"
    make(path)
    assert_one_line(run_cli("inspect", str(path)), 2, words)
    assert_one_line(run_cli("inspect", "--json", str(path)), 2, words)
