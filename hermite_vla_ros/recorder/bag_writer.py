"""A rosbag2 (version 8, MCAP storage) directory writer that splits by size/time and flushes
in chunks. Pure core: no rclpy; input is raw CDR bytes (exactly what a ``raw=True``
subscription delivers).

Layout of a bag directory ``<dir>`` (what ``ros2 bag record`` produces with splitting)::

    <dir>/metadata.yaml          # lists every closed file, rewritten after each split
    <dir>/<name>_0.mcap          # closed splits, complete MCAP files with summary
    <dir>/<name>_1.mcap
    <dir>/.open_<k>/.open_<k>.mcap  # the split being written (moved up when it closes)

Each split is written by ``rosbags.rosbag2.Writer(path, version=8, storage_plugin=MCAP)``
with the message definitions from the ROS 2 Jazzy typestore, so ``ros2 bag info/play``,
Foxglove, ``mcap_ros2.reader`` and ``rosbags`` read the result. The pending MCAP chunk is
written when it reaches ``chunk_bytes`` or on :meth:`flush`, so a crash loses at most the
data since the last flush (the open split then lacks its summary; ``mcap recover`` restores
it).
"""
from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class BagWriteError(RuntimeError):
    """The bag could not be created or written (path exists, unknown topic or type, ...)."""


def normalize_msgtype(msgtype: str) -> str:
    """``sensor_msgs/Image`` or ``sensor_msgs/msg/Image`` -> ``sensor_msgs/msg/Image``.

    Raises:
        BagWriteError: the type is not in the ROS 2 Jazzy typestore (lists the package's
            known types when the package exists).
    """
    parts = msgtype.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    name = "/".join(parts)
    if name not in _TYPESTORE.fielddefs:
        pkg = parts[0] + "/"
        known = sorted(t for t in _TYPESTORE.fielddefs if t.startswith(pkg))
        raise BagWriteError(
            f"message type {msgtype!r} has no known definition; "
            f"known {parts[0]} types: {known or 'none (unknown package)'}"
        )
    return name


@dataclass
class _Split:
    index: int
    path: Path
    writer: Writer
    connections: dict[str, object] = field(default_factory=dict)
    first_ns: int | None = None
    bytes_written: int = 0


