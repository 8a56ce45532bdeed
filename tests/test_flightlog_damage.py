"""Damaged bytes in the middle of a log: every photo whose own chunk is whole is kept.

A photo is *damaged* when the flipped bit lies inside the chunk record that
holds it (the writer gives every photo a chunk of its own); every other photo
must come back byte for byte with its capture record. Metadata hit by a flip
is reported and its values are not used; damage is never reported as a cut.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest
from conftest import MOUNT, ORIGIN, run_cli, write_full_log
from mcap.data_stream import ReadDataStream
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

from capture.errors import DamagedLogError, DamagedMetadataError, MissingTopicError
from capture.flightlog import FlightLog, contract

PHOTOS = 8
FLIPS = 200


def photo_chunks(path: Path) -> dict[int, tuple[int, int]]:
    """seq -> byte range of the chunk record holding that photo (mcap's own reader)."""
    out: dict[int, tuple[int, int]] = {}
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        assert summary is not None
        image_ids = {c.id for c in summary.channels.values() if c.topic == contract.TOPIC_IMAGE}
        for ci in summary.chunk_indexes:
            f.seek(ci.chunk_start_offset + 9)
            chunk = Chunk.read(ReadDataStream(f))
            for rec in breakup_chunk(chunk, validate_crc=True):
                if isinstance(rec, Message) and rec.channel_id in image_ids:
                    out[rec.sequence] = (ci.chunk_start_offset,
                                         ci.chunk_start_offset + ci.chunk_length)
    return out


def metadata_ranges(path: Path) -> dict[str, tuple[int, int]]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return {m.name: (m.offset, m.offset + m.length) for m in summary.metadata_indexes
            if m.name != contract.META_CHANNEL}


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, dict]:
    path = tmp_path_factory.mktemp("damage") / "whole.mcap"
    write_full_log(path, photos=PHOTOS)
    log = FlightLog.open(path)
    photos = {p.seq: (p.data, p.capture) for p in log.iter_photos()}
    assert len(photos) == PHOTOS and log.recovery is None
    return path, photos, photo_chunks(path)


def flipped(data: bytes, bit: int) -> bytes:
    out = bytearray(data)
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


def check_flip(log: FlightLog, photos: dict, chunks: dict, offset: int) -> tuple[int, bool]:
    """Assert what must hold after one flip at ``offset``; (undamaged photos lost, hit a photo)."""
    got = {p.seq: p for p in log.iter_photos()}
    hit = {seq for seq, (a, b) in chunks.items() if a <= offset < b}
    for seq, p in got.items():  # never a wrong photo or prior, damaged or not
        assert (p.data, p.capture) == photos[seq], f"photo {seq} changed (flip at {offset})"
    lost = [seq for seq in photos if seq not in got and seq not in hit]
    if hit and not (hit <= set(got)):
        r = log.recovery
        assert r is not None and r.damaged, f"photo lost silently (flip at {offset})"
        assert r.photos_lost in (None, len(hit - set(got)))
    return len(lost), bool(hit)


def check_metadata(log: FlightLog, meta: dict[str, tuple[int, int]], offset: int) -> None:
    """Metadata hit by the flip is reported, never used; the rest is read as written."""
    expected = {contract.META_ORIGIN: ORIGIN, contract.META_CAMERA_MOUNT: MOUNT}
    for name, value in expected.items():
        a, b = meta[name]
        prop = contract.META_ORIGIN if name == contract.META_ORIGIN else "camera_mount"
        if a <= offset < b:
            assert name in log.metadata_problems, f"{name} flip at {offset} not reported"
            with pytest.raises(DamagedMetadataError):
                getattr(log, prop)
        else:
            assert getattr(log, prop) == value
    a, b = meta[contract.META_FLIGHT]
    if a <= offset < b:
        assert contract.META_FLIGHT in log.metadata_problems
    else:
        assert log.flight["format"] == contract.FORMAT


