"""A chunk accepted but not yet integrated: the work of turning it into a path, split into
stages that the executor runs on plain control ticks while the chunk waits (no rclpy).

At 1 kHz a control tick has a small compute budget, and integrating a 50-step chunk and
building its plain-float rows each take a large share of it (figures:
docs/bench/executor_core.md), so neither runs inside
:meth:`~hermite_vla_ros.executor.core.ChunkExecutor.submit` (which only validates and stores)
nor on the seam tick that first samples the chunk: the core calls :meth:`DeferredChunk.advance`
once per plain tick (``Handover.after_tick``), one stage each, and
:attr:`DeferredChunk.path` finishes whatever is left when the chunk is needed sooner. The
anchor pose is read from the history at submission, so the path is the one an immediate
integration gives, bit for bit. Times in seconds.
"""
from __future__ import annotations

import numpy as np

from hermite_vla_ros.executor.path import ChunkPath, StepTimes


class DeferredChunk(StepTimes):
    """A validated chunk and its anchor; integrated on demand.

    Args:
        seq: acceptance sequence number.
        chunk: the validated chunk (T, 7n), float64 (kept; the caller's array is not).
        stamp: observation stamp (s, motion time).
        dt: chunk step period (s).
        anchor_p, anchor_q: commanded pose at ``stamp``, (n, 3) m and (n, 4) xyzw.
        cubic: C1 cubic translation between steps (``executor.interpolation``).
    """

    STAGES = ("integrate", "rows")
    """What :meth:`advance` does, one per call."""

    def __init__(self, seq: int, chunk: np.ndarray, stamp: float, dt: float,
                 anchor_p: np.ndarray, anchor_q: np.ndarray, cubic: bool) -> None:
        self.seq, self.stamp, self.dt = seq, float(stamp), float(dt)
        self.T = int(chunk.shape[0])
        self._chunk, self._anchor, self._cubic = chunk, (anchor_p, anchor_q), cubic
        self._path: ChunkPath | None = None
        self._stage = 0

    @property
    def ready(self) -> bool:
        """Every stage done (the path is integrated and its float rows built)."""
        return self._stage >= len(self.STAGES)

    def advance(self) -> bool:
        """Run the next stage; False when there was none left."""
        if self._stage == 0:
            self._integrate()
        elif self._stage == 1:
            self._path.prepare()
        else:
            return False
        self._stage += 1
        return True

    @property
    def path(self) -> ChunkPath:
        """The integrated path (integrating now if no tick did it yet)."""
        if self._path is None:
            self._integrate()
            self._stage = max(self._stage, 1)
        return self._path

    def _integrate(self) -> None:
        p, q = self._anchor
        self._path = ChunkPath.integrate(self.seq, self._chunk, self.stamp, self.dt, p, q,
                                         cubic=self._cubic)
        self._chunk = None
