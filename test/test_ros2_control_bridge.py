"""ros2_control bridge through driver_node, in-process over FastDDS on localhost.

ros2_control itself is not installed here (no controller_manager), so a small node stands in
for the arm's ``joint_trajectory_controller`` + ``joint_state_broadcaster`` at exactly their
ROS interface: it takes ``trajectory_msgs/JointTrajectory`` on the controller topic,
interpolates to the point over its ``time_from_start`` and publishes ``/joint_states`` at
100 Hz. IK is the real pinocchio DLS on the Z1 URDF (the Cybopal stand-in)."""
from __future__ import annotations

import dataclasses
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticStatus  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from vla_contracts import topics as T  # noqa: E402
from hermite_vla_ros.config import load_config  # noqa: E402
from hermite_vla_ros.nodes.driver_node import DriverNode  # noqa: E402
from robot_drivers.base import Pose  # noqa: E402
from robot_drivers.mujoco_sim.presets import get_preset  # noqa: E402
from ros_fixtures import TargetStreamer, call_service, driver_received_after, wait_for  # noqa: E402

pytestmark = pytest.mark.timeout(240)
TOPIC = "/arm_controller/joint_trajectory"


class ControllerStandIn:
    """joint_trajectory_controller + joint_state_broadcaster at their topic interface."""

    def __init__(self, ros, joints, q0):
        self.node = ros.node("ros2_control_stand_in")
        self.joints, self.q = list(joints), np.array(q0, dtype=float)
        self.seg = None  # (t0, q_start, q_goal, duration)
        self.received: list[JointTrajectory] = []
        self.publishing = True
        self.lock = threading.Lock()
        self.pub = self.node.create_publisher(JointState, T.JOINT_STATES, 10)
        self.node.create_subscription(JointTrajectory, TOPIC, self._on_traj, 10)
        self.node.create_timer(0.01, self._tick)

    def _on_traj(self, msg):
        with self.lock:
            self.received.append(msg)
            idx = [msg.joint_names.index(j) for j in self.joints]
            p = msg.points[0]
            dur = p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
            self.seg = (time.monotonic(), self.q.copy(), np.array(p.positions)[idx], dur)

    def _tick(self):
        with self.lock:
            if self.seg is not None:
                t0, qa, qb, dur = self.seg
                a = min(1.0, (time.monotonic() - t0) / max(dur, 1e-3))
                self.q = qa + a * (qb - qa)
            if not self.publishing:
                return
            msg = JointState(name=self.joints, position=[float(v) for v in self.q],
                             velocity=[0.0] * len(self.joints))
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)


@pytest.fixture
def bridge(ros):
    cfg = load_config("cybopal_sim")
    rc = dataclasses.replace(cfg.driver.ros2_control, controller_topic=TOPIC,
                             state_timeout_s=1.0, point_time_s=0.1)  # generous: a loaded host
    cfg = dataclasses.replace(cfg, driver=dataclasses.replace(
        cfg.driver, backend="ros2_control", ros2_control=rc, command_timeout_s=0.3))
    preset = get_preset("z1")
    from robot_drivers.kinematics import ArmKinematics

    kin = ArmKinematics.from_urdf(preset.urdf_path(), preset.ee_frame)
    ctrl = ControllerStandIn(ros, kin.joint_names, preset.home)
    ros.spin(threads=3)  # the stand-in spins first: the driver's connect() waits for its state
    node = ros.make(DriverNode, cfg, before_stop="close")
    client = TargetStreamer(ros, "bridge_test_client")
    return node, ctrl, client


def _call(c: TargetStreamer, name: str):
    return call_service(c.node.create_client(Trigger, name))


def test_ik_to_joint_trajectory_reaches_ee_target(bridge):
    node, ctrl, c = bridge
    wait_for(lambda: c.poses, what="the first /arm/ee_pose")
    p0 = c.pose()
    goal = Pose(p0.position + np.array([0.03, -0.04, 0.02]), p0.quat_xyzw)
    c.target = goal
    wait_for(lambda: np.linalg.norm(c.pose().position - goal.position) < 0.003,
             what="the EE within 3 mm of the target",
             detail=lambda: f"{np.linalg.norm(c.pose().position - goal.position) * 1e3:.1f} mm")
    with ctrl.lock:
        msg = ctrl.received[-1]
    assert list(msg.joint_names) == list(ctrl.joints) and len(msg.points) == 1
    assert msg.points[0].time_from_start.nanosec == 100_000_000
    # driver_node does not echo /joint_states: the arm's own broadcaster is the only publisher
    assert node.count_publishers(T.JOINT_STATES) == 1
    # (a loaded machine can delay a command past command_timeout_s for a moment: wait for OK)
    wait_for(lambda: c.level() == DiagnosticStatus.OK, what="an OK diagnostic")


def test_workspace_fault_recover_and_state_timeout(bridge):
    node, ctrl, c = bridge
    wait_for(lambda: c.poses, what="the first /arm/ee_pose")
    p0 = c.pose()
    c.target = Pose(np.array([0.9, 0.0, 0.2]), p0.quat_xyzw)  # x > 0.7
    wait_for(lambda: c.level() == DiagnosticStatus.ERROR, what="an ERROR diagnostic (workspace)")
    assert "workspace" in c.message()
    # in fault, the bad target keeps coming but nothing reaches the controller. Counted in
    # driver ticks (one /arm/ee_pose each), not seconds: a trajectory already in flight when
    # the target changed may still land during the first 15 ticks; none may during the next 30.
    n = len(c.poses)
    wait_for(lambda: len(c.poses) >= n + 15, what="15 driver ticks in fault (settle)")
    with ctrl.lock:
        n_fault = len(ctrl.received)
    n = len(c.poses)
    wait_for(lambda: len(c.poses) >= n + 30, what="30 more driver ticks in fault")
    with ctrl.lock:
        assert len(ctrl.received) == n_fault, "a trajectory reached the controller in fault"
    driver_received_after(node, c.aim(Pose(p0.position + np.array([0.0, 0.02, 0.0]), p0.quat_xyzw)),
                          "driver_node to receive a target inside the workspace")
    assert _call(c, T.DRIVER_RECOVER).success
    wait_for(lambda: np.linalg.norm(c.pose().position - c.target.position) < 0.003,
             what="the EE within 3 mm of the target after recovery")
    wait_for(lambda: c.level() == DiagnosticStatus.OK, what="an OK diagnostic after recovery")
    resp = _call(c, T.DRIVER_RESET)
    assert not resp.success and "no episode" in resp.message
    ctrl.publishing = False  # the arm's driver died
    wait_for(lambda: c.level() == DiagnosticStatus.ERROR, what="an ERROR diagnostic (no state)")
    assert "state_timeout" in c.message()
