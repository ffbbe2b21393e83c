"""Workspace box shared by the backends: an EE target outside it becomes a fault.

The box is axis-aligned in the arm's base frame (metres); its corners are
``driver.workspace_min`` / ``driver.workspace_max`` (robot_drivers/config.py). Pure numpy.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from robot_drivers.config import DriverConfig

_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class WorkspaceBox:
    """Axis-aligned box an EE target position must lie in (base frame).

    Attributes:
        lower: minimum x, y, z (m).
        upper: maximum x, y, z (m); every component must exceed ``lower``'s.
    """

    lower: tuple[float, float, float] = (-0.9, -0.9, -0.05)
    upper: tuple[float, float, float] = (0.9, 0.9, 1.0)

    def __post_init__(self) -> None:
        for axis, lo, hi in zip(_AXES, self.lower, self.upper):
            if not lo < hi:
                raise ValueError(
                    f"workspace lower.{axis} = {lo} must be below upper.{axis} = {hi}"
                )

    def violation(self, position: np.ndarray) -> str | None:
        """Why ``position`` (3,) m is outside the box, or None when it is inside.

        Non-finite or wrongly shaped positions are always a violation.
        """
        p = np.asarray(position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            return f"target position {p.tolist()} is not 3 finite numbers"
        bad = [
            f"{axis}={v:.4f} outside [{lo}, {hi}]"
            for axis, v, lo, hi in zip(_AXES, p, self.lower, self.upper)
            if not lo <= v <= hi
        ]
        if not bad:
            return None
        return f"target outside workspace box: {', '.join(bad)} (m, base frame)"

    @classmethod
    def from_driver_config(cls, config: "DriverConfig") -> "WorkspaceBox":
        """The box of ``driver.workspace_min`` / ``driver.workspace_max``."""
        return cls(lower=tuple(config.workspace_min), upper=tuple(config.workspace_max))

    def contains(self, position: np.ndarray) -> bool:
        """True when ``position`` passes :meth:`violation`."""
        return self.violation(position) is None
