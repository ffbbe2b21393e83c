"""driver_node's pure tick core: command freshness, hold latch, lock-step gate, pacing."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.driver.tick import CommandBuffer, Pacer, task_status_text
from robot_drivers.base import ArmState, RobotState
from vla_contracts.poses import Pose


def _state(pos, gripper=0.3, arms=("arm",)):
    a = ArmState(("j1",), np.zeros(1), np.zeros(1), Pose(np.asarray(pos, float), np.array([0, 0, 0, 1.0])),
                 np.zeros(6), gripper)
    return RobotState(0.0, {arm: a for arm in arms})


def _pose(x):
    return Pose(np.array([x, 0.0, 0.5]), np.array([0, 0, 0, 1.0]))


def test_nothing_commanded_before_first_command():
    buf = CommandBuffer(("arm",), 0.25, lockstep=True)
    d = buf.decide(_state([0.4, 0, 0.5]), sim_now=1.0, wall_now=0.0)
    assert d.targets == {} and d.holding == ()


def test_lockstep_age_is_sim_time_and_hold_latches_measured_pose():
    buf = CommandBuffer(("arm",), 0.25, lockstep=True)
    buf.put_pose("arm", _pose(0.5), stamp_s=1.0, wall_s=100.0)
    buf.put_gripper("arm", 0.9)
    d = buf.decide(_state([0.45, 0, 0.5]), sim_now=1.2, wall_now=999.0)  # wall age irrelevant
    assert d.holding == () and d.targets["arm"].pose.position[0] == 0.5
    assert d.targets["arm"].gripper == 0.9
    d = buf.decide(_state([0.47, 0, 0.5]), sim_now=1.3, wall_now=999.0)
    assert d.holding == ("arm",) and "0.300 s old" in d.reason and "holding position" in d.reason
    assert d.targets["arm"].pose.position[0] == pytest.approx(0.47)  # measured, latched
    d = buf.decide(_state([0.48, 0, 0.5]), sim_now=1.4, wall_now=999.0)
    assert d.targets["arm"].pose.position[0] == pytest.approx(0.47)  # stays latched
    buf.put_pose("arm", _pose(0.6), stamp_s=1.4, wall_s=0.0)
    d = buf.decide(_state([0.48, 0, 0.5]), sim_now=1.4, wall_now=999.0)
    assert d.holding == () and d.targets["arm"].pose.position[0] == 0.6


def test_wall_clock_age_and_per_arm_hold():
    buf = CommandBuffer(("left", "right"), 0.1, lockstep=False)
    buf.put_pose("left", _pose(0.5), stamp_s=0.0, wall_s=10.0)
    d = buf.decide(_state([0.4, 0, 0.5], arms=("left", "right")), sim_now=0.0, wall_now=10.05)
    assert d.holding == ("right",) and "right: no command" in d.reason
    assert d.targets["right"].gripper == 0.3  # measured gripper when none was commanded
    d = buf.decide(_state([0.4, 0, 0.5], arms=("left", "right")), sim_now=0.0, wall_now=10.2)
    assert d.holding == ("left", "right")


def test_gate_and_errors():
    buf = CommandBuffer(("left", "right"), 0.25, lockstep=True)
    assert not buf.ready_for(0.0)
    buf.put_pose("left", _pose(0.5), 2 / 30, 0.0)
    assert not buf.ready_for(2 / 30)
    buf.put_pose("right", _pose(0.5), 2 / 30, 0.0)
    assert buf.ready_for(2 / 30) and not buf.ready_for(3 / 30)
    buf.put_gripper("left", 1.0)  # grippers in use: the gate also waits for each arm's gripper
    buf.put_pose("left", _pose(0.5), 3 / 30, 0.0)
    buf.put_pose("right", _pose(0.5), 3 / 30, 0.0)
    assert not buf.ready_for(3 / 30)
    buf.put_gripper("left", 1.0)
    assert buf.ready_for(3 / 30)
    buf.clear()
    assert not buf.ready_for(0.0)
    with pytest.raises(ValueError, match=r"unknown arm 'arm'; arms: \['left', 'right'\]"):
        buf.put_pose("arm", _pose(0.5), 0.0, 0.0)
    with pytest.raises(ValueError, match="timeout"):
        CommandBuffer(("arm",), 0.0, lockstep=True)


def test_pacer():
    assert Pacer(0.0).delay(10.0, 0.0) == 0.0
    assert Pacer(1.0).delay(1.0, 0.4) == pytest.approx(0.6)
    assert Pacer(2.0).delay(1.0, 0.4) == pytest.approx(0.1)
    assert Pacer(2.0).delay(1.0, 0.9) == 0.0
    with pytest.raises(ValueError):
        Pacer(-1.0)


def test_task_status_text():
    assert task_status_text(2, 3, False) == "stages=2/3 success=false"
    assert task_status_text(3, 3, True) == "stages=3/3 success=true"
