"""Each kind of bad file gives its own typed error, and `inspect` one line and exit 2."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import CAL, T0_NS, capture_record, jpeg, run_cli, write_full_log
from mcap.writer import Writer

from capture import errors
from capture.flightlog import FlightLog, FlightLogWriter


def raw_mcap(path: Path, flight: dict[str, str] | None) -> None:
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        if flight is not None:
            w.add_metadata("flight", flight)
        w.finish()


def make_not_mcap(p: Path) -> None:
    p.write_text("lat,lon\n43.7,10.4\n")


def make_empty(p: Path) -> None:
    p.write_bytes(b"")


def make_truncated_header(p: Path) -> None:
    write_full_log(p.with_suffix(".full"))
    p.write_bytes(p.with_suffix(".full").read_bytes()[:14])


def make_magic_only(p: Path) -> None:
    p.write_bytes(b"\x89MCA")


def make_no_flight_record(p: Path) -> None:
    raw_mcap(p, None)


def make_wrong_format(p: Path) -> None:
    raw_mcap(p, {"format": "somebody-else", "version": "1"})


def make_wrong_version(p: Path) -> None:
    raw_mcap(p, {"format": "wirescan-flightlog", "version": "2"})


def make_missing_topic(p: Path) -> None:
    with FlightLogWriter(p) as w:
        w.write_calibration(CAL, T0_NS)


CASES = [
    (make_not_mcap, errors.NotMcapError, "not an MCAP file"),
    (make_empty, errors.EmptyLogError, "empty"),
    (make_truncated_header, errors.TruncatedHeaderError, "header"),
    (make_magic_only, errors.TruncatedHeaderError, "header"),
    (make_no_flight_record, errors.WrongFormatError, "not a wirescan flight log"),
    (make_wrong_format, errors.WrongFormatError, "somebody-else"),
    (make_wrong_version, errors.UnsupportedVersionError, "version 2"),
    (make_missing_topic, errors.MissingTopicError, "/camera/image"),
]


@pytest.mark.parametrize("make,error,words", CASES, ids=[c[0].__name__ for c in CASES])
def test_bad_file_typed_error(tmp_path: Path, make, error, words) -> None:
    path = tmp_path / "bad.mcap"
    make(path)
    with pytest.raises(error) as info:
        FlightLog.open(path)
    assert words in str(info.value)
    assert str(path) in str(info.value)
    # every one of them is a FlightLogError, and so a WirescanError
    assert isinstance(info.value, errors.FlightLogError)


@pytest.mark.parametrize("make,error,words", CASES, ids=[c[0].__name__ for c in CASES])
def test_inspect_bad_file_one_line(tmp_path: Path, make, error, words) -> None:
    path = tmp_path / "bad.mcap"
    make(path)
    result = run_cli("inspect", str(path))
    assert result.returncode == 2
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("wirescan: error:") and words in lines[0]
    assert "Traceback" not in result.stderr


def test_missing_path_and_directory(tmp_path: Path) -> None:
    with pytest.raises(errors.LogNotFoundError, match="no such file"):
        FlightLog.open(tmp_path / "nope.mcap")
    with pytest.raises(errors.LogNotFoundError, match="directory"):
        FlightLog.open(tmp_path)
    result = run_cli("inspect", str(tmp_path / "nope.mcap"))
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1


def test_photo_without_capture_is_a_warning(tmp_path: Path) -> None:
    path = tmp_path / "nocap.mcap"
    with FlightLogWriter(path) as w:
        w.write_calibration(CAL, T0_NS)
        w.write_photo(jpeg(0), capture_record(0, T0_NS), seq=0, stamp_ns=T0_NS)
        w.write_photo(jpeg(1), None, seq=1, stamp_ns=T0_NS + 10**9)
    log = FlightLog.open(path)
    assert "photo seq 1 has no capture record: no pose prior" in log.warnings
    photos = list(log.iter_photos())
    assert photos[1].capture is None and photos[0].capture is not None
    result = run_cli("inspect", str(path))
    assert result.returncode == 0
    assert "photo seq 1 has no capture record" in result.stdout


def test_undecodable_image(tmp_path: Path) -> None:
    path = tmp_path / "garbage.mcap"
    with FlightLogWriter(path) as w:
        w.write_calibration(CAL, T0_NS)
        w.write_photo(b"\xff\xd8 this is not really a jpeg", capture_record(4, T0_NS), seq=4,
                      stamp_ns=T0_NS)
    log = FlightLog.open(path)
    photo = next(log.iter_photos())
    with pytest.raises(errors.UndecodableImageError, match="photo seq 4") as info:
        photo.decode()
    assert info.value.seq == 4
    result = run_cli("inspect", str(path))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "does not decode as jpeg" in result.stderr and "Traceback" not in result.stderr
