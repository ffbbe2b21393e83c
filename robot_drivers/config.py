"""Driver configuration (section ``driver`` of config/*.yaml)."""
from __future__ import annotations

from dataclasses import dataclass, field

from robot_drivers.backend_configs import ArxConfig, FrankaConfig, Ros2ControlConfig
from robot_drivers.mujoco_sim.config import MujocoConfig


@dataclass(frozen=True)
class DriverConfig:
    """Which backend drives the arm(s), and its settings.

    Attributes:
        backend: ``mujoco`` (stand-in), ``franka``, ``arx`` or ``ros2_control``.
        command_timeout_s: a command older than this makes the driver hold position (s).
    """

    backend: str = "mujoco"
    command_timeout_s: float = 0.25
    mujoco: MujocoConfig = field(default_factory=MujocoConfig)
    franka: FrankaConfig = field(default_factory=FrankaConfig)
    arx: ArxConfig = field(default_factory=ArxConfig)
    ros2_control: Ros2ControlConfig = field(default_factory=Ros2ControlConfig)
