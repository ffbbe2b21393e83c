"""``crossfade``: the reference fades linearly from the old chunk to the new one over
``blend_steps`` (at most the steps the old chunk still covers); numpy only.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from hermite_vla_ros.executor.motion import Path
from hermite_vla_ros.executor.path import ChunkPath, HoldPath, PoseSample
from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover, Transition
from vla_contracts.rotations import from_rotvecs_f, qmul_f, rel_rotvecs_f

if TYPE_CHECKING:
    from hermite_vla_ros.executor.config import ExecutorConfig


def crossfade(old: PoseSample, new: PoseSample, w: float) -> PoseSample:
    """``(1 - w) * old + w * new``: linear in translation, geodesic in rotation; the gripper
    is the new chunk's (it is absolute and not blended)."""
    p = (1.0 - w) * old.position + w * new.position
    q_old = old.quat.tolist()
    rel = rel_rotvecs_f(list(zip(new.quat.tolist(), q_old)))
    qs = from_rotvecs_f([tuple(w * x for x in r) for r in rel])
    q = np.array([qmul_f(a, b) for a, b in zip(qs, q_old)])
    return PoseSample(p, q, new.gripper.copy())


class CrossfadeSeam(SeamStrategy):
    """Mix old and new chunk with a weight rising linearly from 0 to 1 over the seam; from
    rest the old side is the held pose."""

    def __init__(self) -> None:
        self._fade: tuple[Path, float, float] | None = None  # (old path, t_from s, duration s)

    def take_over(self, seam: Takeover) -> Transition | None:
        self._fade = None
        old = seam.old
        duration = seam.duration_s
        old_path = old if old is not None else HoldPath(seam.start.pose())
        if old is not None:  # fade only over the steps the old chunk still covers
            duration = min(duration, old.end_time - seam.start.t)
        if duration > seam.control_period:
            self._fade = (old_path, seam.start.t, duration)
        return None

    def sample(self, t: float, active: ChunkPath, config: ExecutorConfig) -> PoseSample:
        new = active.sample(t)
        if self._fade is not None:
            old, t_from, duration = self._fade
            w = (t - t_from) / duration
            if w >= 1.0:
                self._fade = None
            else:
                return crossfade(old.sample(t), new, max(w, 0.0))
        return new

    def clear(self) -> None:
        self._fade = None
