"""Read the messages of one MCAP file that may be damaged: flipped bytes, zeroed holes, a
truncated tail. Everything readable is recovered; what was skipped is recorded.

Two ways through a file:

1. **Indexed** (the fast path): the summary section's chunk indexes locate the chunks that
   hold wanted channels; each chunk is read at its indexed offset and checked against its
   index (opcode, record length, compression, sizes). Used only when every such chunk and
   every record in it checks out.
2. **Scan**: records are read in file order; where a record is not valid (unknown opcode,
   a length past the end of the file or of its chunk, a field that does not parse, a message
   of an unknown channel), the scan looks for the next offset where a valid record starts
   (its opcode, a length inside the data, a body that parses, and the next record's header
   valid too) and goes on from there, inside a chunk's records as well as between chunks.
   Channels and schemas come from the records seen and, when it is readable, the summary
   section (so messages after a hole that took their channel record are still attributed).

Why not the ``mcap`` library's readers alone (1.6, read in the venv): ``StreamReader`` stops
at the first bad record, and its record parsers trust every length field (``Chunk.read``
reads ``data_length`` bytes whatever the record length says: a flipped length gives
``OverflowError`` or ``MemoryError``); ``SeekingReader.iter_messages`` aborts the whole file
on one bad chunk; neither can find the next valid record after a hole. The library's own
parsers (``Schema.read``, ``Channel.read``, ``Chunk.read``, ``get_chunk_data_stream``) and
``SeekingReader.get_summary`` are used here on bounded buffers (each record's body is cut out
by its checked length first), so no length field can reach outside its record.
"""
from __future__ import annotations

import io
import re
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, DataEnd, Message, Schema
from mcap.stream_reader import get_chunk_data_stream
from mcap.summary import Summary

MAGIC_SIZE = 8
_HEAD = struct.Struct("<BQ")  # opcode, record length
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MSG_FIXED = _MSG.size  # 22 bytes before the payload
_FOOTER_START = struct.Struct("<Q")  # a Footer's summary_start (its body is 20 bytes)
_KNOWN = {int(op) for op in Opcode}
_TOP_CANDIDATES = re.compile(b"[\x03-\x07\x0f]")  # records that may follow a hole
_CHUNK_CANDIDATES = re.compile(b"[\x03-\x05]")  # records inside a chunk
_PARSE_ERRORS = (McapError, EOFError, struct.error, ValueError, OverflowError, MemoryError,
                 IndexError, KeyError, zlib.error, RuntimeError)
try:
    import zstandard

    _PARSE_ERRORS = _PARSE_ERRORS + (zstandard.ZstdError,)
except ImportError:  # pragma: no cover - zstandard is in requirements
    pass


@dataclass
class Damage:
    """What was skipped in one file (byte offsets are the file's; inside a compressed chunk,
    the chunk's offset)."""

    regions: list[tuple[int, int, str]] = field(default_factory=list)  # (start, end, why)
    scanned: bool = False  # the scan was used (no usable index)
    closed: bool = False  # the scan reached the DataEnd record (the file was closed)
    reason: str = ""  # why the index was not used

    def add(self, start: int, end: int, why: str) -> None:
        self.regions.append((int(start), int(end), why))

    def describe(self, size: int) -> str:
        """One line: the first damaged range, how many more, up to where, and whether the
        file is truncated (the last range reaches its end)."""
        def one(region: tuple[int, int, str]) -> str:
            start, end, why = region
            if end >= size:
                return f"truncated or damaged from byte {start} to the end ({why})"
            return f"bytes {start}..{end} unreadable ({why})"

        if len(self.regions) == 1:
            return one(self.regions[0])
        last = self.regions[-1]
        tail = (f"; the last is truncated: {one(last)}" if last[1] >= size
                else f" up to byte {last[1]}")
        return f"{one(self.regions[0])}, and {len(self.regions) - 1} more damaged range(s){tail}"


@dataclass
class Found:
    """One message and where its record starts (file byte offset; inside a compressed chunk,
    the chunk's offset)."""

    schema: Schema | None
    channel: Channel
    message: Message
    offset: int


_ANY_TIME = (0, (1 << 63) - 1)  # log times (ns) a message outside any chunk may have