def test_200_bit_flips_on_a_finished_log(tmp_path: Path, whole) -> None:
    """The summary is intact (or the flip is in it): no undamaged photo is ever lost."""
    path, photos, chunks = whole
    data = path.read_bytes()
    meta = metadata_ranges(path)
    rng = random.Random(10)
    damaged_path = tmp_path / "flipped.mcap"
    lost_total = hits = reported = 0
    for _ in range(FLIPS):
        bit = rng.randrange(len(data) * 8)
        offset = bit // 8
        damaged_path.write_bytes(flipped(data, bit))
        try:
            log = FlightLog.open(damaged_path)
        except DamagedMetadataError as exc:  # only the flight record's format/version
            a, b = meta[contract.META_FLIGHT]
            assert a <= offset < b, exc
            continue
        lost, hit = check_flip(log, photos, chunks, offset)
        lost_total += lost
        hits += hit
        check_metadata(log, meta, offset)
        if log.recovery is not None:
            assert not log.recovery.cut, f"flip at {offset} reported as a cut"
            reported += 1
    assert lost_total == 0
    assert hits > 100  # most of the file is photos: the test did hit them
    assert reported > 150  # a flip almost always shows (CRCs, checksums)


def test_200_bit_flips_on_a_cut_log(tmp_path: Path, whole) -> None:
    """No summary (writer killed): at most the flipped chunk's photo is lost, beyond the cut."""
    path, photos, chunks = whole
    last_chunk_end = chunks[PHOTOS - 2][1]
    data = path.read_bytes()[: last_chunk_end + 2000]  # cut inside the last photo's chunk
    kept_photos = {s: v for s, v in photos.items() if chunks[s][1] <= len(data)}
    assert len(kept_photos) == PHOTOS - 1
    rng = random.Random(15)
    damaged_path = tmp_path / "cut_flipped.mcap"
    worst = 0
    for _ in range(FLIPS):
        bit = rng.randrange(len(data) * 8)
        offset = bit // 8
        damaged_path.write_bytes(flipped(data, bit))
        try:
            log = FlightLog.open(damaged_path)
        except (DamagedMetadataError, MissingTopicError) as exc:
            pytest.fail(f"flip at {offset}: {exc}")
        lost, _ = check_flip(log, kept_photos, chunks, offset)
        worst = max(worst, lost)
        r = log.recovery
        assert r is not None and r.cut
        if r.damaged:
            assert r.kind == "damaged and cut"
    assert worst == 0  # not even the one chunk the issue allows


