"""Recorder configuration (section ``recorder``)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RecorderConfig:
    """What the recorder writes and how it bounds memory and data loss.

    Attributes:
        enabled: start ``recorder_node`` with the stack.
        topics: exact topic names to record; empty = every stack topic (docs/design.md table, per
            arm and per camera: any discovered ``/camera/...`` topic is included).
        all_topics: also record every other topic that appears on the graph.
        bag_dir: parent directory of new bags (relative to the working directory).
        split_size_mb: start a new ``.mcap`` file once the current one holds this many MiB
            (0 = never split by size).
        split_duration_s: start a new file once the current one spans this many seconds of
            message time (0 = never split by time).
        chunk_size_kb: an MCAP chunk is written to disk once it holds this many KiB.
        flush_interval_s: wall-clock period (s) at which the pending chunk is written and the
            file flushed, so a crash loses at most this long of data.
        max_queue_mb: memory bound (MiB) of the queue between subscriptions and the writer
            thread; a message that does not fit is dropped and counted (never blocks).
        discovery_period_s: wall-clock period (s) of the graph scan for recorded topics.
        qos_depth: history depth of the recorder's subscriptions (messages).
    """

    enabled: bool = True
    topics: tuple[str, ...] = ()
    all_topics: bool = False
    bag_dir: str = "bags"
    split_size_mb: float = 0.0
    split_duration_s: float = 0.0
    chunk_size_kb: int = 1024
    flush_interval_s: float = 1.0
    max_queue_mb: float = 256.0
    discovery_period_s: float = 0.2
    qos_depth: int = 200

    def __post_init__(self) -> None:
        for name in ("split_size_mb", "split_duration_s"):
            if getattr(self, name) < 0:
                raise ValueError(f"recorder.{name} must be >= 0 (0 = off), got {getattr(self, name)}")
        for name in ("flush_interval_s", "max_queue_mb", "discovery_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"recorder.{name} must be > 0, got {getattr(self, name)}")
        if self.chunk_size_kb < 1:
            raise ValueError(f"recorder.chunk_size_kb must be >= 1 KiB, got {self.chunk_size_kb}")
        if self.qos_depth < 1:
            raise ValueError(f"recorder.qos_depth must be >= 1, got {self.qos_depth}")
        bad = [t for t in self.topics if not t.startswith("/")]
        if bad:
            raise ValueError(f"recorder.topics must be absolute names starting with '/', got {bad}")
