"""Recorder configuration (section ``recorder``)."""
from __future__ import annotations

from dataclasses import dataclass

from vla_contracts.param_schema import check_params, param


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
    split_size_mb: float = param(0.0, ge=0, allowed="a finite number >= 0 (0 = off)")
    split_duration_s: float = param(0.0, ge=0, allowed="a finite number >= 0 (0 = off)")
    chunk_size_kb: int = param(1024, ge=1)
    flush_interval_s: float = param(1.0, gt=0)
    max_queue_mb: float = param(256.0, gt=0)
    discovery_period_s: float = param(0.2, gt=0)
    qos_depth: int = param(200, ge=1)

    def __post_init__(self) -> None:
        check_params(self, "recorder")
        bad = [t for t in self.topics if not t.startswith("/")]
        if bad:
            raise ValueError(f"recorder.topics must be absolute names starting with '/', got {bad}")