class SplitBagWriter:
    """Write one rosbag2 directory, starting a new ``.mcap`` file by size or message time.

    Args:
        path: bag directory to create (must not exist).
        split_bytes: start a new file after this many payload bytes (0 = never).
        split_duration_ns: start a new file when a message is this much newer than the
            file's first message (0 = never).
        chunk_bytes: size at which a pending MCAP chunk is written to disk.

    Not thread-safe: one thread (the recorder's writer thread) calls every method.
    """

    def __init__(
        self, path: str | Path, split_bytes: int = 0, split_duration_ns: int = 0,
        chunk_bytes: int = 1 << 20,
    ) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagWriteError(f"bag directory {self.path} exists already; choose a new path")
        if split_bytes < 0 or split_duration_ns < 0 or chunk_bytes < 1:
            raise BagWriteError("split_bytes/split_duration_ns must be >= 0 and chunk_bytes >= 1")
        self.path.mkdir(parents=True)
        self.name = self.path.name
        self.split_bytes = split_bytes
        self.split_duration_ns = split_duration_ns
        self.chunk_bytes = chunk_bytes
        self.topics: dict[str, str] = {}  # topic -> msgtype, in registration order
        self.counts: dict[str, int] = {}  # topic -> messages written (all splits)
        self._closed_meta: list[dict] = []
        self._split: _Split | None = None
        self._closed = False

    # -- public API -------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register a topic (idempotent for the same type).

        Raises:
            BagWriteError: the topic is already registered with another type, or the type
                is unknown.
        """
        msgtype = normalize_msgtype(msgtype)
        if topic in self.topics:
            if self.topics[topic] != msgtype:
                raise BagWriteError(
                    f"topic {topic} is recorded as {self.topics[topic]}, cannot add it as {msgtype}"
                )
            return
        self.topics[topic] = msgtype
        self.counts[topic] = 0
        if self._split is not None:
            self._connect(self._split, topic)

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized (CDR) message with its receive time (ns)."""
        if self._closed:
            raise BagWriteError(f"bag {self.path} is closed")
        if topic not in self.topics:
            raise BagWriteError(f"topic {topic} was not registered; registered: {list(self.topics)}")
        split = self._split
        if split is not None and self._should_split(split, timestamp_ns):
            self._close_split()
            split = None
        if split is None:
            split = self._open_split()
        if split.first_ns is None:
            split.first_ns = timestamp_ns
        split.writer.write(split.connections[topic], int(timestamp_ns), data)
        split.bytes_written += len(data)
        self.counts[topic] += 1
        storage = split.writer.storage
        if storage.chunk.bio.tell() >= self.chunk_bytes:
            storage.close_chunk()

    def flush(self) -> None:
        """Write the pending MCAP chunk and flush the open file to the OS."""
        split = self._split
        if split is None:
            return
        storage = split.writer.storage
        if storage.chunk.msgs:
            storage.close_chunk()
        storage.bio.flush()

    def close(self) -> Path:
        """Close the open split and write the final ``metadata.yaml``; returns the bag path."""
        if not self._closed:
            if self._split is not None:
                self._close_split()
            if not self._closed_meta:
                self._open_split()
                self._close_split()
            self._closed = True
        return self.path

    @property
    def files(self) -> list[Path]:
        """Closed ``.mcap`` files, in order."""
        return [self.path / m["path"] for m in self._closed_meta]

    # -- splits -----------------------------------------------------------------------------
    def _should_split(self, split: _Split, timestamp_ns: int) -> bool:
        if self.split_bytes and split.bytes_written >= self.split_bytes:
            return True
        return bool(
            self.split_duration_ns and split.first_ns is not None
            and timestamp_ns - split.first_ns >= self.split_duration_ns
        )

    def _open_split(self) -> _Split:
        index = len(self._closed_meta)
        tmp = self.path / f".open_{index}"
        writer = Writer(tmp, version=8, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        split = _Split(index, tmp, writer)
        for topic in self.topics:
            self._connect(split, topic)
        self._split = split
        return split

    def _connect(self, split: _Split, topic: str) -> None:
        split.connections[topic] = split.writer.add_connection(
            topic, self.topics[topic], typestore=_TYPESTORE
        )

    def _close_split(self) -> None:
        split, self._split = self._split, None
        assert split is not None
        split.writer.close()
        meta = yaml.safe_load((split.path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        final = self.path / f"{self.name}_{split.index}.mcap"
        (split.path / f"{split.path.name}.mcap").replace(final)
        shutil.rmtree(split.path)
        meta["files"][0]["path"] = final.name
        meta["relative_file_paths"] = [final.name]
        self._closed_meta.append(meta)
        self._write_metadata()

    def _write_metadata(self) -> None:
        metas = self._closed_meta
        topics: dict[str, dict] = {}
        for meta in metas:
            for entry in meta["topics_with_message_count"]:
                name = entry["topic_metadata"]["name"]
                if name in topics:
                    topics[name]["message_count"] += entry["message_count"]
                else:
                    topics[name] = {"topic_metadata": dict(entry["topic_metadata"]),
                                    "message_count": entry["message_count"]}
        files = [m["files"][0] for m in metas]
        nonempty = [f for f in files if f["message_count"]] or files
        start = min(f["starting_time"]["nanoseconds_since_epoch"] for f in nonempty)
        end = max(f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
                  for f in nonempty)
        info = dict(metas[0])
        info.update(
            relative_file_paths=[f["path"] for f in files],
            files=files,
            starting_time={"nanoseconds_since_epoch": start},
            duration={"nanoseconds": max(0, end - start)},
            message_count=sum(f["message_count"] for f in files),
            topics_with_message_count=list(topics.values()),
        )
        tmp = self.path / "metadata.yaml.tmp"
        tmp.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
        tmp.replace(self.path / "metadata.yaml")
