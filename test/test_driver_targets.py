"""The one target check (robot_drivers/targets.py) words every backend's faults exactly as the
backends did before it moved into ``Driver.command``: codes, reasons and arm-set errors."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.driver.ros2_control_bridge import Ros2ControlBridge
from robot_drivers.arx_driver import ArxDriver
from robot_drivers.base import Driver, DriverError
from robot_drivers.franka_driver import FrankaDriver
from robot_drivers.mujoco_sim.driver import MujocoDriver
from robot_drivers.targets import TargetRules, arms_error, target_fault
from robot_drivers.workspace import WorkspaceBox
from vla_contracts.poses import EETarget, Pose

BOX = WorkspaceBox()
Q = np.array([0.0, 0.0, 0.0, 1.0])
INSIDE = np.array([0.4, 0.0, 0.3])
MUJOCO, FRANKA, ARX = MujocoDriver.target_rules, FrankaDriver.target_rules, ArxDriver.target_rules
ROS2 = Ros2ControlBridge.target_rules


def _t(p=INSIDE, q=Q, g=0.0) -> EETarget:
    return EETarget(Pose(np.asarray(p, float), np.asarray(q, float)), g)


def test_valid_targets_pass_every_rule_set():
    for rules in (MUJOCO, FRANKA, ARX, ROS2):
        assert target_fault(rules, "arm", _t(), BOX) is None


def test_workspace_reasons():
    out = _t(p=[0.4, 0.0, 1.5])
    why = BOX.violation(out.pose.position)
    assert target_fault(MUJOCO, "left", out, BOX) == ("workspace", f"arm 'left': {why}")
    assert target_fault(ARX, "left", out, BOX) == ("workspace", f"arm 'left': {why}")
    assert target_fault(ROS2, "left", out, BOX) == ("workspace", f"arm 'left': {why}")
    assert target_fault(FRANKA, "arm", out, BOX) == ("workspace", why)
    assert "z=1.5000" in why


def test_bad_quaternion_and_gripper_reasons():
    zero = _t(q=[0.0, 0.0, 0.0, 0.0])
    assert target_fault(FRANKA, "arm", zero, BOX) == (
        "bad_target", "target quaternion [0.0, 0.0, 0.0, 0.0] is not a rotation")
    assert target_fault(ROS2, "left", zero, BOX) == (
        "bad_target", "arm 'left': quaternion [0.0, 0.0, 0.0, 0.0] is not a rotation")
    assert target_fault(ARX, "left", zero, BOX) is None  # the SDK's IK judges it
    code, why = target_fault(MUJOCO, "arm", _t(g=1.5), BOX)
    assert code == "bad_target" and why.startswith(
        "arm 'arm': target must be a finite position (3,), a unit quaternion xyzw (4,) and a "
        "gripper in [0, 1]; got ")
    # a non-unit quaternion is only bad for the strict rule; a NaN position is a workspace
    # fault except for the strict rule, which checks finiteness first
    half = _t(q=[0.0, 0.0, 0.0, 0.5])
    assert target_fault(MUJOCO, "arm", half, BOX)[0] == "bad_target"
    assert target_fault(FRANKA, "arm", half, BOX) is None
    nan = _t(p=[np.nan, 0.0, 0.3])
    assert target_fault(MUJOCO, "arm", nan, BOX)[0] == "bad_target"
    assert target_fault(ROS2, "arm", nan, BOX)[0] == "workspace"


def test_arm_set_errors():
    t = {"left": _t()}
    assert arms_error(MUJOCO, t, ("left", "right")) == (
        "command names arms ['left']; this driver has ['left', 'right']")
    assert arms_error(FRANKA, {"other": _t()}, ("arm",)) == (
        "franka: no target for arm 'arm'; got ['other']")
    assert arms_error(FRANKA, {"arm": _t(), "other": _t()}, ("arm",)) is None
    assert arms_error(ARX, {"left": _t(), "x": _t()}, ("left", "right")) == (
        "arx: targets for unknown arms ['x']; arms: ['left', 'right']")
    assert arms_error(ARX, t, ("left", "right")) is None
    assert arms_error(ROS2, {"x": _t()}, ("arm",)) == (
        "ros2_control: targets for unknown arms ['x']; arms: ['arm']")


def test_rules_reject_unknown_names():
    with pytest.raises(ValueError, match=r"\['exact', 'known', 'own'\]"):
        TargetRules(arms="some")
    with pytest.raises(ValueError, match=r"\['strict', 'rotation', 'box'\]"):
        TargetRules(pose="loose")


class _Recording(Driver):
    """A minimal backend: records what ``Driver.command`` lets through to ``_send``."""

    def __init__(self) -> None:
        super().__init__(arms=("left", "right"))
        self.workspace = BOX
        self.sent: list[dict] = []

    def connect(self) -> None: ...
    def close(self) -> None: ...
    def read_state(self): raise NotImplementedError

    def _send(self, targets) -> None:
        self.sent.append(dict(targets))


def test_command_checks_every_target_before_sending_and_the_first_fault_holds():
    d = _Recording()
    d.command({"left": _t(), "right": _t()})
    assert len(d.sent) == 1 and d.fault is None
    d.command({"left": _t(), "right": _t(p=[9.0, 0.0, 0.3])})  # right arm outside the box
    assert len(d.sent) == 1  # nothing was sent, not even the good left target
    assert d.fault is not None and d.fault.code == "workspace" and "'right'" in d.fault.reason
    d.command({"left": _t(p=[np.nan, 0, 0]), "right": _t()})  # while faulted: ignored ...
    assert len(d.sent) == 1 and d.fault.code == "workspace"  # ... the first fault stays
    d.recover()
    d.command({"left": _t(), "right": _t()})
    assert len(d.sent) == 2 and d.fault is None
    with pytest.raises(DriverError, match=r"command names arms \['left'\]"):
        d.command({"left": _t()})
