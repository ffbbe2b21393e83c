"""MuJoCo stand-in configuration (section ``driver.mujoco``)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MujocoConfig:
    """Placeholder: the drivers issue fills in robot model, scene, cameras, physics rate, ..."""

    robot: str = "panda"
