"""Non-blocking recording front end: subscription callbacks enqueue raw messages, one writer
thread drains them into a :class:`SplitBagWriter`. Pure core (no rclpy).

Memory is bounded by ``max_queue_bytes``: a message that does not fit is dropped and counted
per topic (:attr:`ThreadedRecorder.dropped`), never waited for, so the control path is never
blocked by disk I/O. The pending chunk is flushed every ``flush_interval_s`` of wall time.
"""
from __future__ import annotations

import queue
import threading
import time
from collections import Counter
from pathlib import Path

from hermite_vla_ros.recorder.bag_writer import BagWriteError, SplitBagWriter, normalize_msgtype

_STOP = object()


class ThreadedRecorder:
    """Bounded, non-blocking queue in front of a bag writer thread.

    Args:
        writer: the bag writer (owned from now on: only the writer thread touches it).
        max_queue_bytes: most payload bytes waiting in the queue.
        flush_interval_s: wall-clock flush period (s).
    """

    def __init__(self, writer: SplitBagWriter, max_queue_bytes: int = 256 << 20,
                 flush_interval_s: float = 1.0) -> None:
        if max_queue_bytes < 1 or not flush_interval_s > 0:
            raise ValueError("max_queue_bytes must be >= 1 and flush_interval_s > 0")
        self.writer = writer
        self.max_queue_bytes = max_queue_bytes
        self.flush_interval_s = flush_interval_s
        self.received: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.error: BaseException | None = None
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._queued_bytes = 0
        self._lock = threading.Lock()
        self._stopping = False
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._thread.start()

    @property
    def path(self) -> Path:
        return self.writer.path

    @property
    def queued_bytes(self) -> int:
        return self._queued_bytes

    def add_topic(self, topic: str, msgtype: str) -> None:
        """Register a topic; the type is checked here so a bad one fails in the caller."""
        normalize_msgtype(msgtype)
        self._queue.put(("topic", topic, msgtype))

    def put(self, topic: str, timestamp_ns: int, data: bytes) -> bool:
        """Enqueue one message; returns False (and counts a drop) when the queue is full,
        the recorder is stopping or the writer thread failed. Never blocks."""
        size = len(data)
        with self._lock:
            self.received[topic] += 1
            if (self._stopping or self.error is not None
                    or self._queued_bytes + size > self.max_queue_bytes):
                self.dropped[topic] += 1
                return False
            self._queued_bytes += size
        self._queue.put(("msg", topic, timestamp_ns, data))
        return True

    def close(self, timeout_s: float = 30.0) -> Path:
        """Drain the queue, close the bag and return its path.

        Raises:
            BagWriteError: the writer thread failed (the original error is chained), or it
                did not finish within ``timeout_s``.
        """
        with self._lock:
            self._stopping = True
        self._queue.put(_STOP)
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            raise BagWriteError(f"bag writer did not finish within {timeout_s} s")
        if self.error is not None:
            raise BagWriteError(f"bag writer failed: {self.error}") from self.error
        return self.writer.path

    def _run(self) -> None:
        next_flush = time.monotonic() + self.flush_interval_s
        try:
            while True:
                timeout = max(0.0, next_flush - time.monotonic())
                try:
                    item = self._queue.get(timeout=timeout)
                except queue.Empty:
                    item = None
                if item is _STOP:
                    break
                if item is not None:
                    self._handle(item)
                if time.monotonic() >= next_flush:
                    self.writer.flush()
                    next_flush = time.monotonic() + self.flush_interval_s
        except BaseException as exc:  # surfaced by close() and the node's diagnostics
            self.error = exc
            return
        try:
            self.writer.close()
        except BaseException as exc:
            self.error = exc

    def _handle(self, item: tuple) -> None:
        if item[0] == "topic":
            self.writer.add_topic(item[1], item[2])
            return
        _, topic, stamp, data = item
        with self._lock:
            self._queued_bytes -= len(data)
        self.writer.write(topic, stamp, data)
