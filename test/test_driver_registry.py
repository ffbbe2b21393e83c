"""Driver backends plug in through robot_drivers.registry: one entry per backend names its
factory, its settings class and what it needs from its host; ros2_control is registered from
the ROS side; a toy backend (one class and one register call) is validated by the config and
built by driver_node's factory; capabilities are declared by the driver class."""
from __future__ import annotations

import dataclasses
import inspect
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import get_type_hints

import numpy as np
import pytest

from hermite_vla_ros.config import ConfigError, from_mapping, load_config
from hermite_vla_ros.nodes.driver_node import make_driver
from robot_drivers import registry
from robot_drivers.backend_configs import FrankaConfig
from robot_drivers.base import ArmState, Driver, DriverError, RobotState
from robot_drivers.config import DriverConfig
from robot_drivers.workspace import WorkspaceBox
from vla_contracts.poses import Pose

ROOT = Path(__file__).resolve().parent.parent


@dataclass
class EchoDriver(Driver):
    """Toy backend: one arm that is wherever it was last commanded."""

    workspace: WorkspaceBox = dataclasses.field(
        default_factory=lambda: WorkspaceBox(np.full(3, -1.0), np.full(3, 1.0)))
    pose: Pose = dataclasses.field(default_factory=lambda: Pose(np.zeros(3),
                                                                np.array([0, 0, 0, 1.0])))

    def connect(self) -> None:
        pass

    def close(self) -> None:
        pass

    def read_state(self) -> RobotState:
        arm = ArmState((), np.zeros(0), np.zeros(0), self.pose, np.zeros(6), 0.0)
        return RobotState(0.0, {a: arm for a in self.arms})

    def _send(self, targets) -> None:
        self.pose = next(iter(targets.values())).pose


@pytest.fixture
def echo():
    registry.register(registry.DriverEntry("echo", lambda config, arms: EchoDriver(arms=arms),
                                           None))
    yield "echo"
    registry.unregister("echo")


def test_every_entry_names_the_driver_config_section_of_its_settings_class():
    hints = get_type_hints(DriverConfig)
    assert registry.known_backends() == ["mujoco", "franka", "arx", "ros2_control"]
    for name in registry.known_backends():
        assert hints[name] is registry.entry(name).config_class, name


def _driver_class(name: str) -> type:
    """The class backend ``name``'s factory returns (its return annotation, resolved in the
    factory's module: importing it needs no hardware nor vendor SDK)."""
    factory = registry.entry(name).load()
    ann, ns = inspect.signature(factory).return_annotation, vars(sys.modules[factory.__module__])
    while isinstance(ann, str):  # postponed annotations, possibly quoted once more
        ann = eval(ann, ns)  # noqa: S307 - the module's own annotation
    return ann


def test_the_simulated_flag_matches_the_driver_class():
    from robot_drivers.base import SimulatedDriver

    classes = {n: _driver_class(n) for n in ("mujoco", "franka", "arx", "ros2_control")}
    assert all(issubclass(c, Driver) for c in classes.values()), classes
    for name, cls in classes.items():
        assert registry.entry(name).simulated == issubclass(cls, SimulatedDriver), (name, cls)
    assert registry.entry("mujoco").simulated  # the one simulator among them
    cfg = load_config("franka_sim")
    assert isinstance(registry.create_driver(cfg.driver, ("arm",)), classes["mujoco"])


def test_ros2_control_is_registered_by_hermite_vla_ros_and_needs_the_node():
    e = registry.entry("ros2_control")
    assert e.needs == ("node",) and e.factory.startswith("hermite_vla_ros.driver.")
    # robot_drivers alone (no ROS side imported) does not know it
    code = "import robot_drivers.registry as r; print(r.known_backends())"
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "['mujoco', 'franka', 'arx']"


def test_a_registered_toy_backend_is_configured_and_built(echo):
    with pytest.raises(ConfigError, match=r"driver.backend = 'kuka': must be one of "
                                          r"\['mujoco', 'franka', 'arx', 'ros2_control', 'echo'\]"):
        from_mapping({"driver": {"backend": "kuka"}})
    cfg = load_config("franka_sim")
    cfg = dataclasses.replace(cfg, driver=dataclasses.replace(cfg.driver, backend=echo))
    drv = make_driver(None, cfg)
    assert isinstance(drv, EchoDriver) and drv.arms == ("arm",)
    # capabilities are declared by the class: not paced by stamps, no joint states elsewhere
    assert not drv.paced_by_command_stamps and drv.joint_states_source() is None
    with pytest.raises(DriverError, match="EchoDriver is not paced by command stamps"):
        drv.use_command_stamps(lambda: 0.0)


def test_an_entry_whose_settings_section_has_another_class_is_refused(echo):
    registry.register(registry.DriverEntry("franka2", "robot_drivers.franka_driver:create",
                                           FrankaConfig))
    try:
        with pytest.raises(DriverError, match=r"reads its settings from driver.franka2, which "
                                              r"must be a FrankaConfig; got None"):
            registry.create_driver(DriverConfig(backend="franka2"), ("arm",))
    finally:
        registry.unregister("franka2")
    with pytest.raises(ValueError, match=r"'echo' is empty or taken"):
        registry.register(registry.DriverEntry("echo", "m:f", None))
    with pytest.raises(ValueError, match=r"must be a callable or 'module:function'"):
        registry.register(registry.DriverEntry("other", "nocolon", None))
