"""Configuration of the hardware backends (sections ``driver.franka``, ``driver.arx``,
``driver.ros2_control``)."""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class FrankaConfig:
    """Placeholder: franky-control backend settings."""

    host: str = "127.0.0.1"


@dataclass(frozen=True)
class ArxConfig:
    """Placeholder: ARX vendor SDK backend settings."""

    model: str = "X5"


@dataclass(frozen=True)
class Ros2ControlConfig:
    """Placeholder: ros2_control bridge settings."""

    controller_topic: str = "/joint_trajectory_controller/joint_trajectory"
