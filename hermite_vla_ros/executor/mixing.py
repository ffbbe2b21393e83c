"""Pose mixing for the ``crossfade`` and ``ensemble`` strategies (numpy only)."""
from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from hermite_vla_ros.executor.path import PoseSample
from vla_contracts.rotations import from_rel_rotvec, quat_normalize, rel_rotvec


def crossfade(old: PoseSample, new: PoseSample, w: float) -> PoseSample:
    """``(1 - w) * old + w * new``: linear in translation, geodesic in rotation; the gripper
    is the new chunk's (it is absolute and not blended)."""
    p = (1.0 - w) * old.position + w * new.position
    q = from_rel_rotvec(w * rel_rotvec(new.quat, old.quat), old.quat)
    return PoseSample(p, q, new.gripper.copy())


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


class FunctionPath:
    """Adapter giving a pose function ``f(t) -> PoseSample`` the path interface
    (``velocity`` by a forward difference over ``eps`` seconds)."""

    def __init__(self, f: Callable[[float], PoseSample], eps: float = 1e-4) -> None:
        self._f = f
        self._eps = eps

    def sample(self, t: float) -> PoseSample:
        return self._f(t)

    def velocity(self, t: float) -> np.ndarray:
        a, b = self._f(t), self._f(t + self._eps)
        lin = (b.position - a.position) / self._eps
        ang = rel_rotvec(b.quat, a.quat) / self._eps
        return np.concatenate([lin, ang], axis=-1)
