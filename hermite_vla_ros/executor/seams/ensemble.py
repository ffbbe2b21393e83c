"""``ensemble``: ACT-style temporal ensembling of every chunk covering a tick (numpy only).

Each new chunk joins at once (``W`` only paces the requests); chunk i (0 = oldest still
covering the tick) weighs ``exp(-ensemble_decay * i)``.
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from hermite_vla_ros.executor.path import ChunkPath, PoseSample
from hermite_vla_ros.executor.seams.base import END_TOL_S, SeamStrategy, Takeover, Transition
from vla_contracts.rotations import quat_normalize

if TYPE_CHECKING:
    from hermite_vla_ros.executor.config import ExecutorConfig


def weighted_mean(samples: Sequence[PoseSample], weights: np.ndarray) -> PoseSample:
    """Weighted mean pose of several samples (weights need not be normalised): positions and
    grippers by weighted average, orientations by the normalised weighted quaternion sum
    (signs aligned to the first), accurate for the close orientations chunks predict."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    pos = sum(wi * s.position for wi, s in zip(w, samples))
    grip = sum(wi * s.gripper for wi, s in zip(w, samples))
    ref = samples[0].quat
    acc = np.zeros_like(ref)
    for wi, s in zip(w, samples):
        sign = np.where(np.sum(s.quat * ref, axis=-1, keepdims=True) < 0, -1.0, 1.0)
        acc = acc + wi * sign * s.quat
    return PoseSample(pos, quat_normalize(acc), grip)


def ensemble_weights(n: int, decay: float) -> np.ndarray:
    """ACT temporal-ensembling weights ``exp(-m * i)``, i = 0 for the oldest of ``n`` chunks."""
    return np.exp(-decay * np.arange(n, dtype=np.float64))


class EnsembleSeam(SeamStrategy):
    """Keep every chunk until its last step and sample their weighted mean."""

    keeps_past_chunks = True

    def __init__(self) -> None:
        self._chunks: list[ChunkPath] = []  # oldest first; the last is the running chunk

    def take_over(self, seam: Takeover) -> Transition | None:
        self._chunks.append(seam.new)
        return None

    def sample(self, t: float, active: ChunkPath, config: ExecutorConfig) -> PoseSample:
        live = [c for c in self._chunks if t <= c.end_time + END_TOL_S] or self._chunks[-1:]
        samples = [c.sample(t) for c in live]
        return samples[0] if len(samples) == 1 else weighted_mean(
            samples, ensemble_weights(len(samples), config.ensemble_decay))

    def exhausted(self, now: float, active: ChunkPath | None, in_transition: bool) -> bool:
        self._chunks = [c for c in self._chunks if now <= c.end_time + END_TOL_S]
        return not self._chunks

    def resume(self, active: ChunkPath | None) -> None:
        self._chunks = [active] if active is not None else []

    def clear(self) -> None:
        self._chunks = []
