"""Reader of wirescan flight logs (contract v1), whoever wrote them.

``FlightLog.open(path)`` makes one streaming pass over the file: it checks the
format, keeps the metadata, calibrations, capture records, events and the
timing of every topic, and remembers only a reference to each photo. Photos
are then streamed one at a time with :meth:`FlightLog.iter_photos`, so a log of
any size fits in memory. A file whose writer was killed is read up to its last
complete record and :attr:`FlightLog.recovery` says so.
"""

from __future__ import annotations

import json
import logging
import os
from array import array
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from mcap.records import Channel, Message, Metadata, Schema
from mcap_protobuf.decoder import DecoderFactory

from ..errors import (
    LogNotFoundError,
    MissingTopicError,
    UndecodableImageError,
    UnsupportedVersionError,
    WrongFormatError,
)
from . import contract, foxglove
from .records import Calibration, CameraMount, CaptureRecord, LogMessage, Origin
from .scan import ScanEnd, scan

log = logging.getLogger(__name__)


@dataclass
class TopicInfo:
    """One topic's schema and the times of its messages (log time, ns)."""

    topic: str
    schema_name: str
    message_encoding: str
    log_times_ns: array = field(default_factory=lambda: array("q"))

    @property
    def count(self) -> int:
        return len(self.log_times_ns)

    @property
    def first_ns(self) -> int | None:
        return min(self.log_times_ns) if self.log_times_ns else None

    @property
    def last_ns(self) -> int | None:
        return max(self.log_times_ns) if self.log_times_ns else None

    def mean_rate_hz(self) -> float | None:
        if self.count < 2:
            return None
        span = (self.last_ns - self.first_ns) / 1e9  # type: ignore[operator]
        return (self.count - 1) / span if span > 0 else None


@dataclass(frozen=True)
class Recovery:
    """What a reader could keep of a file that was cut (writer killed, disk full)."""

    reason: str
    file_bytes: int
    kept_bytes: int
    last_message_ns: int | None
    approx_lost_s: float | None

    @property
    def lost_bytes(self) -> int:
        return self.file_bytes - self.kept_bytes


@dataclass(frozen=True)
class PhotoRef:
    seq: int
    stamp_ns: int
    format: str
    size_bytes: int


@dataclass(frozen=True)
class Photo:
    """One photo with its pose prior (``capture`` is None where the log has none)."""

    seq: int
    stamp_ns: int
    format: str
    data: bytes
    capture: CaptureRecord | None
    log_path: str = ""

    def decode(self, flags: int = cv2.IMREAD_COLOR) -> np.ndarray:
        """The image as a numpy array (BGR by default); a typed error if it does not decode."""
        buf = np.frombuffer(self.data, dtype=np.uint8)
        img = cv2.imdecode(buf, flags) if buf.size else None
        if img is None:
            raise UndecodableImageError(
                self.log_path,
                self.seq,
                f"photo seq {self.seq} ({len(self.data)} bytes) does not decode as {self.format}",
            )
        return img


