"""Raw message access to recorded bags without a ROS install (training and analysis).

Accepts a rosbag2 directory (``metadata.yaml`` + one or more ``.mcap`` files, as written by the
stack's recorder or by ``ros2 bag record``) or a bare ``.mcap`` file. Indexed files are read
through their summary (only the wanted topics' chunks are decompressed); a file without a
usable summary, or one that breaks while reading (truncated copy, recorder killed), is scanned
linearly and everything readable up to the damage is recovered, with a note saying so.
"""
from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory


class BagError(ValueError):
    """A bag cannot be read as asked; the message names the path and what was wrong."""


class MissingTopicError(BagError):
    """A topic the reader needs is not in the bag."""


class UnknownTypeError(BagError):
    """A topic has a message type (or encoding) the reader cannot use."""


@dataclass(frozen=True)
class RawMessage:
    """One recorded message, still serialised.

    Attributes:
        topic: topic name.
        msgtype: ROS type name, e.g. ``geometry_msgs/msg/PoseStamped``.
        log_ns: recorder receive time, integer nanoseconds.
        data: CDR payload (with its 4-byte encapsulation header).
        decode: generic decoder for this channel (payload -> message object with attributes).
    """

    topic: str
    msgtype: str
    log_ns: int
    data: bytes
    decode: Callable[[bytes], Any]


@dataclass
class ReadNotes:
    """What happened while reading: files, truncation, recovered counts."""

    files: list[str] = field(default_factory=list)
    truncated: bool = False
    messages: list[str] = field(default_factory=list)

    def note(self, text: str) -> None:
        self.messages.append(text)


# Errors a damaged MCAP file raises part-way through (short reads, bad lengths, bad
# compression frames); each means "stop here, keep what was read".
_DAMAGE = (McapError, EOFError, struct.error, ValueError, zlib.error, OSError, MemoryError)
try:  # optional compressors' own error types
    import zstandard

    _DAMAGE = _DAMAGE + (zstandard.ZstdError,)
except ImportError:  # pragma: no cover - zstandard is in requirements
    pass
try:
    import lz4.frame  # noqa: F401

    _DAMAGE = _DAMAGE + (RuntimeError,)
except ImportError:  # pragma: no cover
    pass


def looks_like_bag(path: str | Path) -> bool:
    """True when ``path`` is laid out as a bag: a ``.mcap`` file, or a directory with a rosbag2
    ``metadata.yaml``, ``.mcap`` files or a split left open (``.open_<k>/*.mcap``). Whether it
    is readable is :func:`bag_files`' business (it names what is wrong)."""
    p = Path(path)
    if p.suffix == ".mcap":
        return True
    return p.is_dir() and ((p / "metadata.yaml").exists() or any(p.glob("*.mcap"))
                           or any(p.glob(".open_*/*.mcap")))


def bag_files(path: str | Path) -> list[Path]:
    """The ``.mcap`` files of a bag, in recording order.

    Raises:
        BagError: the path does not exist, is a directory without ``.mcap`` files, or uses a
            storage this reader does not support (sqlite3 ``.db3``).
    """
    p = Path(path)
    if not p.exists():
        raise BagError(f"bag {str(p)!r} not found (expected a rosbag2 directory or a .mcap file)")
    if p.is_file():
        if p.suffix != ".mcap":
            raise BagError(f"bag file {str(p)!r} is not a .mcap file (supported: .mcap, rosbag2 dir)")
        return [p]
    meta = p / "metadata.yaml"
    files: list[Path] = []
    if meta.exists():
        try:
            # libyaml's C loader where present: a big bag's metadata (per-topic counts, QoS
            # strings) takes the pure-Python loader ~0.2 s, a tenth of the whole analysis
            loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
            info = (yaml.load(meta.read_text(), Loader=loader) or {}).get(
                "rosbag2_bagfile_information", {})
        except yaml.YAMLError as exc:
            raise BagError(f"{meta}: not valid YAML: {exc}") from None
        storage = info.get("storage_identifier", "mcap")
        if storage != "mcap":
            raise BagError(f"{p}: storage {storage!r} is not supported; record with MCAP storage "
                           "(ros2 bag record -s mcap) or convert the bag")
        files = [p / rel for rel in info.get("relative_file_paths", []) if (p / rel).exists()]
    if not files:
        files = sorted(p.glob("*.mcap"))
    # a recorder that did not shut down cleanly leaves its last split in .open_<k>/
    opened = sorted(p.glob(".open_*/*.mcap"), key=lambda f: _open_index(f.parent.name))
    files += [f for f in opened if f not in files]
    if not files:
        db3 = sorted(p.glob("*.db3"))
        if db3:
            raise BagError(f"bag directory {str(p)!r} holds sqlite3 (.db3) files, which are not "
                           "supported; record with MCAP storage")
        raise BagError(f"{str(p)!r} is neither a .mcap file nor a rosbag2 directory holding "
                       ".mcap files (the directory holds no .mcap files)")
    return files


def _open_index(name: str) -> int:
    tail = name.removeprefix(".open_")
    return int(tail) if tail.isdigit() else 1 << 30


def _schema_name(schema: Schema | None) -> str:
    return schema.name if schema is not None else ""


