"""Everything the writer takes comes back from the reader, unchanged."""

from __future__ import annotations

from pathlib import Path

from conftest import CAL, MOUNT, ORIGIN, T0_NS, capture_record, jpeg, write_full_log
from mcap.reader import make_reader

from capture.flightlog import FlightLog, contract


def test_metadata_round_trip(full_log: Path) -> None:
    log = FlightLog.open(full_log)
    assert log.flight["format"] == "wirescan-flightlog"
    assert log.flight["version"] == "1"
    assert log.flight["vehicle"] == "test vehicle sysid 1"
    assert log.flight["camera"] == "test cam"
    assert log.flight["writer"].startswith("wirescan")
    assert log.flight["started_utc"].endswith("+00:00")
    assert log.origin == ORIGIN
    assert log.camera_mount == MOUNT
    assert log.calibrations == [CAL.__class__(**{**CAL.__dict__, "stamp_ns": T0_NS})]
    assert log.recovery is None
    assert log.warnings == []


def test_every_topic_round_trips(full_log: Path) -> None:
    log = FlightLog.open(full_log)
    counts = {t: info.count for t, info in log.topics.items()}
    assert counts == {
        # the calibration: once at the start, and a copy in each photo's chunk
        contract.TOPIC_CALIBRATION: 1 + 3, contract.TOPIC_IMAGE: 3, contract.TOPIC_CAPTURE: 3,
        contract.TOPIC_CAMERA_POSE: 3, contract.TOPIC_FIX: 3, contract.TOPIC_VEHICLE_POSE: 30,
        "/mavlink/ATTITUDE": 30, contract.TOPIC_EVENT: 1,
        # body -> camera once, enu -> body with each vehicle pose and each photo
        contract.TOPIC_TF: 1 + 30 + 3,
    }
    schemas = {t: info.schema_name for t, info in log.topics.items()}
    assert schemas[contract.TOPIC_IMAGE] == "foxglove.CompressedImage"
    assert schemas[contract.TOPIC_CAPTURE] == "wirescan.Capture"
    assert schemas["/mavlink/ATTITUDE"] == "mavlink.ATTITUDE"
    by_topic: dict[str, list] = {}
    for m in log.messages():
        by_topic.setdefault(m.topic, []).append(m)
    att = by_topic["/mavlink/ATTITUDE"][3]
    assert att.data == {"time_boot_ms": att.data["time_boot_ms"], "roll": 0.03, "pitch": -0.02,
                        "yaw": 1.5, "_sysid": 1, "_compid": 1}
    fix = by_topic[contract.TOPIC_FIX][0].data
    assert (fix.latitude, fix.longitude, fix.altitude) == (43.7201, 10.4011, 45.2)
    assert list(fix.position_covariance) == [2.25, 0, 0, 0, 2.25, 0, 0, 0, 9.0]
    pose = by_topic[contract.TOPIC_CAMERA_POSE][2].data
    assert pose.frame_id == "enu"
    assert (pose.pose.position.x, pose.pose.orientation.w) == (2.0, -0.5)
    vpose = by_topic[contract.TOPIC_VEHICLE_POSE][0].data
    assert vpose.pose.position.z == 30.0
    event = by_topic[contract.TOPIC_EVENT][0].data
    assert (event.level, event.message) == (3, "disk below 1 GB")
    assert log.events[0].data.message == "disk below 1 GB"


def test_photos_join_their_capture_records(full_log: Path) -> None:
    log = FlightLog.open(full_log)
    photos = list(log.iter_photos())
    assert [p.seq for p in photos] == [0, 1, 2]
    for p in photos:
        assert p.data == jpeg(p.seq)
        assert p.format == "jpeg"
        assert p.capture == capture_record(p.seq, p.stamp_ns)
        assert p.capture.extra == {"exposure_s": 0.002}
        assert p.decode().shape == (240, 320, 3)
        assert p.stamp_ns == T0_NS + p.seq * 1_000_000_000 + 500_000_000


def test_image_messages_follow_the_contract(full_log: Path) -> None:
    """Checked with the mcap package's own reader: sequence, times, frame, summary."""
    with open(full_log, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 74 + 34 + 3  # + /tf, + calibration copies
        assert reader.get_header().profile == ""
        for schema, channel, message in reader.iter_messages(topics=[contract.TOPIC_IMAGE]):
            assert schema.encoding == "protobuf"
            assert message.publish_time == T0_NS + message.sequence * 10**9 + 500_000_000
            assert message.log_time == message.publish_time + 20_000_000
        chunks = {c.compression for c in summary.chunk_indexes}
        assert chunks == {"zstd"}


def test_lz4_compression_reads_back(tmp_path: Path) -> None:
    from capture.flightlog import FlightLogWriter

    path = tmp_path / "lz4.mcap"
    with FlightLogWriter(path, compression="lz4") as w:
        w.write_calibration(CAL, T0_NS)
        w.write_photo(jpeg(0), capture_record(0, T0_NS), seq=0, stamp_ns=T0_NS)
    log = FlightLog.open(path)
    assert [p.capture.seq for p in log.iter_photos()] == [0]


def test_big_log_streams_photos(tmp_path: Path) -> None:
    path = tmp_path / "many.mcap"
    write_full_log(path, photos=12)
    log = FlightLog.open(path)
    assert len(log.photos) == 12
    it = log.iter_photos()
    first = next(it)
    assert first.seq == 0 and len(log.photos) == 12
    assert sum(1 for _ in it) == 11