class _Context:
    """Channels and schemas known so far (with where each schema record is), the log-time
    range of the chunk being read, and the damage log."""

    def __init__(self, summary: Summary | None, summary_start: int = 0) -> None:
        self.channels: dict[int, Channel] = dict(summary.channels) if summary else {}
        self.schemas: dict[int, Schema] = dict(summary.schemas) if summary else {}
        self.damage = Damage()
        self.times = _ANY_TIME
        at = f"the summary section at byte {summary_start}"
        self.schema_where: dict[int, str] = {sid: at for sid in self.schemas}


def _header(buf, pos: int, end: int) -> tuple[int, int, int] | None:
    """(opcode, body start, body end) of the record at ``pos`` when its opcode is known and
    its body ends by ``end``; else None."""
    if pos + _HEAD.size > end:
        return None
    op, length = _HEAD.unpack_from(buf, pos)
    body = pos + _HEAD.size
    if op not in _KNOWN or length > end - body:
        return None
    return op, body, body + length


def _stream(buf, start: int, end: int) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(bytes(buf[start:end])))


def _message(buf, start: int, end: int) -> Message | None:
    if end - start < _MSG_FIXED:
        return None
    channel_id, sequence, log_time, publish_time = _MSG.unpack_from(buf, start)
    return Message(channel_id=channel_id, sequence=sequence, log_time=log_time,
                   publish_time=publish_time, data=bytes(buf[start + _MSG_FIXED:end]))


def _chunk_data(chunk: Chunk) -> bytes:
    """The chunk's records, decompressed (the library's decompression; sizes checked)."""
    if chunk.compression not in ("", "zstd", "lz4"):
        raise McapError(f"unknown chunk compression {chunk.compression!r}")
    if chunk.compression == "" and len(chunk.data) != chunk.uncompressed_size:
        raise McapError("chunk size differs from its uncompressed_size")
    stream, n = get_chunk_data_stream(chunk)
    data = stream.read(n) if n else b""
    if len(data) != chunk.uncompressed_size:
        raise McapError("decompressed chunk size differs from its uncompressed_size")
    return data


def _chunk_times(chunk: Chunk) -> tuple[int, int]:
    """The log-time range (ns) a chunk's header gives its messages."""
    return int(chunk.message_start_time), int(chunk.message_end_time)


def _unwanted(fields: tuple[int, int, int, int], ctx: _Context,
              wanted: Callable[[int], bool]) -> bool:
    """A message record (its fixed fields) that is valid but of a channel not wanted."""
    channel_id, _, log_time, _ = fields
    return (channel_id in ctx.channels and ctx.times[0] <= log_time <= ctx.times[1]
            and not wanted(channel_id))


def _parse(op: int, buf, start: int, end: int, ctx: _Context):
    """The record of opcode ``op`` with body ``buf[start:end]``, or raises a parse error.
    Returns None for record kinds the reader does not need."""
    if op == Opcode.MESSAGE:
        msg = _message(buf, start, end)
        if msg is None:
            raise McapError("message record shorter than its fixed fields")
        if msg.channel_id not in ctx.channels:
            raise McapError(f"message of unknown channel id {msg.channel_id}")
        if not ctx.times[0] <= msg.log_time <= ctx.times[1]:
            raise McapError(f"message log time {msg.log_time} ns outside its chunk's "
                            f"{ctx.times[0]}..{ctx.times[1]} ns")
        return msg
    if op == Opcode.SCHEMA:
        return Schema.read(_stream(buf, start, end))
    if op == Opcode.CHANNEL:
        channel = Channel.read(_stream(buf, start, end))
        if channel.schema_id and channel.schema_id not in ctx.schemas:
            raise McapError(f"channel {channel.topic!r} of unknown schema id {channel.schema_id}")
        return channel
    if op == Opcode.CHUNK:
        return Chunk.read(_stream(buf, start, end))
    if op == Opcode.DATA_END:
        if end - start != 4:
            raise McapError("DataEnd record is not 4 bytes")
        return DataEnd.read(_stream(buf, start, end))
    return None


_Step = tuple[int, int, object, "bytes | None", str]
"""One record tried at an offset: (body start, body end, the parsed record or None, a chunk's
decompressed records or None, why it is damaged or "")."""


