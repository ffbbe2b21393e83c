"""Driver configuration (section ``driver`` of config/*.yaml)."""
from __future__ import annotations

from dataclasses import dataclass, field

from robot_drivers import registry
from robot_drivers.backend_configs import ArxConfig, FrankaConfig, Ros2ControlConfig
from robot_drivers.mujoco_sim.config import MujocoConfig
from vla_contracts.param_schema import check_params, param


@dataclass(frozen=True)
class DriverConfig:
    """Which backend drives the arm(s), and its settings.

    Attributes:
        backend: a backend of :mod:`robot_drivers.registry`: ``mujoco`` (stand-in),
            ``franka``, ``arx``, or ``ros2_control`` (registered by hermite_vla_ros). Its
            settings are the section of the same name below.
        command_timeout_s: a command older than this makes the driver hold position (s).
        workspace_min: lower corner of the allowed EE position box, arm base frame (m).
        workspace_max: upper corner of the allowed EE position box, arm base frame (m).
            A target outside the box is a fault (code ``workspace``), never clipped silently.
        real_time_factor: driver_node, simulated backends in lock-step: at most this many
            seconds of sim time per wall second (0 = as fast as commands arrive).
        lockstep_wait_s: driver_node, lock-step: how long a tick waits for the executor's
            command before stepping anyway (wall s). 0.25 leaves room for the executor's
            answer on a loaded 2-core machine (docs/performance.md, "Lock-step gate").
    """

    backend: str = "mujoco"
    command_timeout_s: float = param(0.25, gt=0)
    workspace_min: tuple[float, float, float] = (-0.9, -0.9, -0.05)
    workspace_max: tuple[float, float, float] = (0.9, 0.9, 1.0)
    # driver_node settings
    real_time_factor: float = param(1.0, ge=0, allowed="a finite number >= 0 (0 = as fast as "
                                                     "commands arrive)")
    lockstep_wait_s: float = param(0.25, ge=0)
    mujoco: MujocoConfig = field(default_factory=MujocoConfig)
    franka: FrankaConfig = field(default_factory=FrankaConfig)
    arx: ArxConfig = field(default_factory=ArxConfig)
    ros2_control: Ros2ControlConfig = field(default_factory=Ros2ControlConfig)

    def __post_init__(self) -> None:
        registry.check_name(self.backend)
        check_params(self, "driver", skip=("backend",))
        if any(lo >= hi for lo, hi in zip(self.workspace_min, self.workspace_max)):
            raise ValueError(f"driver.workspace_min {list(self.workspace_min)} must be below "
                             f"workspace_max {list(self.workspace_max)} on every axis")
