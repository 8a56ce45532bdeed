"""A whole flight written by someone else's writer goes through `wirescan process`.

The logs we are judged on come from a simulator that shares only the contract
(`shared/contracts/flightlog.md`). Here a simulated flight is read with the plain `mcap`
library and written again by a minimal writer of its own (plain mcap + Foxglove's
protobuf classes, nothing of wirescan's writer) that makes every choice the contract leaves
open differently from ours: PNG photos instead of JPEG, zstd chunks of another size, seq
numbers from 100, a newer minor version, no camera_mount, no /camera/pose, /vehicle/* or
/mavlink/* topics, captures with only the contract's named fields less gravity and the
geotags, and the records in another order (the calibration after the photos, every
capture at the end). The chain must find the same wires as from our own log.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from itertools import pairwise
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import run_cli, small_drone3, write_scene
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from sim.score import score
from tests.test_repeatable import wire_distances_m

SEQ_OFFSET = 100
# the capture fields a foreign writer keeps (the rest of the contract's are optional)
KEPT_CAPTURE_FIELDS = ("position_enu_m", "position_sigma_m", "q_enu_camera_xyzw",
                       "attitude_sigma_deg")


def rewrite_foreign(src: Path, dst: Path) -> int:
    """``src`` (our simulator's log) written again by a minimal writer; returns photos."""
    images, captures, calibration, origin = [], {}, None, None
    with open(src, "rb") as f:
        reader = make_reader(f)
        for meta in reader.iter_metadata():
            if meta.name == "origin":
                origin = {k: meta.metadata[k] for k in ("lat_deg", "lon_deg", "alt_m")}
        for _schema, channel, message in reader.iter_messages(
                topics=["/camera/calibration", "/camera/image", "/camera/capture"]):
            if channel.topic == "/camera/calibration" and calibration is None:
                calibration = CameraCalibration.FromString(message.data)
            elif channel.topic == "/camera/image":
                images.append(CompressedImage.FromString(message.data))
            elif channel.topic == "/camera/capture":
                cap = json.loads(message.data)
                captures[cap["stamp_ns"]] = cap
    assert calibration is not None and origin is not None and images
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=256 * 1024)
        w.start(profile="", library="another-simulator 9.9")
        w.add_metadata("flight", {"format": "wirescan-flightlog", "version": "1.7",
                                  "writer": "another-simulator 9.9",
                                  "started_utc": "2026-12-16T10:00:00Z",
                                  "vehicle": "virtual quadcopter", "camera": "virtual"})
        w.add_metadata("origin", origin)
        cal_ch = w.register_channel("/camera/calibration", "protobuf", w.register_schema(
            "foxglove.CameraCalibration", "protobuf",
            build_file_descriptor_set(CameraCalibration).SerializeToString()))
        img_ch = w.register_channel("/camera/image", "protobuf", w.register_schema(
            "foxglove.CompressedImage", "protobuf",
            build_file_descriptor_set(CompressedImage).SerializeToString()))
        cap_ch = w.register_channel("/camera/capture", "json", w.register_schema(
            "wirescan.Capture", "jsonschema", b'{"type": "object"}'))
        stamps = []
        for i, img in enumerate(images):
            stamp = img.timestamp.ToNanoseconds()
            pixels = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
            png = CompressedImage(frame_id="camera", format="png",
                                  data=cv2.imencode(".png", pixels)[1].tobytes())
            png.timestamp.FromNanoseconds(stamp)
            w.add_message(img_ch, log_time=stamp, publish_time=stamp,
                          data=png.SerializeToString(), sequence=SEQ_OFFSET + i)
            stamps.append((SEQ_OFFSET + i, stamp))
        first = stamps[0][1]
        w.add_message(cal_ch, log_time=first, publish_time=first,
                      data=calibration.SerializeToString())
        for seq, stamp in stamps:
            src_cap = captures[stamp]
            cap = {"seq": seq, "stamp_ns": stamp,
                   **{k: src_cap[k] for k in KEPT_CAPTURE_FIELDS if k in src_cap}}
            w.add_message(cap_ch, log_time=stamp, publish_time=stamp,
                          data=json.dumps(cap).encode(), sequence=seq)
        w.finish()
    return len(images)


# issue 14's "no stage is silent for more than 10 s": the terminal's heartbeat says what
# still runs after 5 s without news; measured here at load ~5: the longest gap 5.9 s
SILENCE_LIMIT_S = 10.0


def run_cli_timed(*args: str, timeout: float) -> tuple[int, list[tuple[float, str]]]:
    """The real entry point in a child process; its exit code and every stderr line with
    the time it arrived (s from the start; the start and the end count as lines)."""
    t0 = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "capture.cli", *args], text=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    lines = [(0.0, "(start)")]
    assert proc.stderr is not None
    for line in proc.stderr:
        lines.append((time.monotonic() - t0, line.rstrip()))
        assert time.monotonic() - t0 < timeout, lines[-5:]
    rc = proc.wait(timeout=max(1.0, timeout - (time.monotonic() - t0)))
    lines.append((time.monotonic() - t0, "(end)"))
    return rc, lines


# our own log's wires and the other writer's: the photos' pixels are the same (PNG of the
# decoded JPEG), the chain is repeatable to 1 mm (tests/test_repeatable.py) and the
# gravity derived from the attitude equals the one our writer stores up to rounding, so
# the writer's choices may change the wires by no more than that: measured 1.4-2.2 mm
# between the two reconstruction.json (their points rounded to 1 mm), where a writer
# choice that mattered moved them by metres (no gravity: the roll about a straight pass
# free, the cameras 96 deg off, 0 of 3 wires)
SAME_WIRES_M = 0.005


@pytest.mark.slow
def test_a_flight_from_another_writer_gives_the_same_wires(tmp_path: Path) -> None:
    scene = write_scene(small_drone3(photos=7), tmp_path / "scene.json")
    sim = run_cli("sim", "world", "--scene", str(scene), "--out", str(tmp_path / "sim"),
                  timeout=600)
    assert sim.returncode == 0, sim.stderr
    foreign = tmp_path / "foreign.mcap"
    n = rewrite_foreign(tmp_path / "sim" / "flight.mcap", foreign)
    seen = run_cli("inspect", str(foreign))
    assert seen.returncode == 0, seen.stderr
    assert f"Photos: {n} (seq {SEQ_OFFSET}..{SEQ_OFFSET + n - 1}), {n} with pose prior, " \
           f"{n} decode" in seen.stdout
    results = {}
    for name, log in (("own", tmp_path / "sim" / "flight.mcap"), ("foreign", foreign)):
        rc, lines = run_cli_timed("process", str(log), "-o", str(tmp_path / name),
                                  "--no-dense-surface", timeout=1200)
        assert rc == 0, f"{name}: " + "\n".join(text for _, text in lines[-20:])
        results[name] = json.loads((tmp_path / name / "reconstruction.json").read_text())
        # issue 14: no stage silent for more than 10 s (a heartbeat says what still runs)
        gaps = [(b[0] - a[0], a[1]) for a, b in pairwise(lines)]
        assert max(g for g, _ in gaps) <= SILENCE_LIMIT_S, max(gaps)
    own, other = results["own"], results["foreign"]
    assert sorted(c["seq"] for c in other["cameras"]) == [
        c["seq"] + SEQ_OFFSET for c in own["cameras"]]
    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    assert score(own, truth).found == len(truth["wires"])  # something to compare
    assert len(other["wires"]) == len(own["wires"])
    for apart in (wire_distances_m(own, other), wire_distances_m(other, own)):
        assert max(apart.values()) <= SAME_WIRES_M, apart
