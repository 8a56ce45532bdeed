"""Scan of an MCAP file that survives a cut-off end and damaged bytes in the middle.

The ``mcap`` package's readers give nothing on a file whose writer was killed
(no summary, no footer), and stop at the first damaged record. This scanner
reads records in file order (the records themselves are parsed by ``mcap``'s
own ``records`` classes and ``stream_reader.breakup_chunk``), checks that each
record is complete before parsing it and that each chunk's CRC holds, and when
a record is damaged it resynchronises instead of giving up:

1. if the damaged record's own length still fits and a valid record follows it,
   there (the usual case: a flipped bit inside a chunk's data);
2. else at the next record the summary's chunk, metadata and attachment indexes
   name (only when the summary passes its CRC in the footer);
3. else at the next position where a top-level record (chunk, metadata,
   message index, attachment, data end, footer) parses whole — a chunk only
   when its CRC holds.

Every region it could not read is a :class:`Damage`; a file that ends before
its footer is *cut* (``ScanEnd.cut_at``). The two are told apart: a cut is an
incomplete record at the end of the file, damage is unreadable bytes that valid
records follow.
"""

from __future__ import annotations

import io
import os
import re
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import (
    CRCValidationError,
    StreamReader,
    breakup_chunk,
)

from ..errors import DamagedLogError, EmptyLogError, NotMcapError, TruncatedHeaderError

MAGIC = b"\x89MCAP0\r\n"
_PREFIX = struct.Struct("<BQ")
_FOOTER_BYTES = _PREFIX.size + 20  # opcode, length, summary_start, summary_offset_start, crc
_DATA_END_BYTES = _PREFIX.size + 4
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_COMPRESSIONS = ("", "zstd", "lz4")

# Records a data section may hold (the spec's); 0x80-0xFF are application records.
_DATA_OPCODES = {Opcode.HEADER, Opcode.FOOTER, Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE,
                 Opcode.CHUNK, Opcode.MESSAGE_INDEX, Opcode.ATTACHMENT, Opcode.METADATA,
                 Opcode.DATA_END}
# Records a resynchronisation may land on: ones that only ever stand at the top level
# (schemas, channels and messages also live inside uncompressed chunks).
_RESYNC_OPCODES = (Opcode.CHUNK, Opcode.METADATA, Opcode.MESSAGE_INDEX, Opcode.ATTACHMENT,
                   Opcode.DATA_END, Opcode.FOOTER)
# A candidate: one of those opcodes and a length below 2**40 (its top three bytes zero).
_CANDIDATE = re.compile(b"(?=[" + re.escape(bytes(_RESYNC_OPCODES)) + b"].{5}\x00\x00\x00)",
                        re.DOTALL)
_SEARCH_WINDOW = 1 << 22

_NAMES = {Opcode.CHUNK: "chunk", Opcode.METADATA: "metadata", Opcode.MESSAGE_INDEX:
          "message index", Opcode.ATTACHMENT: "attachment", Opcode.DATA_END: "data end",
          Opcode.FOOTER: "footer", Opcode.HEADER: "header", Opcode.SCHEMA: "schema",
          Opcode.CHANNEL: "channel", Opcode.MESSAGE: "message"}


@dataclass
class Damage:
    """A region of the file that could not be read (``start`` .. ``end`` bytes).

    ``repaired``: the record was read all the same (only a field outside its
    CRC-checked contents was hit: its type, its length, the CRC itself); nothing
    of it is lost. ``before_ns``/``after_ns``: log times of the last message read
    before the region and the first after it, ``lost_seqs`` the photo sequence
numbers missing between the photos on either side (filled in by the reader).
    """

    start: int
    end: int
    what: str
    detail: str
    repaired: bool = False
    before_ns: int | None = None
    after_ns: int | None = None
    seq_before: int | None = None  # seq of the last photo read before it
    lost_seqs: tuple[int, ...] = ()  # the photos missing between its neighbours

    @property
    def lost_bytes(self) -> int:
        return 0 if self.repaired else self.end - self.start


