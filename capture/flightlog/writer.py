"""Crash-safe writer of a wirescan flight log (contract v1).

The caller never waits on the disk: every ``write_*`` call only puts an item on
a bounded queue (or raises :class:`WriterQueueFull` at once). One background
thread owns the MCAP writer; it closes the open chunk, flushes and fsyncs after
every photo and at least every ``flush_interval_s`` otherwise, so that a killed
process or a power cut loses at most the last second and never a photo whose
:class:`Durable` receipt has fired.

For a reader that meets damaged bytes later (see ``scan``): each photo gets a
chunk of its own (the open chunk is closed before it; its image, capture
record, camera pose, frame transform and a copy of the calibration in force go
in together), so a damaged chunk costs at most one photo and no photo depends
on another chunk; every metadata record carries a ``crc32``; and each
channel's topic and schema are also written as ``wirescan.channel`` metadata
outside the chunks, so that a damaged chunk does not take a channel's
definition with it.

For Foxglove it writes ``foxglove.FrameTransform`` on ``/tf``: ``body`` ->
``camera`` from the camera mount (when the mount is set), ``enu`` -> ``body``
with every vehicle pose and, from its pose prior, with every photo (``enu`` ->
``camera`` when the mount is not known).

Use it as a context manager; the file is always finished (summary and footer),
also on an exception and on SIGTERM (in the main thread a SIGTERM raises
:class:`SystemExit` so the ``with`` block unwinds).
"""

from __future__ import annotations

import datetime as _dt
import json
import logging
import os
import queue
import signal
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from ..errors import WriterClosed, WriterError, WriterQueueFull
from ..rotations import quat_mul, quat_to_matrix
from . import contract, foxglove
from .records import Calibration, CameraMount, CaptureRecord, Origin

log = logging.getLogger(__name__)

WRITER_NAME = "wirescan-capture 0.1.0"


