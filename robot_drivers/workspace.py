"""Workspace box shared by the hardware backends: EE targets outside it become a fault.

The box is axis-aligned in the arm's base frame (metres). Pure numpy, no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class WorkspaceBox:
    """Axis-aligned box an EE target position must lie in (base frame).

    Attributes:
        lower: minimum x, y, z (m).
        upper: maximum x, y, z (m); every component must exceed ``lower``'s.
        enabled: false turns the check off (e.g. for a protocol test that wants the robot's own
            planner to reject a target).
    """

    lower: tuple[float, float, float] = (0.2, -0.5, 0.02)
    upper: tuple[float, float, float] = (0.8, 0.5, 0.8)
    enabled: bool = True

    def __post_init__(self) -> None:
        for axis, lo, hi in zip(_AXES, self.lower, self.upper):
            if not lo < hi:
                raise ValueError(
                    f"workspace lower.{axis} = {lo} must be below upper.{axis} = {hi}"
                )

    def violation(self, position: np.ndarray) -> str | None:
        """Why ``position`` (3,) m is outside the box, or None when it is inside.

        Non-finite positions are always a violation, even with the check disabled.
        """
        p = np.asarray(position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            return f"target position {p.tolist()} is not 3 finite numbers"
        if not self.enabled:
            return None
        bad = [
            f"{axis}={v:.4f} outside [{lo}, {hi}]"
            for axis, v, lo, hi in zip(_AXES, p, self.lower, self.upper)
            if not lo <= v <= hi
        ]
        if not bad:
            return None
        return f"target outside workspace box: {', '.join(bad)} (m, base frame)"

    def contains(self, position: np.ndarray) -> bool:
        """True when ``position`` passes :meth:`violation`."""
        return self.violation(position) is None