def test_a_damaged_photo_chunk_loses_that_photo_only_and_says_so(tmp_path: Path, whole) -> None:
    path, _, chunks = whole
    a, b = chunks[3]
    data = flipped(path.read_bytes(), ((a + b) // 2) * 8)
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(data)
    log = FlightLog.open(bad)
    assert sorted(p.seq for p in log.iter_photos()) == [s for s in range(PHOTOS) if s != 3]
    r = log.recovery
    assert r is not None and r.kind == "damaged" and not r.cut
    assert r.photos_lost == 1 and r.lost_seqs == (3,)
    assert r.summary == "intact"
    assert any("file is damaged" in w and "seq 3" in w for w in log.warnings)
    out = run_cli("inspect", str(bad))
    assert out.returncode == 0, out.stderr
    assert "DAMAGED" in out.stdout and "CUT" not in out.stdout
    assert "photo seq 3" in out.stdout or "seq 3" in out.stdout


def test_damaged_chunk_header_is_read_around(tmp_path: Path, whole) -> None:
    """A flip in a chunk's record type or length: the chunk is read by its own lengths."""
    path, _, chunks = whole
    a, _ = chunks[2]
    for bit in (a * 8 + 7, (a + 1) * 8 + 3):  # opcode 0x06 -> 0x86; the length's low byte
        bad = tmp_path / f"hdr{bit}.mcap"
        bad.write_bytes(flipped(path.read_bytes(), bit))
        log = FlightLog.open(bad)
        assert len(list(log.iter_photos())) == PHOTOS
        assert log.recovery is not None and log.recovery.photos_lost == 0
        assert all(d.repaired for d in log.recovery.damage)


def test_without_summary_a_lost_channel_record_is_taken_from_its_metadata(tmp_path: Path,
                                                                          whole) -> None:
    """The first photo's chunk holds /camera/image's Channel record; damaged in a cut file,
    the later photos are still read (their channel comes from wirescan.channel)."""
    path, _, chunks = whole
    a, b = chunks[0]
    data = flipped(path.read_bytes()[: chunks[PHOTOS - 1][0]], ((a + b) // 2) * 8)
    bad = tmp_path / "nochannel.mcap"
    bad.write_bytes(data)
    log = FlightLog.open(bad)
    assert sorted(p.seq for p in log.iter_photos()) == list(range(1, PHOTOS - 1))
    assert log.recovery is not None and log.recovery.kind == "damaged and cut"
    assert log.recovery.lost_seqs == (0,) or log.recovery.photos_lost is None


def test_flipped_origin_digit_is_reported_by_inspect(tmp_path: Path, whole) -> None:
    """A pilot must not leave the field with a log whose georeference is silently wrong:
    inspect prints its summary, says the origin cannot be trusted, and exits 2."""
    path, _, _ = whole
    data = path.read_bytes()
    a, b = metadata_ranges(path)[contract.META_ORIGIN]
    at = data.index(b"43.7201", a, b) + 1  # "43.7201" -> "47.7201": 4 degrees off
    bad = tmp_path / "origin.mcap"
    bad.write_bytes(flipped(data, at * 8 + 2))
    log = FlightLog.open(bad)
    with pytest.raises(DamagedMetadataError, match="origin"):
        _ = log.origin
    assert len(list(log.iter_photos())) == PHOTOS
    out = run_cli("inspect", str(bad))
    assert out.returncode == 2
    assert "Photos: 8" in out.stdout and "DAMAGED" in out.stdout
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "origin" in lines[0] and "Traceback" not in out.stderr


def test_foreign_metadata_without_checksum_still_reads(tmp_path: Path) -> None:
    """The checksum is wirescan's addition: a file whose writer has none is read as before
    (test_flightlog_independent writes one); a record that lost its key is caught."""
    assert contract.metadata_problem("origin", {"lat_deg": "1", "lon_deg": "2", "alt_m": "3"},
                                     declared=False) is None
    good = contract.with_checksum("origin", {"lat_deg": "1", "lon_deg": "2", "alt_m": "3"})
    assert contract.metadata_problem("origin", good, declared=True) is None
    renamed = {("crc33" if k == "crc32" else k): v for k, v in good.items()}
    assert contract.metadata_problem("origin", renamed, declared=False) is not None
    missing = {k: v for k, v in good.items() if k != "crc32"}
    assert contract.metadata_problem("origin", missing, declared=True) is not None
    assert contract.metadata_problem("origin", {**good, "lat_deg": "5"}, declared=False)


def test_cut_and_damaged_are_told_apart(tmp_path: Path, whole) -> None:
    path, _, chunks = whole
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: chunks[5][0] + 100])
    r = FlightLog.open(cut).recovery
    assert r is not None and r.kind == "cut" and r.damage == ()
    out = run_cli("inspect", "--json", str(cut))
    rec = json.loads(out.stdout)["recovery"]
    assert rec["kind"] == "cut" and rec["cut"] is True and rec["damaged"] is False


def test_origin_without_checksum_is_checked_against_the_geotags(tmp_path: Path) -> None:
    """A writer that writes no checksum: a digit flipped in its origin is still caught when
    the capture records carry geotags (the photos land 4 degrees away from them)."""
    from mcap.writer import Writer

    from capture.geo import EnuFrame

    true = EnuFrame(43.7201, 10.4011, 12.0)

    def write(path: Path, lat: str) -> None:
        with open(path, "wb") as f:
            w = Writer(f)
            w.start(profile="", library="other")
            w.add_metadata("flight", {"format": "wirescan-flightlog", "version": "1"})
            w.add_metadata("origin", {"lat_deg": lat, "lon_deg": "10.4011", "alt_m": "12.0"})
            from test_flightlog_independent import CameraCalibration, build_file_descriptor_set
            cal_s = w.register_schema("foxglove.CameraCalibration", "protobuf",
                                      build_file_descriptor_set(CameraCalibration)
                                      .SerializeToString())
            cal_c = w.register_channel("/camera/calibration", "protobuf", cal_s)
            cal = CameraCalibration(width=80, height=60, K=[70, 0, 40, 0, 70, 30, 0, 0, 1])
            w.add_message(cal_c, log_time=1, publish_time=1, data=cal.SerializeToString())
            img_s = w.register_schema("foxglove.CompressedImage", "jsonschema", b"{}")
            img_c = w.register_channel("/camera/image", "json", img_s)
            cap_s = w.register_schema("wirescan.Capture", "jsonschema", b"{}")
            cap_c = w.register_channel("/camera/capture", "json", cap_s)
            for seq in range(3):
                pos = [20.0 * seq, 5.0, 30.0]
                lat_deg, lon_deg, alt_m = true.to_geodetic(pos)
                t = 10**18 + seq * 10**9
                img = {"timestamp": {"sec": t // 10**9, "nsec": 0}, "format": "jpeg",
                       "data": "/9j/"}
                w.add_message(img_c, log_time=t, publish_time=t, sequence=seq,
                              data=json.dumps(img).encode())
                cap = {"seq": seq, "stamp_ns": t, "position_enu_m": pos,
                       "q_enu_camera_xyzw": [0, 0, 0, 1], "lat_deg": lat_deg,
                       "lon_deg": lon_deg, "alt_m": alt_m}
                w.add_message(cap_c, log_time=t, publish_time=t, sequence=seq,
                              data=json.dumps(cap).encode())
            w.finish()

    good, bad = tmp_path / "good.mcap", tmp_path / "bad.mcap"
    write(good, "43.7201")
    write(bad, "47.7201")  # '3' -> '7': one flipped bit
    assert FlightLog.open(good).origin is not None
    log = FlightLog.open(bad)
    with pytest.raises(DamagedMetadataError, match="geotags"):
        _ = log.origin


@pytest.mark.parametrize("cut", [False, True])
def test_zeroed_sectors_lose_only_the_chunks_they_touch(tmp_path: Path, whole, cut: bool) -> None:
    """A bad 4 KiB sector read back as zeros (what a failing card does) at 40 places:
    only photos whose chunk overlaps the sector are lost, with or without the summary."""
    path, photos, chunks = whole
    data = path.read_bytes()
    if cut:
        data = data[: chunks[PHOTOS - 1][0] + 3000]
        photos = {s: v for s, v in photos.items() if chunks[s][1] <= len(data)}
    rng = random.Random(4)
    bad = tmp_path / "sector.mcap"
    for k in range(40):
        start = 0 if k == 0 else rng.randrange(0, len(data) - 4096) // 4096 * 4096
        bad.write_bytes(data[:start] + bytes(4096) + data[start + 4096:])
        try:
            log = FlightLog.open(bad)
        except (DamagedMetadataError, DamagedLogError):  # the first sector: magic, flight
            assert start < metadata_ranges(path)[contract.META_FLIGHT][1]
            continue
        got = {p.seq: (p.data, p.capture) for p in log.iter_photos()}
        touched = {s for s, (a, b) in chunks.items() if a < start + 4096 and start < b}
        assert all(v == photos[s] for s, v in got.items())
        assert set(photos) - touched <= set(got), f"sector at {start}"


@pytest.mark.parametrize("byte", [0, 1, 12])  # record type, length, inside the name
def test_unparseable_origin_record_in_a_cut_log_is_not_taken_as_missing(tmp_path: Path, whole,
                                                                        byte: int) -> None:
    """No summary to name it: the record that cannot be parsed may have been the origin,
    so the origin is not trusted as absent either."""
    path, _, chunks = whole
    a, _ = metadata_ranges(path)[contract.META_ORIGIN]
    data = flipped(path.read_bytes()[: chunks[4][0]], (a + byte) * 8 + 6)
    bad = tmp_path / "origin_cut.mcap"
    bad.write_bytes(data)
    log = FlightLog.open(bad)
    with pytest.raises(DamagedMetadataError, match="origin"):
        _ = log.origin
    assert log.camera_mount == MOUNT
