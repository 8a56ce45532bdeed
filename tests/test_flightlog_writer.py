"""The writer never blocks its caller, flushes on time, and reports what it cannot take."""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import pytest
from conftest import CAL, T0_NS, capture_record, jpeg

from capture.errors import WriterClosed, WriterError, WriterQueueFull
from capture.flightlog import FlightLog, FlightLogWriter


class GatedStream(io.BytesIO):
    """A stream whose writes wait until ``gate`` is set: a disk that stalls."""

    def __init__(self) -> None:
        super().__init__()
        self.gate = threading.Event()
        self.gate.set()

    def write(self, data) -> int:  # type: ignore[override]
        self.gate.wait()
        return super().write(data)

    def close(self) -> None:  # keep the bytes readable after the writer finishes
        pass


def test_full_queue_is_refused_at_once_and_recorded(tmp_path: Path) -> None:
    stream = GatedStream()
    w = FlightLogWriter(stream, queue_size=4, fsync=False).open()
    w.write_calibration(CAL, T0_NS)
    stream.gate.clear()  # the disk stalls
    time.sleep(0.05)
    refused = 0
    t = time.monotonic()
    for i in range(40):
        try:
            w.write_mavlink("ATTITUDE", {"roll": 0.0, "i": i}, sysid=1, compid=1)
        except WriterQueueFull:
            refused += 1
    assert time.monotonic() - t < 0.5, "the caller must never wait on the disk"
    assert refused >= 30 and w.stats.dropped == refused
    stream.gate.set()
    w.close()
    path = tmp_path / "out.mcap"
    path.write_bytes(stream.getvalue())
    log = FlightLog.open(path, require=())
    assert log.topics["/mavlink/ATTITUDE"].count == 40 - refused
    texts = [e.data.message for e in log.events]
    assert any("queue was full" in m and str(refused) in m for m in texts), texts


def test_idle_writer_flushes_within_a_second(tmp_path: Path) -> None:
    path = tmp_path / "idle.mcap"
    w = FlightLogWriter(path, flush_interval_s=0.5).open()
    w.write_calibration(CAL, T0_NS)
    for i in range(5):
        w.write_mavlink("HEARTBEAT", {"type": 1, "i": i}, sysid=1, compid=1)
    time.sleep(1.2)
    # read the file as it is on disk now, before close: a crash here keeps these
    log = FlightLog.open(path, require=())
    assert log.recovery is not None
    assert log.topics["/mavlink/HEARTBEAT"].count == 5
    w.close()
    assert FlightLog.open(path, require=()).recovery is None


def test_photo_receipt_fires_once_on_disk(tmp_path: Path) -> None:
    path = tmp_path / "receipt.mcap"
    with FlightLogWriter(path, flush_interval_s=60) as w:
        w.write_calibration(CAL, T0_NS)
        receipt = w.write_photo(jpeg(0), capture_record(0, T0_NS), seq=0, stamp_ns=T0_NS)
        assert receipt.wait(5.0)
        log = FlightLog.open(path)  # the photo is on disk although nothing else flushed
        assert [p.seq for p in log.photos] == [0] and log.captures[0].seq == 0


def test_closed_writer_refuses(tmp_path: Path) -> None:
    w = FlightLogWriter(tmp_path / "x.mcap").open()
    w.close()
    w.close()  # idempotent
    with pytest.raises(WriterClosed):
        w.write_event("info", "late")


def test_exception_in_with_block_still_finishes(tmp_path: Path) -> None:
    path = tmp_path / "exc.mcap"
    with pytest.raises(RuntimeError):
        with FlightLogWriter(path) as w:
            w.write_calibration(CAL, T0_NS)
            w.write_photo(jpeg(0), capture_record(0, T0_NS), seq=0, stamp_ns=T0_NS)
            raise RuntimeError("camera fell off")
    assert FlightLog.open(path).recovery is None


def test_capture_record_must_match_photo(tmp_path: Path) -> None:
    with FlightLogWriter(tmp_path / "m.mcap") as w:
        with pytest.raises(ValueError):
            w.write_photo(jpeg(0), capture_record(1, T0_NS), seq=0, stamp_ns=T0_NS)


@pytest.fixture
def tiny_disk(tmpfs) -> Path:
    return tmpfs("1m")


def test_full_disk_keeps_every_photo_reported_written(tiny_disk: Path) -> None:
    path = tiny_disk / "full.mcap"
    w = FlightLogWriter(path).open()
    w.write_calibration(CAL, T0_NS)
    receipts = {}
    for seq in range(100):  # ~35 kB a photo: far more than 1 MiB
        stamp = T0_NS + seq * 10**8
        try:
            receipts[seq] = w.write_photo(jpeg(seq), capture_record(seq, stamp), seq=seq,
                                          stamp_ns=stamp)
        except WriterClosed:
            break
        time.sleep(0.005)
    with pytest.raises(WriterError, match="No space left"):
        w.close()
    assert isinstance(w.failure, OSError)
    written = []
    for seq, r in receipts.items():
        try:
            if r.wait(5):
                written.append(seq)
        except WriterError:
            pass
    assert len(written) >= 10
    log = FlightLog.open(path)
    assert log.recovery is not None
    kept = {p.seq for p in log.iter_photos()}
    assert set(written) <= kept