@dataclass
class Summary:
    """The summary section, read only when it passes the footer's CRC."""

    start: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    statistics: Statistics | None = None
    chunk_indexes: list[ChunkIndex] = field(default_factory=list)
    metadata_indexes: list[MetadataIndex] = field(default_factory=list)
    attachment_indexes: list[AttachmentIndex] = field(default_factory=list)

    def record_starts(self) -> list[int]:
        """Byte offsets where the summary says a data-section record begins."""
        starts = {c.chunk_start_offset for c in self.chunk_indexes}
        starts |= {c.chunk_start_offset + c.chunk_length for c in self.chunk_indexes
                   if c.message_index_length}
        starts |= {m.offset for m in self.metadata_indexes}
        starts |= {a.offset for a in self.attachment_indexes}
        starts.add(self.start - _DATA_END_BYTES)
        return sorted(starts)


@dataclass
class ScanEnd:
    """How a scan ended. Final once the iterator is exhausted.

    ``footer``: the file ends with its footer (it was finished). ``cut_at``: the
    file ends without one, its last complete record ending there (a killed
    writer, a full disk). ``damage``: regions in between that were skipped.
    """

    file_bytes: int = 0
    complete_bytes: int = 0
    footer: bool = False
    reason: str = ""
    cut_at: int | None = None
    damage: list[Damage] = field(default_factory=list)
    summary: Summary | None = None
    summary_state: str = "missing"  # "intact", "damaged" (fails its CRC: not used), "missing"

    @property
    def lost_bytes(self) -> int:
        """Bytes cut off the end (damaged regions are in ``damage``)."""
        return max(0, self.file_bytes - self.complete_bytes)

    @property
    def cut(self) -> bool:
        return self.cut_at is not None

    @property
    def damaged(self) -> bool:
        return bool(self.damage)


class _Bad(Exception):
    """A record that cannot be read at a position."""

    def __init__(self, what: str, reason: str, *, incomplete: bool = False,
                 record_end: int | None = None) -> None:
        super().__init__(reason)
        self.what = what
        self.reason = reason
        self.incomplete = incomplete  # runs past the end of the file
        self.record_end = record_end  # where it ends by its length field, if that fits


@dataclass
class _Read:
    opcode: int
    next_pos: int
    records: list[McapRecord]
    note: str = ""  # a repaired defect


def _bit_flips(a: int, b: int) -> int:
    return (a ^ b).bit_count()


def check_start(path: str, f: IO[bytes], size: int) -> list[Damage]:
    """Raise the right typed error for an empty, foreign or header-less file.

    A magic with one flipped bit, or a header that does not parse while valid
    records follow it, is damage (returned), not a foreign file.
    """
    if size == 0:
        raise EmptyLogError(path, "the file is empty (0 bytes): the recording never started")
    head = f.read(len(MAGIC))
    damage: list[Damage] = []
    if not MAGIC.startswith(head):
        if len(head) == len(MAGIC) and _bit_flips(int.from_bytes(head, "little"),
                                                   int.from_bytes(MAGIC, "little")) == 1:
            damage.append(Damage(0, len(MAGIC), "magic", "one bit of the MCAP magic flipped",
                                 repaired=True))
        else:
            f.seek(max(0, size - len(MAGIC)))
            if size > 2 * len(MAGIC) and f.read(len(MAGIC)) == MAGIC or \
                    _search(f, len(MAGIC), size, {}, stop=min(size, 1 << 24)) is not None:
                raise DamagedLogError(path, "the start of the file is damaged (no MCAP magic "
                                      "there, but MCAP records follow): the metadata that "
                                      "identifies the flight is lost")
            raise NotMcapError(path, "not an MCAP file (no MCAP magic at its start)")
    if len(head) < len(MAGIC):
        raise TruncatedHeaderError(path, f"cut inside the MCAP header ({size} bytes in all)")
    prefix = f.read(_PREFIX.size)
    if len(prefix) < _PREFIX.size:
        raise TruncatedHeaderError(path, f"cut inside the MCAP header ({size} bytes in all)")
    opcode, length = _PREFIX.unpack(prefix)
    header_ok = opcode == Opcode.HEADER and f.tell() + length <= size
    if not header_ok and _search(f, len(MAGIC) + 1, size, {}) is None:
        if opcode != Opcode.HEADER:
            raise NotMcapError(path, "MCAP magic present but no header record follows it, "
                               "and no MCAP record anywhere after it")
        raise TruncatedHeaderError(path, f"cut inside the MCAP header ({size} bytes in all)")
    f.seek(len(MAGIC))
    return damage


