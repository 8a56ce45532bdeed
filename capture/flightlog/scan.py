"""Linear scan of an MCAP file that survives a cut-off end.

The ``mcap`` package's readers give nothing on a file whose writer was killed
(no summary, no footer). This scanner reads records in file order, checks that
each record is complete before parsing it and that each chunk's CRC holds, and
stops cleanly at the first incomplete or damaged record, saying where.
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from typing import IO

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk

from ..errors import EmptyLogError, NotMcapError, TruncatedHeaderError

MAGIC = b"\x89MCAP0\r\n"
_PREFIX = struct.Struct("<BQ")

# Only the records a flight-log reader needs are parsed; the rest are skipped.
_PARSERS = {
    Opcode.HEADER: Header.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.CHUNK: Chunk.read,
    Opcode.METADATA: Metadata.read,
    Opcode.DATA_END: DataEnd.read,
    Opcode.FOOTER: Footer.read,
}


@dataclass
class ScanEnd:
    """How a scan ended: cleanly at the footer, or cut at ``complete_bytes``."""

    file_bytes: int = 0
    complete_bytes: int = 0
    footer: bool = False
    reason: str = ""

    @property
    def lost_bytes(self) -> int:
        return max(0, self.file_bytes - self.complete_bytes)

    @property
    def cut(self) -> bool:
        return not self.footer


def check_start(path: str, f: IO[bytes], size: int) -> None:
    """Raise the right typed error for an empty, foreign or header-less file."""
    if size == 0:
        raise EmptyLogError(path, "the file is empty (0 bytes): the recording never started")
    head = f.read(len(MAGIC))
    if not MAGIC.startswith(head):
        raise NotMcapError(path, "not an MCAP file (no MCAP magic at its start)")
    if len(head) < len(MAGIC):
        raise TruncatedHeaderError(path, f"cut inside the MCAP header ({size} bytes in all)")
    prefix = f.read(_PREFIX.size)
    if len(prefix) < _PREFIX.size:
        raise TruncatedHeaderError(path, f"cut inside the MCAP header ({size} bytes in all)")
    opcode, length = _PREFIX.unpack(prefix)
    if opcode != Opcode.HEADER:
        raise NotMcapError(path, "MCAP magic present but no header record follows it")
    if f.tell() + length > size:
        raise TruncatedHeaderError(path, f"cut inside the MCAP header ({size} bytes in all)")
    f.seek(len(MAGIC))


def scan(path: str, end: ScanEnd) -> Iterator[McapRecord]:
    """Yield Header, Schema, Channel, Message, Metadata records in file order.

    Messages inside chunks are yielded one by one (only one chunk is in memory
    at a time). ``end`` is filled in as the scan goes and is final once the
    iterator is exhausted.
    """
    size = os.path.getsize(path)
    end.file_bytes = size
    with open(path, "rb") as f:
        check_start(path, f, size)
        pos = len(MAGIC)
        end.complete_bytes = pos
        while True:
            if pos == size:
                end.reason = "file ends without a footer"
                return
            prefix = f.read(_PREFIX.size)
            if len(prefix) < _PREFIX.size:
                end.reason = "cut inside a record header"
                return
            opcode, length = _PREFIX.unpack(prefix)
            body_start = pos + _PREFIX.size
            if body_start + length > size:
                end.reason = "cut inside a record"
                return
            parser = _PARSERS.get(opcode)
            if opcode == Opcode.MESSAGE:
                body = f.read(length)
                record: McapRecord | None = Message.read(ReadDataStream(io.BytesIO(body)), length)
            elif parser is None:
                f.seek(length, os.SEEK_CUR)
                record = None
            else:
                body = f.read(length)
                try:
                    record = parser(ReadDataStream(io.BytesIO(body)))
                except Exception as exc:  # damaged bytes where a record should be
                    end.reason = f"damaged record at byte {pos}: {exc}"
                    return
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:
                    end.reason = f"damaged chunk at byte {pos}: {exc}"
                    return
                pos = body_start + length
                end.complete_bytes = pos
                yield from inner
                continue
            pos = body_start + length
            end.complete_bytes = pos
            if isinstance(record, Footer):
                end.footer = True
                end.reason = ""
                return
            if record is not None:
                yield record