class Durable:
    """Receipt of a queued photo: set once it is flushed and fsynced to disk."""

    def __init__(self) -> None:
        self._event = threading.Event()
        self.error: BaseException | None = None

    def done(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """True when the photo is on disk; False on timeout. Raises if writing failed."""
        ok = self._event.wait(timeout)
        if self.error is not None:
            raise WriterError(f"photo was not written: {self.error}") from self.error
        return ok

    def _set(self, error: BaseException | None = None) -> None:
        self.error = error
        self._event.set()


@dataclass
class WriterStats:
    queued: int = 0
    written: int = 0
    photos: int = 0
    flushes: int = 0
    dropped: int = 0


@dataclass(frozen=True)
class _Item:
    kind: str  # "message", "metadata", "stop"
    topic: str = ""
    schema: str = ""
    payload: Any = None
    log_time_ns: int = 0
    publish_time_ns: int = 0
    sequence: int = 0
    receipt: Durable | None = None
    # further messages that go with this one: (topic, schema, payload, publish_ns, sequence);
    # a photo's (capture, pose, transform) are written before its image
    extra: tuple[tuple[str, str, Any, int, int], ...] = ()


class FlightLogWriter:
    """Writes one flight log. See the module docstring for the guarantees.

    ``output`` is a path or a binary stream (fsync is done where it has a file
    descriptor). ``clock`` returns nanoseconds on the vehicle-synchronised UNIX
    timeline and stamps ``log_time`` of every message.
    """

    def __init__(
        self,
        output: str | os.PathLike[str] | IO[bytes],
        *,
        vehicle: str = "",
        camera: str = "",
        writer_name: str = WRITER_NAME,
        origin: Origin | None = None,
        camera_mount: CameraMount | None = None,
        clock: Callable[[], int] = time.time_ns,
        queue_size: int = 512,
        flush_interval_s: float = 1.0,
        compression: str = "zstd",
        fsync: bool = True,
        handle_sigterm: bool = True,
    ) -> None:
        if compression not in ("zstd", "lz4"):
            raise ValueError("compression must be 'zstd' or 'lz4' (the contract's choices)")
        self._output = output
        self._clock = clock
        self._flush_interval_s = flush_interval_s
        self._compression = CompressionType.ZSTD if compression == "zstd" else CompressionType.LZ4
        self._fsync = fsync
        self._handle_sigterm = handle_sigterm
        self._queue: queue.Queue[_Item] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._dropped: Counter[str] = Counter()
        self._dropped_reported = 0
        self.stats = WriterStats()
        self._thread: threading.Thread | None = None
        self._closed = False
        self._failure: BaseException | None = None
        self._old_sigterm: Any = None
        self._flight = {
            "format": contract.FORMAT,
            "version": contract.VERSION,
            "writer": writer_name,
            "started_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "vehicle": vehicle,
            "camera": camera,
            contract.META_CHECKSUM_DECLARATION: contract.META_CHECKSUM_KEY,
        }
        self._mount = camera_mount
        self._calibration: Calibration | None = None
        self._initial_metadata: list[tuple[str, dict[str, str]]] = [
            (contract.META_FLIGHT, self._flight)
        ]
        if origin is not None:
            self._initial_metadata.append((contract.META_ORIGIN, origin.to_metadata()))
        if camera_mount is not None:
            self._initial_metadata.append((contract.META_CAMERA_MOUNT, camera_mount.to_metadata()))

    # ------------------------------------------------------------------ life cycle
    def open(self) -> FlightLogWriter:
        if self._thread is not None:
            raise WriterError("writer already open")
        if isinstance(self._output, (str, os.PathLike)):
            path = Path(self._output)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._stream: IO[bytes] = open(path, "wb")
            self._owns_stream = True
        else:
            self._stream = self._output
            self._owns_stream = False
        self._mcap = McapWriter(self._stream, compression=self._compression)
        self._mcap.start(profile="", library=self._flight["writer"])
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        for name, data in self._initial_metadata:
            self._mcap.add_metadata(name, contract.with_checksum(name, data))
        self._sync()
        self._thread = threading.Thread(target=self._run, name="flightlog-writer", daemon=True)
        self._thread.start()
        if self._mount is not None:
            self._mount_transform(self._mount)
        if self._handle_sigterm and threading.current_thread() is threading.main_thread():
            if signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None):
                self._old_sigterm = signal.signal(signal.SIGTERM, _raise_system_exit)
        return self

    def close(self) -> None:
        """Write everything queued, then the summary and footer; idempotent."""
        if self._old_sigterm is not None:
            signal.signal(signal.SIGTERM, self._old_sigterm)
            self._old_sigterm = None
        if self._closed or self._thread is None:
            self._closed = True
            return
        self._closed = True
        self._queue.put(_Item("stop"))
        self._thread.join()
        if self._failure is not None:
            raise WriterError(f"flight log incomplete: {self._failure}") from self._failure

    def __enter__(self) -> FlightLogWriter:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def failure(self) -> BaseException | None:
        """The disk error that stopped the writer thread, if any."""
        return self._failure

    @property
    def queue_depth(self) -> int:
        return self._queue.qsize()

    # ------------------------------------------------------------------ public writes
    def write_metadata(self, name: str, data: dict[str, str]) -> None:
        if not all(isinstance(v, str) for v in data.values()):
            raise TypeError("MCAP metadata values must be strings")
        self._put(_Item("metadata", topic=name, payload=dict(data)))

    def set_origin(self, origin: Origin) -> None:
        self.write_metadata(contract.META_ORIGIN, origin.to_metadata())

    def set_camera_mount(self, mount: CameraMount) -> None:
        self.write_metadata(contract.META_CAMERA_MOUNT, mount.to_metadata())
        self._mount = mount
        self._mount_transform(mount)

    def write_frame_transform(self, stamp_ns: int, parent_frame_id: str, child_frame_id: str,
                              translation_m: Sequence[float],
                              q_parent_child_xyzw: Sequence[float]) -> None:
        """One ``foxglove.FrameTransform`` on ``/tf`` (child placed in parent)."""
        msg = foxglove.frame_transform_message(stamp_ns, parent_frame_id, child_frame_id,
                                               translation_m, q_parent_child_xyzw)
        self._message(contract.TOPIC_TF, contract.SCHEMA_FRAME_TRANSFORM, msg, stamp_ns)

    def _mount_transform(self, mount: CameraMount) -> None:
        """The static ``body`` -> ``camera`` transform (stamped now: it holds from here on)."""
        self.write_frame_transform(self._clock(), contract.FRAME_BODY, contract.FRAME_CAMERA,
                                   mount.t_body_camera_m, mount.q_body_camera_xyzw)

    def _photo_transform(self, capture: CaptureRecord) -> Any:
        """The photo's pose prior as a transform: ``enu`` -> ``body`` through the mount
        (so that the static ``body`` -> ``camera`` places the camera), or ``enu`` ->
        ``camera`` directly when the mount is not known."""
        mount = self._mount
        p_cam = np.asarray(capture.position_enu_m, dtype=float)
        if mount is None:
            return foxglove.frame_transform_message(capture.stamp_ns, contract.FRAME_ENU,
                                                    contract.FRAME_CAMERA, p_cam,
                                                    capture.q_enu_camera_xyzw)
        qx, qy, qz, qw = mount.q_body_camera_xyzw
        q_enu_body = quat_mul(capture.q_enu_camera_xyzw, (-qx, -qy, -qz, qw))
        p_body = p_cam - quat_to_matrix(q_enu_body) @ np.asarray(mount.t_body_camera_m, float)
        return foxglove.frame_transform_message(capture.stamp_ns, contract.FRAME_ENU,
                                                contract.FRAME_BODY, p_body, q_enu_body)

    def write_calibration(self, cal: Calibration, stamp_ns: int | None = None) -> None:
        stamp = self._clock() if stamp_ns is None else stamp_ns
        msg = foxglove.calibration_message(cal, stamp)
        self._calibration = cal
        self._message(contract.TOPIC_CALIBRATION, contract.SCHEMA_CALIBRATION, msg, stamp)

    def write_photo(self, data: bytes, capture: CaptureRecord | None, *, seq: int,
                    stamp_ns: int, fmt: str = "jpeg") -> Durable:
        """Queue one photo with its pose prior (image, capture record, camera pose).

        All three go in one queue item, so they reach the disk together. The
        returned receipt fires once they are fsynced.
        """
        if capture is not None and (capture.seq != seq or capture.stamp_ns != stamp_ns):
            raise ValueError("capture record's seq/stamp_ns must equal the photo's")
        now = self._clock()
        extra: list[tuple[str, str, Any, int, int]] = []
        if self._calibration is not None:  # the reader folds identical copies into one
            extra.append((contract.TOPIC_CALIBRATION, contract.SCHEMA_CALIBRATION,
                          foxglove.calibration_message(self._calibration, stamp_ns), stamp_ns,
                          seq))
        if capture is not None:
            extra.append((contract.TOPIC_CAPTURE, contract.SCHEMA_CAPTURE, capture.to_json(),
                          stamp_ns, seq))
            pose = foxglove.pose_message(stamp_ns, contract.FRAME_ENU, capture.position_enu_m,
                                         capture.q_enu_camera_xyzw)
            extra.append((contract.TOPIC_CAMERA_POSE, contract.SCHEMA_POSE, pose, stamp_ns, seq))
            extra.append((contract.TOPIC_TF, contract.SCHEMA_FRAME_TRANSFORM,
                          self._photo_transform(capture), stamp_ns, seq))
        receipt = Durable()
        self._put(_Item("message", contract.TOPIC_IMAGE, contract.SCHEMA_IMAGE,
                        foxglove.image_message(stamp_ns, data, fmt), now, stamp_ns, seq,
                        receipt, tuple(extra)))
        return receipt

    def write_fix(self, stamp_ns: int, lat_deg: float, lon_deg: float, alt_m: float,
                  covariance_m2: Sequence[float] | None = None) -> None:
        msg = foxglove.fix_message(stamp_ns, lat_deg, lon_deg, alt_m, covariance_m2)
        self._message(contract.TOPIC_FIX, contract.SCHEMA_FIX, msg, stamp_ns)

    def write_vehicle_pose(self, stamp_ns: int, position_enu_m: Sequence[float],
                           q_enu_body_xyzw: Sequence[float]) -> None:
        """The vehicle body pose in ``enu`` (``/vehicle/pose``), and the same as the
        ``enu`` -> ``body`` frame transform on ``/tf``."""
        msg = foxglove.pose_message(stamp_ns, contract.FRAME_ENU, position_enu_m, q_enu_body_xyzw)
        tf = foxglove.frame_transform_message(stamp_ns, contract.FRAME_ENU, contract.FRAME_BODY,
                                              position_enu_m, q_enu_body_xyzw)
        self._put(_Item("message", contract.TOPIC_VEHICLE_POSE, contract.SCHEMA_POSE, msg,
                        self._clock(), stamp_ns,
                        extra=((contract.TOPIC_TF, contract.SCHEMA_FRAME_TRANSFORM, tf,
                                stamp_ns, 0),)))

    def write_mavlink(self, name: str, fields: dict[str, Any], *, sysid: int, compid: int,
                      stamp_ns: int | None = None) -> None:
        """One received MAVLink message as ``/mavlink/<name>`` (JSON)."""
        data = {k: _jsonable(v) for k, v in fields.items() if k != "mavpackettype"}
        data["_sysid"] = int(sysid)
        data["_compid"] = int(compid)
        stamp = self._clock() if stamp_ns is None else stamp_ns
        self._message(contract.MAVLINK_PREFIX + name, contract.MAVLINK_SCHEMA_PREFIX + name,
                      data, stamp)

    def write_event(self, level: str, text: str, *, name: str = "wirescan",
                    stamp_ns: int | None = None) -> None:
        """A ``/capture/event`` for the pilot or analyst (level: info, warning, error ...)."""
        stamp = self._clock() if stamp_ns is None else stamp_ns
        self._message(contract.TOPIC_EVENT, contract.SCHEMA_LOG,
                      foxglove.log_message(stamp, level, text, name), stamp)

    # ------------------------------------------------------------------ internals
    def _message(self, topic: str, schema: str, payload: Any, publish_ns: int) -> None:
        self._put(_Item("message", topic, schema, payload, self._clock(), publish_ns))

    def _put(self, item: _Item) -> None:
        if self._closed or self._thread is None:
            raise WriterClosed("flight log writer is not open")
        if self._failure is not None:
            raise WriterClosed(f"flight log writer stopped: {self._failure}")
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            with self._lock:
                self._dropped[item.topic] += 1
                self.stats.dropped += 1
            raise WriterQueueFull(
                f"flight log queue full ({self._queue.maxsize} items): {item.topic} not taken"
            ) from None
        self.stats.queued += 1

    def _run(self) -> None:
        last_flush = time.monotonic()
        dirty = False
        while True:
            timeout = None
            if dirty:
                timeout = max(0.0, last_flush + self._flush_interval_s - time.monotonic())
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            try:
                if item is not None and item.kind == "stop":
                    self._report_drops()
                    self._mcap.finish()
                    self._sync()
                    break
                if item is not None:
                    self._write(item)
                    dirty = True
                    self._report_drops()
                photo = item is not None and item.receipt is not None
                if dirty and (photo or time.monotonic() - last_flush >= self._flush_interval_s):
                    self._mcap.flush()
                    self._sync()
                    self.stats.flushes += 1
                    last_flush = time.monotonic()
                    dirty = False
                if photo:
                    self.stats.photos += 1
                    item.receipt._set()  # type: ignore[union-attr]
            except BaseException as exc:  # disk full, I/O error: stop, say so, keep what is on disk
                log.error("flight log writer stopped: %s", exc)
                self._failure = exc
                self._fail_pending(exc, item)
                break
        if self._owns_stream:
            try:
                self._stream.close()
            except OSError:
                pass

    def _fail_pending(self, exc: BaseException, current: _Item | None) -> None:
        if current is not None and current.receipt is not None:
            current.receipt._set(exc)
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item.receipt is not None:
                item.receipt._set(exc)

    def _write(self, item: _Item) -> None:
        if item.kind == "metadata":
            self._mcap.add_metadata(item.topic, contract.with_checksum(item.topic, item.payload))
            return
        if item.receipt is not None:
            # a photo: the chunk so far is closed (not yet fsynced: the photo's fsync
            # covers both), so that the photo's chunk holds that photo alone
            self._mcap.flush()
        for topic, schema, payload, publish, seq in item.extra:
            if item.receipt is not None:
                self._add(topic, schema, payload, item.log_time_ns, publish, seq)
        self._add(item.topic, item.schema, item.payload, item.log_time_ns, item.publish_time_ns,
                  item.sequence)
        for topic, schema, payload, publish, seq in item.extra:
            if item.receipt is None:
                self._add(topic, schema, payload, item.log_time_ns, publish, seq)
        self.stats.written += 1

    def _add(self, topic: str, schema: str, payload: Any, log_ns: int, publish_ns: int,
             seq: int) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._register(topic, schema, payload)
        if isinstance(payload, dict):
            data = json.dumps(payload, separators=(",", ":")).encode()
        else:
            data = payload.SerializeToString()
        self._mcap.add_message(channel, log_time=log_ns, data=data, publish_time=publish_ns,
                               sequence=seq)

    def _register(self, topic: str, schema: str, payload: Any) -> int:
        schema_id = self._schemas.get(schema)
        if schema_id is None:
            if schema in foxglove.MESSAGE_CLASSES:
                schema_id = self._mcap.register_schema(schema, "protobuf",
                                                       foxglove.schema_data(schema))
            else:
                body = contract.CAPTURE_JSON_SCHEMA if schema == contract.SCHEMA_CAPTURE else \
                    contract.mavlink_json_schema(schema.removeprefix("mavlink."), payload)
                schema_id = self._mcap.register_schema(schema, "jsonschema",
                                                       contract.schema_bytes(body))
            self._schemas[schema] = schema_id
        encoding = "json" if isinstance(payload, dict) else "protobuf"
        channel = self._mcap.register_channel(topic, encoding, schema_id)
        self._channels[topic] = channel
        # outside the chunks, so that losing the chunk that holds the Channel record
        # does not lose the channel (see contract.META_CHANNEL)
        info = {"channel_id": str(channel), "topic": topic, "message_encoding": encoding,
                "schema_id": str(schema_id), "schema_name": schema,
                "schema_encoding": "protobuf" if encoding == "protobuf" else "jsonschema"}
        self._mcap.add_metadata(contract.META_CHANNEL,
                                contract.with_checksum(contract.META_CHANNEL, info))
        return channel

    def _report_drops(self) -> None:
        with self._lock:
            total = sum(self._dropped.values())
            if total == self._dropped_reported:
                return
            topics = ", ".join(f"{t} x{n}" for t, n in sorted(self._dropped.items()))
            self._dropped_reported = total
        stamp = self._clock()
        text = f"writer queue was full: {total} message(s) not recorded so far ({topics})"
        self._add(contract.TOPIC_EVENT, contract.SCHEMA_LOG,
                  foxglove.log_message(stamp, "warning", text, "flightlog"), stamp, stamp, 0)

    def _sync(self) -> None:
        self._stream.flush()
        if not self._fsync:
            return
        try:
            fd = self._stream.fileno()
        except (AttributeError, OSError, ValueError):
            return
        os.fsync(fd)


def _raise_system_exit(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def _jsonable(value: Any) -> Any:
    if isinstance(value, (bytes, bytearray)):
        return list(value)
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return value.item()
    return value
