"""How the executor node takes chunks: read by its control tick, not by an executor callback.

A chunk read as a callback is a wake of the node's executor of its own, at any time between
two ticks: read from its bytes and submitted (validation, timing, anchoring) it delays the
next tick by most of a 1 kHz period (figures: docs/bench/executor_node.md). So the
``/action_chunk`` subscription is polled (:class:`~hermite_vla_ros.nodes.polled_inputs.
PolledGroup`) and the tick takes each chunk at its start:

- at control periods of :data:`SPLIT_BELOW_S` and more (up to 400 Hz) every waiting chunk
  is read and submitted there, before the tick's command, as a callback would have been:
  no delay;
- at shorter periods the tick takes only the chunk's bytes; reading them and submitting the
  chunk are two stages of :meth:`ChunkIntake.after_tick`, run in the time after two later
  ticks' commands are out (the node then does nothing else in those periods), so no period
  holds more than one tick and one stage. The chunk is submitted up to two control periods
  (2 ms at 1 kHz) after it arrived: it takes over at its scheduled time anyway unless it
  arrived later than that.

Rejections (``malformed_msg`` for bytes that are no valid chunk) are counted and logged as
before. Times in seconds.
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np
from rclpy.subscription import Subscription

from hermite_vla_ros.messages import ChunkFormatError
from hermite_vla_ros.nodes.polled_inputs import chunk_from_bytes, take_one
from vla_contracts.chunk_spec import ChunkSpec

SPLIT_BELOW_S = 2.5e-3
"""Control period (s) below which a chunk's reading and submission are split over the time
after two ticks (above 400 Hz)."""


class ChunkIntake:
    """The polled chunk subscription of the executor node (see the module docstring).

    Args:
        sub: the raw ``/action_chunk`` subscription, in a polled callback group.
        spec: chunk layout.
        control_period: the node's control period (s); it decides whether reading is split.
        submit: called with (chunk T x D, stamp s) for each chunk read.
        malformed: called with the reason a message is no valid chunk.
    """

    def __init__(self, sub: Subscription, spec: ChunkSpec, control_period: float,
                 submit: Callable[[np.ndarray, float], None],
                 malformed: Callable[[str], None]) -> None:
        self._sub, self._spec = sub, spec
        self.split = control_period < SPLIT_BELOW_S
        self._submit, self._malformed = submit, malformed
        self._raw: bytes | None = None  # taken, not read yet (split)
        self._read: tuple[np.ndarray, float] | None = None  # read, not submitted yet (split)

    def at_tick(self) -> None:
        """At the start of a tick: submit every waiting chunk, or (split) take the next
        one's bytes when none is in the stages."""
        if not self.split:
            while (raw := take_one(self._sub)) is not None:
                self._read_bytes(raw)
                if self._read is not None:
                    self._submit(*self._read)
                    self._read = None
        elif self._raw is None and self._read is None:
            self._raw = take_one(self._sub)

    def after_tick(self) -> bool:
        """Once a tick's command is out: the next stage of a split chunk (read its bytes, or
        submit it). Returns whether there was one."""
        if self._raw is not None:
            raw, self._raw = self._raw, None
            self._read_bytes(raw)
            return True
        if self._read is not None:
            read, self._read = self._read, None
            self._submit(*read)
            return True
        return False

    def drop(self) -> int:
        """Forget a chunk in the stages (the executor was reset); returns how many (0 or 1)."""
        dropped = int(self._raw is not None or self._read is not None)
        self._raw = self._read = None
        return dropped

    def _read_bytes(self, raw: bytes) -> None:
        try:
            self._read = chunk_from_bytes(raw, self._spec)
        except ChunkFormatError as exc:
            self._malformed(str(exc))