class FlightLog:
    """An opened flight log. Build it with :meth:`open`."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.metadata: dict[str, dict[str, str]] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.calibrations: list[Calibration] = []
        self.captures: list[CaptureRecord] = []
        self.photos: list[PhotoRef] = []
        self.events: list[LogMessage] = []
        self.warnings: list[str] = []
        self.recovery: Recovery | None = None
        self.library = ""
        self._captures_by_key: dict[tuple[int, int], CaptureRecord] = {}

    # ------------------------------------------------------------------ opening
    @classmethod
    def open(cls, path: str | os.PathLike[str], *, require: Iterable[str] = contract.REQUIRED_TOPICS
             ) -> FlightLog:
        path = os.fspath(path)
        if not os.path.exists(path):
            raise LogNotFoundError(path, "no such file")
        if os.path.isdir(path):
            raise LogNotFoundError(path, "is a directory, not a flight log (.mcap) file")
        if not os.access(path, os.R_OK):
            raise LogNotFoundError(path, "not readable (permission denied)")
        flight = cls(path)
        flight._index()
        flight._check_format()
        for topic in require:
            if topic not in flight.topics or flight.topics[topic].count == 0:
                cut = " (the file was cut before any arrived)" if flight.recovery else ""
                raise MissingTopicError(path, topic, f"no {topic} messages{cut}: "
                                        "this log holds nothing wirescan can process")
        flight._join_and_warn()
        return flight

    def _index(self) -> None:
        end = ScanEnd()
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        decoders = _Decoders()
        last_ns: int | None = None
        for record in scan(self.path, end):
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None:
                    continue
                info = self.topics[channel.topic]
                info.log_times_ns.append(record.log_time)
                last_ns = record.log_time if last_ns is None else max(last_ns, record.log_time)
                self._take(channel, schemas.get(channel.schema_id), record, decoders)
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
                if record.topic not in self.topics:
                    schema = schemas.get(record.schema_id)
                    self.topics[record.topic] = TopicInfo(
                        record.topic, schema.name if schema else "", record.message_encoding)
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
            elif hasattr(record, "library"):
                self.library = record.library  # type: ignore[attr-defined]
        if end.cut:
            self.recovery = _recovery(end, self.topics, last_ns)

    def _take(self, channel: Channel, schema: Schema | None, record: Message,
              decoders: _Decoders) -> None:
        topic = channel.topic
        if topic == contract.TOPIC_IMAGE:
            msg = decoders.decode(channel, schema, record.data)
            stamp = foxglove.stamp_ns(msg.timestamp) if msg.HasField("timestamp") else \
                record.publish_time
            self.photos.append(PhotoRef(record.sequence, stamp, msg.format, len(msg.data)))
        elif topic == contract.TOPIC_CAPTURE:
            try:
                self.captures.append(CaptureRecord.from_json(json.loads(record.data)))
            except (ValueError, KeyError, TypeError) as exc:
                self.warnings.append(f"a {topic} record could not be read ({exc}); skipped")
        elif topic == contract.TOPIC_CALIBRATION:
            self.calibrations.append(
                foxglove.calibration_from_message(decoders.decode(channel, schema, record.data)))
        elif topic == contract.TOPIC_EVENT:
            self.events.append(_log_message(channel, schema, record, decoders))

    def _check_format(self) -> None:
        flight = self.metadata.get(contract.META_FLIGHT)
        if flight is None:
            raise WrongFormatError(self.path, "an MCAP file but not a wirescan flight log "
                                   "(no 'flight' metadata record)")
        fmt = flight.get("format", "")
        if fmt != contract.FORMAT:
            raise WrongFormatError(self.path, f"flight.format is {fmt!r}, "
                                   f"expected {contract.FORMAT!r}")
        version = flight.get("version", "")
        try:
            major = int(version.split(".")[0])
        except ValueError:
            raise UnsupportedVersionError(self.path, f"flight.version {version!r} is not a "
                                          "version number") from None
        if major != contract.MAJOR_VERSION:
            raise UnsupportedVersionError(
                self.path, f"flight log version {version} is not supported by this wirescan "
                f"(it reads version {contract.MAJOR_VERSION}); update wirescan")

    def _join_and_warn(self) -> None:
        self._captures_by_key = {(c.seq, c.stamp_ns): c for c in self.captures}
        photo_keys = {(p.seq, p.stamp_ns) for p in self.photos}
        for p in self.photos:
            if (p.seq, p.stamp_ns) not in self._captures_by_key:
                self.warnings.append(f"photo seq {p.seq} has no capture record: no pose prior")
        lost = [c.seq for c in self.captures if (c.seq, c.stamp_ns) not in photo_keys]
        if lost:
            self.warnings.append(f"capture records without a photo (seq {_ranges(lost)})")
        if contract.META_ORIGIN not in self.metadata:
            self.warnings.append("no origin metadata: results cannot be geo-referenced")
        if contract.META_CAMERA_MOUNT not in self.metadata:
            self.warnings.append("no camera_mount metadata")
        if self.recovery is not None:
            r = self.recovery
            lost_s = "" if r.approx_lost_s is None else f", about {r.approx_lost_s:.1f} s"
            self.warnings.append(
                f"file was cut ({r.reason}); recovered every complete message, "
                f"lost {r.lost_bytes} bytes at the end{lost_s}")

    # ------------------------------------------------------------------ metadata
    @property
    def flight(self) -> dict[str, str]:
        return self.metadata.get(contract.META_FLIGHT, {})

    @property
    def origin(self) -> Origin | None:
        data = self.metadata.get(contract.META_ORIGIN)
        return Origin.from_metadata(data) if data else None

    @property
    def camera_mount(self) -> CameraMount | None:
        data = self.metadata.get(contract.META_CAMERA_MOUNT)
        return CameraMount.from_metadata(data) if data else None

    @property
    def calibration(self) -> Calibration:
        """The calibration in force for most of the flight (the first one)."""
        return self.calibrations[0]

    def capture_for(self, seq: int, stamp_ns: int) -> CaptureRecord | None:
        return self._captures_by_key.get((seq, stamp_ns))

    # ------------------------------------------------------------------ streaming
    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        """Every message (of ``topics``, if given), decoded, in file order."""
        wanted = None if topics is None else set(topics)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        decoders = _Decoders()
        for record in scan(self.path, ScanEnd()):
            if isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None or (wanted is not None and channel.topic not in wanted):
                    continue
                yield _log_message(channel, schemas.get(channel.schema_id), record, decoders)
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record

    def iter_photos(self) -> Iterator[Photo]:
        """Each photo in file order with its capture record, one in memory at a time."""
        index = self._captures_by_key
        for m in self.messages([contract.TOPIC_IMAGE]):
            stamp = foxglove.stamp_ns(m.data.timestamp) if m.data.HasField("timestamp") else \
                m.publish_time_ns
            yield Photo(m.sequence, stamp, m.data.format, m.data.data,
                        index.get((m.sequence, stamp)), self.path)


class _Decoders:
    def __init__(self) -> None:
        self._factory = DecoderFactory()
        self._by_channel: dict[int, Any] = {}

    def decode(self, channel: Channel, schema: Schema | None, data: bytes) -> Any:
        fn = self._by_channel.get(channel.id)
        if fn is None:
            if channel.message_encoding == "json":
                fn = json.loads
            else:
                fn = self._factory.decoder_for(channel.message_encoding, schema)
                if fn is None:
                    fn = bytes
            self._by_channel[channel.id] = fn
        return fn(data)


def _log_message(channel: Channel, schema: Schema | None, record: Message,
                 decoders: _Decoders) -> LogMessage:
    return LogMessage(channel.topic, schema.name if schema else "", record.log_time,
                      record.publish_time, record.sequence,
                      decoders.decode(channel, schema, record.data))


def _recovery(end: ScanEnd, topics: dict[str, TopicInfo], last_ns: int | None) -> Recovery:
    first = [t.first_ns for t in topics.values() if t.count]
    approx = None
    if first and last_ns is not None and last_ns > min(first) and end.complete_bytes > 0:
        rate = end.complete_bytes / ((last_ns - min(first)) / 1e9)  # bytes per second
        approx = end.lost_bytes / rate if rate > 0 else None
    return Recovery(end.reason, end.file_bytes, end.complete_bytes, last_ns, approx)


def _ranges(values: list[int]) -> str:
    values = sorted(values)
    parts: list[str] = []
    start = prev = values[0]
    for v in values[1:] + [None]:  # type: ignore[list-item]
        if v is not None and v == prev + 1:
            prev = v
            continue
        parts.append(str(start) if start == prev else f"{start}-{prev}")
        if v is not None:
            start = prev = v
    return ", ".join(parts)