class _Decoders:
    """Generic decoders per (file, schema id); errors name the topic and type."""

    def __init__(self) -> None:
        self._factory = DecoderFactory()

    def get(self, channel: Channel, schema: Schema | None) -> Callable[[bytes], Any]:
        def fail(_data: bytes, _c: Channel = channel) -> Any:
            raise UnknownTypeError(
                f"topic {_c.topic!r}: cannot decode encoding {_c.message_encoding!r} with schema "
                f"{_schema_name(schema)!r} (supported: cdr with ros2msg schemas)")

        try:
            dec = self._factory.decoder_for(channel.message_encoding, schema)
        except Exception as exc:  # noqa: BLE001 - any parser failure becomes one clear error
            raise UnknownTypeError(f"topic {channel.topic!r}: schema {_schema_name(schema)!r} "
                                   f"cannot be parsed ({type(exc).__name__}: {exc}); "
                                   "supported: ros2msg schemas") from exc
        return dec if dec is not None else fail


def _iter_indexed(stream: io.BufferedReader, topics: set[str] | None,
                  decoders: _Decoders) -> Iterator[RawMessage]:
    reader = SeekingReader(stream)
    for schema, channel, msg in reader.iter_messages(topics=topics, log_time_order=False):
        yield RawMessage(channel.topic, _schema_name(schema), msg.log_time, msg.data,
                         decoders.get(channel, schema))


def _iter_linear(stream: io.BufferedReader, topics: set[str] | None, decoders: _Decoders,
                 notes: ReadNotes, name: str) -> Iterator[RawMessage]:
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    count = 0
    last_ns = None
    stream.seek(0)
    try:
        for record in StreamReader(stream).records:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is None or (topics is not None and channel.topic not in topics):
                    continue
                schema = schemas.get(channel.schema_id)
                count += 1
                last_ns = record.log_time
                yield RawMessage(channel.topic, _schema_name(schema), record.log_time,
                                 record.data, decoders.get(channel, schema))
    except BagError:
        raise
    except _DAMAGE as exc:
        notes.truncated = True
        where = f"up to log time {last_ns / 1e9:.3f} s" if last_ns is not None else "none"
        notes.note(f"{name}: damaged or truncated after byte {stream.tell()} "
                   f"({type(exc).__name__}: {exc}); recovered {count} wanted messages ({where}); "
                   "the rest of the file is unreadable")


def _has_index(stream: io.BufferedReader) -> bool:
    try:
        summary = SeekingReader(stream).get_summary()
    except _DAMAGE:
        return False
    return summary is not None and len(summary.chunk_indexes) > 0


def _check_magic(f: Path, stream: io.BufferedReader) -> None:
    magic = stream.read(8)
    stream.seek(0)
    if magic[:5] != b"\x89MCAP":
        raise BagError(f"{f}: not an MCAP file (bad magic {magic!r})")


def iter_raw(path: str | Path, topics: Iterable[str] | None = None,
             notes: ReadNotes | None = None) -> Iterator[RawMessage]:
    """Yield the wanted topics' messages from every file of a bag (file order, then the
    order within each file; callers sort by stamp where order matters).

    Args:
        path: rosbag2 directory or ``.mcap`` file.
        topics: topic names to keep; ``None`` keeps all.
        notes: collects file names and any truncation/recovery notes.

    Raises:
        BagError: unreadable path (see :func:`bag_files`) or a file that is not MCAP at all.
    """
    notes = notes if notes is not None else ReadNotes()
    wanted = set(topics) if topics is not None else None
    for f in bag_files(path):
        notes.files.append(str(f))
        if f.parent.name.startswith(".open_"):
            notes.note(f"{f.parent.name}/{f.name}: split left open by the recorder (not closed "
                       "cleanly); reading what it holds")
        with open(f, "rb") as stream:
            _check_magic(f, stream)
            decoders = _Decoders()
            if _has_index(stream):
                buffered: list[RawMessage] = []
                try:
                    buffered.extend(_iter_indexed(stream, wanted, decoders))
                except BagError:
                    raise
                except _DAMAGE as exc:
                    notes.note(f"{f.name}: index unusable ({type(exc).__name__}: {exc}); "
                               "scanning linearly")
                    yield from _iter_linear(stream, wanted, decoders, notes, f.name)
                    continue
                yield from buffered
            else:
                yield from _iter_linear(stream, wanted, decoders, notes, f.name)


def list_topics(path: str | Path) -> dict[str, str]:
    """Topic -> message type of every channel in the bag (reads only summaries/headers where
    the files are indexed; a linear scan otherwise)."""
    out: dict[str, str] = {}
    for f in bag_files(path):
        with open(f, "rb") as stream:
            _check_magic(f, stream)
            summary = None
            try:
                summary = SeekingReader(stream).get_summary()
            except _DAMAGE:
                summary = None
            if summary is not None and summary.channels:
                for ch in summary.channels.values():
                    out[ch.topic] = _schema_name(summary.schemas.get(ch.schema_id))
                continue
            stream.seek(0)
            schemas: dict[int, Schema] = {}
            try:
                for record in StreamReader(stream).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        out[record.topic] = _schema_name(schemas.get(record.schema_id))
            except _DAMAGE:
                pass
    return out
