"""The final limiter's limits and report (:mod:`hermite_vla_ros.executor.limiter`; numpy only):
:class:`Limits` (per-DOF velocity / acceleration / jerk limits and the workspace box),
:class:`GuardReport` (what the limiter changed), the shrink of the limits used inside, the
braking margin of the box, and the cache of constants derived per limits object."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SHRINK = 1.0 - 1e-9
"""The limits used inside are this much tighter (absorbs floating-point round-off)."""

BOX_MARGIN_M = 1e-9
"""Braking aims this far inside the workspace box (m)."""


@dataclass(frozen=True)
class Limits:
    """Per-DOF limits, flat ``(6n,)`` each (per arm x y z roll pitch yaw), and the box.

    Attributes:
        vmax, amax, jmax: velocity, acceleration, jerk limits (m/s.., rad/s..).
        box_lo, box_hi: workspace corners (3,) m, applied to every arm's position.
    """

    vmax: np.ndarray
    amax: np.ndarray
    jmax: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray

    def stopping_reach(self, h: float, speed: np.ndarray | None = None) -> np.ndarray:
        """Upper bound on the distance (m, per DOF) the next step plus the braking policy
        travel from a viable state moving at ``speed`` (m/s, default the limit) at step ``h``
        (s): the box check is skipped farther from a wall. Velocity after the step is at most
        ``u = min(speed + a h, vmax)``; braking adds at most ``a^2 / j`` to it while the
        acceleration turns, over ``2 a / j + 2 h``, then decelerates at ``a``."""
        v, a, j = self.vmax, self.amax, self.jmax
        u = v if speed is None else np.minimum(np.abs(speed) + a * h, v)
        w = u + a * a / j
        return u * h + w * (2 * a / j + 2 * h) + w * w / (2 * a) + 1e-6


@dataclass
class GuardReport:
    """What :func:`guard` changed: ``clamped`` (jerk/acceleration/velocity interval bit),
    ``braked`` (the box braking bit), ``hard_clip`` (position clipped: last resort) and
    ``deviation`` (largest |commanded - desired| position m / rotation rad)."""

    clamped: bool = False
    braked: bool = False
    hard_clip: bool = False
    deviation: float = 0.0

    @property
    def changed(self) -> bool:
        return self.clamped or self.braked or self.hard_clip


_CACHE: dict[tuple[str, int, int], tuple] = {}


def _per_limits(kind: str, lim: Limits, n: int, build):
    """``build(lim, n)``, cached per (kind, limits object, number of arms): constants that do
    not depend on the step ``h`` (it varies from tick to tick on a real clock, so nothing
    is keyed by it)."""
    key = (kind, id(lim), n)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is lim:
        return hit[1]
    value = build(lim, n)
    if len(_CACHE) > 256:
        _CACHE.clear()
    _CACHE[key] = (lim, value)
    return value