def read_summary(f: IO[bytes], size: int, end: ScanEnd) -> Summary | None:
    """The summary section if the footer is there and its CRC holds (else None)."""
    if size < len(MAGIC) * 2 + _FOOTER_BYTES:
        return None
    f.seek(size - len(MAGIC) - _FOOTER_BYTES)
    tail = f.read(_FOOTER_BYTES + len(MAGIC))
    opcode, length = _PREFIX.unpack_from(tail)
    if opcode != Opcode.FOOTER or length != 20:
        return None
    footer = Footer.read(ReadDataStream(io.BytesIO(tail[_PREFIX.size:])))
    footer_pos = size - len(MAGIC) - _FOOTER_BYTES
    if footer.summary_start == 0:
        return None
    def damaged(start: int, why: str) -> None:
        end.summary_state = "damaged"
        end.damage.append(Damage(start, size, "summary", f"{why}: not used (the data "
                                 "section is read on its own)", repaired=True))

    if not len(MAGIC) < footer.summary_start <= footer_pos:
        damaged(footer_pos, "the footer's summary offset is damaged")
        return None
    f.seek(footer.summary_start)
    body = f.read(footer_pos - footer.summary_start)
    if footer.summary_crc != 0:
        crc = zlib.crc32(tail[: _FOOTER_BYTES - 4], zlib.crc32(body))
        if crc != footer.summary_crc:
            damaged(footer.summary_start, "the summary section or footer fails the footer's CRC")
            return None
    summary = Summary(footer.summary_start)
    try:
        stream = io.BytesIO(body + tail[:_FOOTER_BYTES] + MAGIC)
        for record in StreamReader(stream, skip_magic=True, emit_chunks=True).records:
            if isinstance(record, Schema):
                summary.schemas[record.id] = record
            elif isinstance(record, Channel):
                summary.channels[record.id] = record
            elif isinstance(record, Statistics):
                summary.statistics = record
            elif isinstance(record, ChunkIndex):
                summary.chunk_indexes.append(record)
            elif isinstance(record, MetadataIndex):
                summary.metadata_indexes.append(record)
            elif isinstance(record, AttachmentIndex):
                summary.attachment_indexes.append(record)
    except Exception:  # noqa: BLE001  (a CRC-valid summary that does not parse: a writer's bug)
        damaged(footer.summary_start, "the summary section does not parse")
        return None
    if tail[_FOOTER_BYTES:] != MAGIC:
        end.damage.append(Damage(size - len(MAGIC), size, "magic",
                                 "the closing MCAP magic is damaged", repaired=True))
    end.summary_state = "intact"
    return summary


def _read_chunk(f: IO[bytes], pos: int, size: int, opcode: int, length: int) -> _Read:
    """A chunk read by its own lengths, its CRC checked (one flipped bit in the CRC
    field itself is told apart from damaged contents: a damaged chunk's CRC differs in
    about 16 bits, the chance that it differs in exactly one is 32 / 2**32)."""
    body = pos + _PREFIX.size
    f.seek(body)
    head = f.read(_CHUNK_HEAD.size)
    if len(head) < _CHUNK_HEAD.size:
        raise _Bad("chunk", "cut inside a chunk", incomplete=True)
    *_, clen = _CHUNK_HEAD.unpack(head)
    if clen > 8:
        raise _Bad("chunk", "damaged chunk header (compression name)")
    rest = f.read(clen + 8)
    if len(rest) < clen + 8:
        raise _Bad("chunk", "cut inside a chunk", incomplete=True)
    (rlen,) = struct.unpack_from("<Q", rest, clen)
    inner = _CHUNK_HEAD.size + clen + 8 + rlen
    if body + inner > size:
        raise _Bad("chunk", "chunk runs past the end of the file", incomplete=True)
    f.seek(body)
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(f.read(inner))))
    except Exception as exc:  # noqa: BLE001  (damaged bytes make any parser raise anything)
        raise _Bad("chunk", f"damaged chunk header: {exc}") from None
    if chunk.compression not in _COMPRESSIONS:
        raise _Bad("chunk", f"damaged chunk header (compression {chunk.compression!r})")
    note = []
    try:
        records = breakup_chunk(chunk, validate_crc=True)
    except CRCValidationError as exc:
        if _bit_flips(exc.expected, exc.actual) != 1:
            raise _Bad("chunk", "damaged chunk (its CRC does not match its contents)") from None
        note.append("the chunk's CRC field has one flipped bit; its contents are whole")
        records = breakup_chunk(chunk, validate_crc=False)
    except Exception as exc:  # noqa: BLE001  (decompression or inner records fail)
        raise _Bad("chunk", f"damaged chunk ({type(exc).__name__}: {exc})") from None
    if opcode != Opcode.CHUNK:
        note.append(f"record type damaged (0x{opcode:02x}); read as the chunk it holds")
    elif inner != length:
        note.append("the chunk's length field is damaged; read by its own lengths")
    return _Read(Opcode.CHUNK, body + inner, records, "; ".join(note))


