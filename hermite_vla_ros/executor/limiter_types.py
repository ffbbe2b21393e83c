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


@dataclass
class GuardReport:
    """What :func:`guard` changed: ``clamped`` (an axis's jerk/acceleration/velocity
    interval bit), ``braked`` (braking before the box bit), ``braking`` (an axis followed its
    braking certificate: no wish-following command was viable), ``hard_clip`` (position
    clipped to the box: round-off only) and ``deviation`` (largest |commanded - desired|
    position m / rotation rad)."""

    clamped: bool = False
    braked: bool = False
    braking: bool = False
    hard_clip: bool = False
    deviation: float = 0.0

    @property
    def changed(self) -> bool:
        return self.clamped or self.braked or self.braking or self.hard_clip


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
