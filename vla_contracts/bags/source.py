"""Raw message access to recorded bags without a ROS install (training and analysis).

Accepts a rosbag2 directory (``metadata.yaml`` + one or more ``.mcap`` files, as written by the
stack's recorder or by ``ros2 bag record``) or a bare ``.mcap`` file. Indexed files are read
through their summary (only the wanted topics' chunks are decompressed); a file without a
usable summary, or with damage anywhere in the chunks read (flipped bytes, a zeroed hole, a
truncated copy, a recorder killed), is scanned record by record and everything readable
around the damage is recovered (:mod:`vla_contracts.bags.mcap_scan`), with one note per
file naming the byte offsets and what was skipped.
"""
from __future__ import annotations

import contextlib
import io
import mmap
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.records import Channel, Schema
from mcap_ros2.decoder import DecoderFactory

from vla_contracts.bags.mcap_scan import MAGIC_SIZE, Damage, read_file, read_summary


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
        decode: generic decoder for this channel (payload -> message object with attributes;
            raises :class:`DamagedMessageError` for a payload that does not decode).
        file: the ``.mcap`` file it came from.
        offset: byte offset of its record in ``file`` (inside a compressed chunk: the
            chunk's offset).
    """

    topic: str
    msgtype: str
    log_ns: int
    data: bytes
    decode: Callable[[bytes], Any]
    file: str = ""
    offset: int = -1


@dataclass
class ReadNotes:
    """What happened while reading: files, truncation, recovered counts."""

    files: list[str] = field(default_factory=list)
    truncated: bool = False
    messages: list[str] = field(default_factory=list)

    def note(self, text: str) -> None:
        self.messages.append(text)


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
            # strings) takes the pure-Python loader a tenth of the whole analysis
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


class DamagedMessageError(BagError):
    """A recorded message's payload does not decode (damaged bytes); consumers skip it and
    note where it was (:attr:`RawMessage.file`, :attr:`RawMessage.offset`)."""


UNDECODABLE = (ValueError, TypeError, IndexError, KeyError, OverflowError, MemoryError,
               AttributeError)
"""What decoding a damaged payload (or using its garbage values) raises; readers catch
these per message, skip the message and say where it was (:class:`SkippedMessages`)."""


class SkippedMessages:
    """Messages a reader skipped because their payload did not decode: how many per topic,
    and the first one's file, byte offset and error."""

    def __init__(self) -> None:
        self.count: dict[str, int] = {}
        self.first = ""

    def add(self, raw: RawMessage, exc: BaseException) -> None:
        self.count[raw.topic] = self.count.get(raw.topic, 0) + 1
        if not self.first:
            detail = str(exc).removeprefix(f"{raw.file}: ")
            self.first = f"{Path(raw.file).name} byte {raw.offset}: {detail}"

    def note(self, notes: ReadNotes) -> None:
        """Add one line to ``notes`` when anything was skipped."""
        if self.count:
            notes.truncated = True
            total = sum(self.count.values())
            notes.note(f"skipped {total} damaged message(s) that do not decode "
                       f"({', '.join(f'{t}: {n}' for t, n in sorted(self.count.items()))}); "
                       f"first at {self.first}")


class _Decoders:
    """Generic decoders per channel; errors name the topic and type. A payload that does not
    decode raises :class:`DamagedMessageError` naming the file and topic."""

    def __init__(self, file: str = "", schema_where: dict[int, str] | None = None) -> None:
        self._factory = DecoderFactory()
        self._file = file
        self._schema_where = schema_where or {}
        self._cache: dict[int, Callable[[bytes], Any]] = {}

    def get(self, channel: Channel, schema: Schema | None) -> Callable[[bytes], Any]:
        dec = self._cache.get(channel.id)
        if dec is None:
            dec = self._cache[channel.id] = self._guarded(self._make(channel, schema), channel)
        return dec

    def _guarded(self, dec: Callable[[bytes], Any], channel: Channel) -> Callable[[bytes], Any]:
        file, topic = self._file, channel.topic

        def decode(data: bytes) -> Any:
            try:
                return dec(data)
            except BagError:
                raise
            except Exception as exc:  # noqa: BLE001 - any decoder failure on damaged bytes
                raise DamagedMessageError(f"{file}: a {topic} message does not decode "
                                          f"({type(exc).__name__}: {exc})") from None
        return decode

    def _make(self, channel: Channel, schema: Schema | None) -> Callable[[bytes], Any]:
        def fail(_data: bytes, _c: Channel = channel) -> Any:
            raise UnknownTypeError(
                f"topic {_c.topic!r}: cannot decode encoding {_c.message_encoding!r} with schema "
                f"{_schema_name(schema)!r} (supported: cdr with ros2msg schemas)")

        try:
            with contextlib.redirect_stderr(io.StringIO()):  # mcap_ros2 prints parse errors
                dec = self._factory.decoder_for(channel.message_encoding, schema)
        except Exception as exc:  # noqa: BLE001 - any parser failure becomes one clear error
            where = self._schema_where.get(channel.schema_id, "")
            raise UnknownTypeError(f"{self._file}: topic {channel.topic!r}: schema "
                                   f"{_schema_name(schema)!r}"
                                   f"{f' (record at {where})' if where else ''} cannot be "
                                   f"parsed ({type(exc).__name__}: {exc}); supported: ros2msg "
                                   "schemas (a damaged file gives this too)") from exc
        return dec if dec is not None else fail


def _check_magic(f: Path, size: int, buf) -> None:
    magic = bytes(buf[:MAGIC_SIZE])
    if magic[:5] != b"\x89MCAP":
        raise BagError(f"{f}: not an MCAP file (bad magic {magic!r} at byte 0)")


@contextmanager
def _mapped(f: Path) -> Iterator[tuple[Any, int]]:
    """(read-only mmap of ``f``, its size); the magic is checked first."""
    with open(f, "rb") as stream:
        size = os.fstat(stream.fileno()).st_size
        if size < MAGIC_SIZE:
            _check_magic(f, size, stream.read())
            raise BagError(f"{f}: not an MCAP file ({size} bytes, shorter than the "
                           f"{MAGIC_SIZE}-byte magic)")
        with mmap.mmap(stream.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            _check_magic(f, size, buf)
            yield buf, size


def _damage_note(f: Path, size: int, damage: Damage, got: int, expected: int | None) -> str | None:
    """One line about what was skipped in ``f`` (None: nothing was)."""
    name = f.name
    how = (f"; read by scanning ({damage.reason})" if damage.scanned and damage.reason
           not in ("", "no summary section") and "damaged at byte" not in damage.reason else "")
    if damage.regions:
        lost = (f" of {expected} ({expected - got} skipped)"
                if expected is not None and expected >= got else "")
        return (f"{name}: {damage.describe(size)}; recovered {got} wanted messages{lost}{how}")
    if damage.scanned and not damage.closed:
        return (f"{name}: not closed cleanly (no summary, no DataEnd record); read all {got} "
                "wanted messages by scanning")
    if how:
        return f"{name}: {how.removeprefix('; ')}; all {got} wanted messages read"
    return None


def iter_raw(path: str | Path, topics: Iterable[str] | None = None,
             notes: ReadNotes | None = None) -> Iterator[RawMessage]:
    """Yield the wanted topics' messages from every file of a bag (file order, then the
    order within each file; callers sort by stamp where order matters). A damaged file gives
    what is readable around the damage (:mod:`vla_contracts.bags.mcap_scan`) and one note
    naming the file, the byte offsets and what was skipped.

    Args:
        path: rosbag2 directory or ``.mcap`` file.
        topics: topic names to keep; ``None`` keeps all.
        notes: collects file names and any damage/recovery notes.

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
        with _mapped(f) as (buf, size):
            read = read_file(buf, size, wanted)
        decoders = _Decoders(str(f), read.schema_where)
        for item in read.messages:
            yield RawMessage(item.channel.topic, _schema_name(item.schema), item.message.log_time,
                             item.message.data, decoders.get(item.channel, item.schema),
                             str(f), item.offset)
        damage = read.damage
        text = _damage_note(f, size, damage, len(read.messages), read.expected(wanted))
        if text:
            notes.truncated = notes.truncated or bool(damage.regions) or not damage.closed
            notes.note(text)


def list_topics(path: str | Path, notes: ReadNotes | None = None) -> dict[str, str]:
    """Topic -> message type of every channel in the bag (the summaries where they are
    readable; a scan otherwise, whose damage notes go to ``notes``)."""
    out: dict[str, str] = {}
    for f in bag_files(path):
        with _mapped(f) as (buf, size):
            summary, _, _ = read_summary(buf, size)
            if summary is not None and summary.channels:
                channels, schemas = summary.channels, summary.schemas
            else:
                read = read_file(buf, size, set())
                channels, schemas = read.channels, read.schemas
                if notes is not None and read.damage.regions:
                    notes.note(f"{f.name}: {read.damage.describe(size)}")
        for ch in channels.values():
            out[ch.topic] = _schema_name(schemas.get(ch.schema_id))
    return out