_PARSERS: dict[int, Any] = {
    Opcode.HEADER: Header.read,
    Opcode.SCHEMA: Schema.read,
    Opcode.CHANNEL: Channel.read,
    Opcode.METADATA: Metadata.read,
    Opcode.MESSAGE_INDEX: MessageIndex.read,
    Opcode.DATA_END: DataEnd.read,
    Opcode.FOOTER: Footer.read,
}
_FIXED_LENGTH = {Opcode.DATA_END: 4, Opcode.FOOTER: 20}


def _read_at(f: IO[bytes], pos: int, size: int) -> _Read:
    """The record at ``pos``, parsed whole, or :class:`_Bad`."""
    if pos + _PREFIX.size > size:
        raise _Bad("record", "cut inside a record header", incomplete=True)
    f.seek(pos)
    opcode, length = _PREFIX.unpack(f.read(_PREFIX.size))
    body = pos + _PREFIX.size
    record_end = body + length if body + length <= size else None
    name = _NAMES.get(opcode, f"record 0x{opcode:02x}")
    if opcode == Opcode.CHUNK or opcode not in _DATA_OPCODES:
        # a chunk, or a record type this scanner does not know: a chunk whose type byte
        # was hit reads whole by its own lengths and CRC (an application record, 0x80 and
        # up, cannot pass for one)
        try:
            return _read_chunk(f, pos, size, opcode, length)
        except _Bad as bad:
            if opcode == Opcode.CHUNK:
                bad.record_end = record_end
                raise
        if opcode < 0x80:
            raise _Bad("record", f"unknown record type 0x{opcode:02x}", record_end=record_end)
    if record_end is None:
        raise _Bad(name, f"cut inside a {name} record", incomplete=True)
    if opcode in _FIXED_LENGTH and length != _FIXED_LENGTH[opcode]:
        raise _Bad(name, f"damaged {name} record (length {length})", record_end=record_end)
    if opcode == Opcode.ATTACHMENT or opcode >= 0x80:  # not needed: skipped whole
        return _Read(opcode, record_end, [])
    raw = f.read(length)
    stream = ReadDataStream(io.BytesIO(raw))
    try:
        if opcode == Opcode.MESSAGE:
            record = Message.read(stream, length)
        else:
            record = _PARSERS[opcode](stream)
    except Exception as exc:  # noqa: BLE001  (damaged bytes: any parser error)
        raise _Bad(name, f"damaged {name} record ({type(exc).__name__}: {exc})",
                   record_end=record_end) from None
    if stream.count != length:
        raise _Bad(name, f"damaged {name} record (its length disagrees with its contents)",
                   record_end=record_end)
    return _Read(opcode, record_end, [record])


def _valid_at(f: IO[bytes], pos: int, size: int, cache: dict[int, _Read],
              allowed: tuple[int, ...] = _RESYNC_OPCODES) -> bool:
    if pos + _PREFIX.size > size:
        return False
    f.seek(pos)
    if f.read(1)[0] not in allowed:
        return False
    try:
        read = _read_at(f, pos, size)
    except _Bad:
        return False
    if read.opcode == Opcode.FOOTER and read.next_pos + len(MAGIC) != size:
        return False
    cache[pos] = read
    return True


