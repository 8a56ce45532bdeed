"""The messages of a scan with their channels resolved, and decoded.

A channel whose Channel record was lost to damage is taken from the summary,
or from the ``wirescan.channel`` metadata a wirescan writer leaves outside the
chunks; a ``foxglove.CompressedImage`` is read in protobuf or in Foxglove's
JSON form.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Iterator
from typing import Any

from mcap.records import Channel, Header, Message, Metadata, Schema
from mcap_protobuf.decoder import DecoderFactory

from . import contract, foxglove
from .records import LogMessage
from .scan import ScanEnd, scan


def image_fields(msg: Any, publish_ns: int) -> tuple[int, str, bytes]:
    """(mid-exposure stamp, format, bytes) of a ``foxglove.CompressedImage``, protobuf or
    JSON (Foxglove's JSON form: ``timestamp`` {sec, nsec}, ``data`` base64)."""
    if isinstance(msg, dict):
        data = msg.get("data")
        if isinstance(data, str):
            try:
                raw = base64.b64decode(data, validate=True)
            except ValueError:
                raise ValueError("its data is not base64") from None
        elif isinstance(data, list) and all(isinstance(v, int) and 0 <= v < 256 for v in data):
            raw = bytes(data)
        else:
            raise ValueError("no image data in it")
        ts = msg.get("timestamp")
        stamp = publish_ns
        if isinstance(ts, dict) and isinstance(ts.get("sec"), int):
            stamp = ts["sec"] * 1_000_000_000 + int(ts.get("nsec", 0))
        return stamp, str(msg.get("format", "")), raw
    if hasattr(msg, "HasField") and hasattr(msg, "data") and hasattr(msg, "format"):
        stamp = foxglove.stamp_ns(msg.timestamp) if msg.HasField("timestamp") else publish_ns
        return stamp, msg.format, bytes(msg.data)
    raise ValueError("not a foxglove.CompressedImage")


def scan_messages(path: str, end: ScanEnd, metadata: list[Metadata]
             ) -> Iterator[tuple[Channel, Schema | None, Any]]:
    """(channel, schema, message) of every message whose channel is known, and
    (None, None, header); metadata records are appended to ``metadata``.

    A channel whose Channel record was lost to damage is taken from the summary,
    or from the ``wirescan.channel`` metadata its writer left outside the chunks.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    fallback: dict[int, tuple[Channel, Schema | None]] = {}
    for record in scan(path, end):
        if isinstance(record, Message):
            channel = channels.get(record.channel_id)
            if channel is not None:
                schema = schemas.get(channel.schema_id)
                if schema is None and end.summary is not None:
                    schema = end.summary.schemas.get(channel.schema_id)
                yield channel, schema, record
                continue
            if end.summary is not None and record.channel_id in end.summary.channels:
                channel = end.summary.channels[record.channel_id]
                yield channel, end.summary.schemas.get(channel.schema_id), record
            elif record.channel_id in fallback:
                channel, schema = fallback[record.channel_id]
                yield channel, schemas.get(channel.schema_id, schema), record
        elif isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            channels[record.id] = record
        elif isinstance(record, Metadata):
            if record.name == contract.META_CHANNEL:
                known = channel_from_metadata(record)
                if known is not None:
                    fallback[known[0].id] = known
            metadata.append(record)
        elif isinstance(record, Header):
            yield None, None, record  # type: ignore[misc]


def channel_from_metadata(record: Metadata) -> tuple[Channel, Schema | None] | None:
    data = dict(record.metadata)
    if contract.metadata_problem(record.name, data, False) is not None:
        return None
    try:
        channel_id = int(data["channel_id"])
        schema_id = int(data.get("schema_id", "0"))
        channel = Channel(id=channel_id, topic=data["topic"], schema_id=schema_id,
                          message_encoding=data["message_encoding"], metadata={})
    except (KeyError, ValueError):
        return None
    name = data.get("schema_name", "")
    schema = None
    if name in foxglove.MESSAGE_CLASSES:  # the schema itself is Foxglove's, known here
        schema = Schema(id=0x10000 + channel_id, name=name, encoding="protobuf",
                        data=foxglove.schema_data(name))
    elif name:
        schema = Schema(id=0x10000 + channel_id, name=name,
                        encoding=data.get("schema_encoding", ""), data=b"")
    return channel, schema


class Decoders:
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


def log_message(channel: Channel, schema: Schema | None, record: Message,
                 decoders: Decoders) -> LogMessage:
    return LogMessage(channel.topic, schema.name if schema else "", record.log_time,
                      record.publish_time, record.sequence,
                      decoders.decode(channel, schema, record.data))