def _try_record(buf, pos: int, end: int, ctx: _Context, inside_chunk: bool,
                wanted: Callable[[int], bool] | None = None) -> _Step:
    """Read the record at ``pos`` (a chunk's records decompressed). A valid message of a
    channel ``wanted`` refuses, and a record kind the reader does not need, give no record and
    no reason; ``wanted=None`` parses every message in full."""
    head = _header(buf, pos, end)
    if head is None:
        return 0, 0, None, None, ("bad record header" if pos + _HEAD.size <= end
                                  else "incomplete record")
    op, start, stop = head
    if inside_chunk and op not in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
        return start, stop, None, None, f"opcode {op:#04x} inside a chunk"
    if wanted is not None and op == Opcode.MESSAGE and stop - start >= _MSG_FIXED and \
            _unwanted(_MSG.unpack_from(buf, start), ctx, wanted):
        return start, stop, None, None, ""  # valid, of a channel nobody asked for: not copied
    try:
        record = _parse(op, buf, start, stop, ctx)
        data = _chunk_data(record) if isinstance(record, Chunk) else None
    except _PARSE_ERRORS as exc:
        return start, stop, None, None, f"{type(exc).__name__}: {exc}"
    return start, stop, record, data, ""


def _resync(buf, pos: int, end: int, ctx: _Context,
            inside_chunk: bool) -> tuple[int, _Step] | None:
    """The first offset after ``pos`` where valid records resume, with the record read there,
    or None. The data resumes where a record parses and the record after it (if any) has a
    valid header."""
    pattern = _CHUNK_CANDIDATES if inside_chunk else _TOP_CANDIDATES
    m = pattern.search(buf, pos, end)
    while m is not None:
        step = _try_record(buf, m.start(), end, ctx, inside_chunk)
        stop = step[1]
        if not step[4] and (stop == end or _header(buf, stop, end) is not None):
            return m.start(), step
        m = pattern.search(buf, m.start() + 1, end)
    return None


def _records(buf, pos: int, end: int, ctx: _Context, wanted: Callable[[int], bool],
             base: int | None, chunk_offset: int, top: bool = False) -> Iterator[Found]:
    """Messages of wanted channel ids (``wanted(id)``) in ``buf[pos:end]``, resyncing after
    damage. ``base`` is the file offset of ``buf[0]`` (None: a decompressed chunk at
    ``chunk_offset``). ``top``: ``buf`` is the whole file, whose chunks are read inside;
    else it is one chunk's records."""
    inside_chunk = not top
    where = (lambda p: base + p) if base is not None else (lambda p: chunk_offset)
    step: _Step | None = None  # the record at pos, when the resync has read it already
    while pos < end:
        start, stop, record, data, why = step or _try_record(buf, pos, end, ctx, inside_chunk,
                                                              wanted)
        step = None
        if why:
            resumed = _resync(buf, pos + 1, end, ctx, inside_chunk)
            ctx.damage.add(where(pos), where(end if resumed is None else resumed[0]), why)
            if resumed is None:
                return
            pos, step = resumed
            continue
        pos = stop
        if isinstance(record, Message):
            if wanted(record.channel_id):
                channel = ctx.channels[record.channel_id]
                yield Found(ctx.schemas.get(channel.schema_id), channel, record,
                            where(start - _HEAD.size))
        elif isinstance(record, Schema):
            ctx.schemas[record.id] = record
            ctx.schema_where[record.id] = (f"byte {where(start - _HEAD.size)}" if base is not None
                                           else f"the chunk at byte {chunk_offset}")
        elif isinstance(record, Channel):
            ctx.channels[record.id] = record
        elif isinstance(record, Chunk):
            inner_base = stop - len(record.data) if record.compression == "" else None
            outer, ctx.times = ctx.times, _chunk_times(record)
            try:
                yield from _records(data, 0, len(data), ctx, wanted, inner_base,
                                    start - _HEAD.size)
            finally:
                ctx.times = outer
        elif isinstance(record, DataEnd):
            ctx.damage.closed = True
            return  # the summary section follows: nothing more to read in order


def read_summary(buf, size: int) -> tuple[Summary | None, int, str]:
    """(the summary section through the ``mcap`` library, its byte offset, "") or
    (None, 0, why not)."""
    try:
        summary = SeekingReader(_SeekableView(buf, size)).get_summary()
    except _PARSE_ERRORS as exc:
        return None, 0, f"summary unreadable ({type(exc).__name__}: {exc})"
    if summary is None:
        return None, 0, "no summary section"
    # the footer's first field (the library read it but keeps no offset)
    return summary, _FOOTER_START.unpack_from(buf, size - MAGIC_SIZE - 20)[0], ""