def _search(f: IO[bytes], start: int, size: int, cache: dict[int, _Read],
            stop: int | None = None) -> int | None:
    """The first position in ``start`` .. ``stop`` where a top-level record parses whole."""
    stop = size if stop is None else stop
    p = start
    while p + _PREFIX.size <= stop:
        f.seek(p)
        window = f.read(_SEARCH_WINDOW + _PREFIX.size)
        for m in _CANDIDATE.finditer(window):
            if m.start() >= _SEARCH_WINDOW or p + m.start() >= stop:
                break
            if _valid_at(f, p + m.start(), size, cache):
                return p + m.start()
        p += _SEARCH_WINDOW
    return None


def _resume(f: IO[bytes], pos: int, bad: _Bad, size: int, limit: int, known: list[int],
            cache: dict[int, _Read]) -> int | None:
    """Where to go on after a damaged record at ``pos`` (see the module docstring).

    With a summary (``limit`` < ``size``: its start) nothing past ``limit`` is data:
    when no record is found before it, the data section ends there.
    """
    after = _RESYNC_OPCODES + (Opcode.SCHEMA, Opcode.CHANNEL)
    if bad.record_end is not None and bad.record_end < limit and \
            _valid_at(f, bad.record_end, size, cache, after):
        return bad.record_end
    for start in known:
        if pos < start < limit and _valid_at(f, start, size, cache, after):
            return start
    found = _search(f, pos + 1, size, cache, stop=limit)
    if found is None and limit < size:
        return limit
    return found


def _footer_at_end(f: IO[bytes], size: int) -> bool:
    if size < len(MAGIC) * 2 + _FOOTER_BYTES:
        return False
    f.seek(size - len(MAGIC) - _FOOTER_BYTES)
    opcode, length = _PREFIX.unpack(f.read(_PREFIX.size))
    return opcode == Opcode.FOOTER and length == 20


def scan(path: str, end: ScanEnd) -> Iterator[McapRecord]:
    """Yield Header, Schema, Channel, Message, Metadata records in file order.

    Messages inside chunks are yielded one by one (only one chunk is in memory
    at a time). ``end`` is filled in as the scan goes (``end.summary`` before the
    first record) and is final once the iterator is exhausted.
    """
    size = os.path.getsize(path)
    end.file_bytes = size
    with open(path, "rb") as f:
        end.damage.extend(check_start(path, f, size))
        summary = read_summary(f, size, end)
        end.summary = summary
        known = summary.record_starts() if summary else []
        limit = summary.start if summary else size
        cache: dict[int, _Read] = {}
        pos = len(MAGIC)
        end.complete_bytes = pos
        while True:
            if pos >= limit:
                if summary is not None:
                    end.footer = True
                    end.complete_bytes = size
                else:
                    end.cut_at = pos
                    end.reason = "file ends without a footer"
                return
            read = cache.pop(pos, None)
            if read is None:
                try:
                    read = _read_at(f, pos, size)
                except _Bad as bad:
                    resume = _resume(f, pos, bad, size, limit, known, cache)
                    if resume is None:
                        end.cut_at = pos
                        end.reason = bad.reason if bad.incomplete else \
                            f"unreadable from byte {pos} to the end ({bad.reason})"
                        return
                    end.damage.append(Damage(pos, resume, bad.what, bad.reason))
                    pos = resume
                    continue
            if read.note:
                end.damage.append(Damage(pos, read.next_pos, _NAMES.get(read.opcode, "record"),
                                         read.note, repaired=True))
            pos = read.next_pos
            end.complete_bytes = pos
            for record in read.records:
                if isinstance(record, Footer):
                    end.footer = True
                    end.complete_bytes = size
                    return
                if isinstance(record, DataEnd):
                    if summary is None:  # damaged or missing summary: is the footer there?
                        if _footer_at_end(f, size):
                            end.footer = True
                            end.complete_bytes = size
                        else:
                            end.cut_at = pos
                            end.reason = "cut while the summary was being written"
                        return
                    continue
                if not isinstance(record, MessageIndex):
                    yield record