class _SeekableView:
    """A read-only, seekable file view of a buffer (an mmap), for ``SeekingReader``."""

    def __init__(self, buf, size: int) -> None:
        self._buf, self._size, self._pos = buf, size, 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def seek(self, offset: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._size}[whence]
        self._pos = max(0, base + offset)
        return self._pos

    def tell(self) -> int:
        return self._pos

    def read(self, n: int = -1) -> bytes:
        end = self._size if n is None or n < 0 else min(self._size, self._pos + n)
        out = bytes(self._buf[self._pos:end]) if end > self._pos else b""
        self._pos = max(self._pos, end)
        return out


def _indexed(buf, size: int, summary: Summary, ctx: _Context,
             wanted: set[int] | None) -> list[Found] | None:
    """Messages through the chunk indexes, or None at the first chunk that does not check
    out (the caller scans instead; ``ctx.damage.reason`` says why)."""
    out: list[Found] = []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        if wanted is not None and ci.message_index_offsets and \
                not wanted.intersection(ci.message_index_offsets):
            continue
        at = ci.chunk_start_offset
        head = _header(buf, at, size)
        if head is None or head[0] != Opcode.CHUNK or head[2] - at != ci.chunk_length:
            ctx.damage.reason = f"the chunk indexed at byte {at} is not there"
            return None
        try:
            chunk = Chunk.read(_stream(buf, head[1], head[2]))
            if chunk.compression != ci.compression or len(chunk.data) != ci.compressed_size:
                raise McapError("chunk differs from its index")
            data = _chunk_data(chunk)
        except _PARSE_ERRORS as exc:
            ctx.damage.reason = f"chunk at byte {at}: {type(exc).__name__}: {exc}"
            return None
        inner_base = head[2] - len(chunk.data) if chunk.compression == "" else None
        before = len(ctx.damage.regions)
        want = (lambda cid: True) if wanted is None else wanted.__contains__
        ctx.times = _chunk_times(chunk)
        out.extend(_records(data, 0, len(data), ctx, want, inner_base, at))
        ctx.times = _ANY_TIME
        if len(ctx.damage.regions) > before:
            start, _, why = ctx.damage.regions[before]
            del ctx.damage.regions[before:]
            ctx.damage.reason = f"chunk at byte {at} damaged at byte {start} ({why})"
            return None
    return out


@dataclass
class FileRead:
    """What :func:`read_file` found in one file."""

    messages: list[Found]
    damage: Damage
    channels: dict[int, Channel]
    schemas: dict[int, Schema]
    summary: Summary | None
    schema_where: dict[int, str] = field(default_factory=dict)  # schema id -> its record

    def expected(self, wanted_topics: set[str] | None) -> int | None:
        """Wanted messages the summary's statistics count (None: no statistics)."""
        stats = self.summary.statistics if self.summary is not None else None
        if stats is None or not stats.channel_message_counts:
            return None
        return sum(n for cid, n in stats.channel_message_counts.items()
                   if cid in self.channels
                   and (wanted_topics is None or self.channels[cid].topic in wanted_topics))


def read_file(buf, size: int, wanted_topics: set[str] | None) -> FileRead:
    """All messages of the wanted topics (``None`` = all) of one MCAP file held in ``buf``
    (``size`` bytes, magic already checked), in file order, and what was skipped."""
    summary, summary_start, why = read_summary(buf, size)
    ctx = _Context(summary, summary_start)
    if summary is not None and summary.chunk_indexes:
        ids = None if wanted_topics is None else {
            cid for cid, ch in ctx.channels.items() if ch.topic in wanted_topics}
        found = _indexed(buf, size, summary, ctx, ids)
        if found is not None:
            return FileRead(found, ctx.damage, ctx.channels, ctx.schemas, summary, ctx.schema_where)
        why = ctx.damage.reason
    elif summary is not None:
        why = "no chunk index"
    ctx.damage = Damage(scanned=True, reason=why)

    def want(cid: int) -> bool:
        return wanted_topics is None or ctx.channels[cid].topic in wanted_topics

    found = list(_records(buf, MAGIC_SIZE, size, ctx, want, 0, 0, top=True))
    return FileRead(found, ctx.damage, ctx.channels, ctx.schemas, summary, ctx.schema_where)
