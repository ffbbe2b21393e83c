"""driver_node over the MuJoCo stand-in, in-process: real rclpy nodes over FastDDS on
localhost, a private context (conftest ``ros``), one executor spinning the driver node and a
small client node that plays the executor (commands stamped with the /clock it receives).
Every wait is on the message or state it needs (ros_fixtures.wait_for, generous deadline)."""
from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Image, JointState  # noqa: E402
from std_msgs.msg import Float64, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from vla_contracts import topics as T  # noqa: E402
from hermite_vla_ros.config import load_config  # noqa: E402
from hermite_vla_ros.messages import from_stamp, msg_to_pose, pose_to_msg  # noqa: E402
from hermite_vla_ros.nodes.driver_node import DriverNode  # noqa: E402
from robot_drivers.base import Pose  # noqa: E402
from ros_fixtures import call_service, driver_received_after, values_of, wait_for  # noqa: E402

pytestmark = pytest.mark.timeout(240)


def _cfg(**driver):
    cfg = load_config("franka_sim")
    mj = dataclasses.replace(cfg.driver.mujoco, camera_width=64, camera_height=48,
                             camera_hz=10.0, cameras=("scene",))
    settings = {"real_time_factor": 0.0, "command_timeout_s": 0.2, "lockstep_wait_s": 0.05,
                **driver}
    drv = dataclasses.replace(cfg.driver, mujoco=mj, **settings)
    return dataclasses.replace(cfg, driver=drv)


class Client:
    """Plays the executor: records what driver_node publishes, commands on each /clock tick."""

    def __init__(self, ros, frame_id="base"):
        self.node = ros.node("driver_node_test_client")
        self.lock = threading.RLock()
        self.clock, self.poses, self.images, self.task, self.diag, self.joints = [], [], [], [], [], []
        self.target: Pose | None = None  # None: send nothing (a stalled executor)
        self.gripper: float | None = None  # also send this gripper command each tick
        self.frame_id = frame_id
        n = self.node
        self.pub = n.create_publisher(PoseStamped, T.ee_command("arm"), 10)
        self.grip = n.create_publisher(Float64, T.gripper_command("arm"), 10)
        n.create_subscription(Clock, T.CLOCK, self._on_clock, 10)
        n.create_subscription(PoseStamped, T.ee_pose("arm"), lambda m: self._add(self.poses, m), 10)
        n.create_subscription(Image, T.camera_image("scene"), lambda m: self._add(self.images, m), 10)
        n.create_subscription(String, T.TASK_STATUS, lambda m: self._add(self.task, m.data), 10)
        n.create_subscription(DiagnosticArray, T.DIAGNOSTICS, lambda m: self._add(self.diag, m), 10)
        n.create_subscription(JointState, T.JOINT_STATES, lambda m: self._add(self.joints, m), 10)
        self.grip_state = []
        n.create_subscription(Float64, T.gripper_state("arm"),
                              lambda m: self._add(self.grip_state, m.data), 10)
        self.reset = n.create_client(Trigger, T.DRIVER_RESET)
        self.recover = n.create_client(Trigger, T.DRIVER_RECOVER)

    def _add(self, lst, item):
        with self.lock:
            lst.append(item)

    def _on_clock(self, msg):
        t = from_stamp(msg.clock)
        with self.lock:
            self.clock.append(t)
            target, gripper, frame_id = self.target, self.gripper, self.frame_id
        if target is not None:
            self.pub.publish(pose_to_msg(target, t, frame_id))
            if gripper is not None:
                self.grip.publish(Float64(data=gripper))

    def aim(self, target: Pose) -> float:
        """Command ``target`` from the next tick on; returns the /clock stamp after which
        every command carries it."""
        with self.lock:
            self.target = target
            return self.clock[-1] if self.clock else float("-inf")

    def latest_pose(self) -> Pose:
        with self.lock:
            return msg_to_pose(self.poses[-1])[0]

    def wait(self, pred, what: str, timeout: float = 60.0):
        """Wait (under the client's lock) until ``pred()`` holds; raises naming ``what``."""
        return wait_for(pred, timeout, what=what, lock=self.lock,
                        detail=lambda: f"{len(self.clock)} /clock ticks, {len(self.poses)} poses, "
                                       f"last diag {self.diag[-1].status[0].message if self.diag else None!r}")

    def level(self) -> int | None:
        """The level of the newest /diagnostics status (None before the first)."""
        return self.diag[-1].status[0].level if self.diag else None

    def last_diag(self) -> DiagnosticStatus:
        with self.lock:
            return self.diag[-1].status[0]


@pytest.fixture
def stack(request, ros):
    cfg = request.param if hasattr(request, "param") else _cfg()
    node = ros.make(DriverNode, cfg, before_stop="close")
    client = Client(ros)
    ros.spin()
    return node, client


# a long lock-step wait: a tick only steps without its command if that command never came
@pytest.mark.parametrize("stack", [_cfg(lockstep_wait_s=2.0)], indirect=True)
def test_lockstep_tracks_commands_and_publishes_state(stack):
    node, c = stack
    c.wait(lambda: len(c.poses) > 0, "the first /arm/ee_pose")
    p0 = c.latest_pose()
    goal = Pose(p0.position + np.array([0.0, 0.04, -0.03]), p0.quat_xyzw)
    c.gripper = 1.0
    c.target = goal
    c.wait(lambda: len(c.clock) > 5, "6 /clock ticks")
    released, timeouts = node.gate_released, node.gate_timeouts
    c.wait(lambda: len(c.clock) > 65, "66 /clock ticks")
    c.target = None
    # the gate opened on the executor's command each tick, not on the lockstep_wait_s timeout
    assert node.gate_released - released >= 55 and node.gate_timeouts - timeouts <= 2
    with c.lock:
        ticks = np.array(c.clock)
    # lock-step: /clock advances in exact control periods, one per tick, never skipping
    d = np.diff(ticks[ticks > 0])
    assert np.allclose(d[d > 0], 1 / 30, atol=1e-6) and np.all(d >= 0)
    err = np.linalg.norm(c.latest_pose().position - goal.position)
    assert err < 0.003, f"EE {err * 1e3:.2f} mm from the commanded target"
    c.wait(lambda: c.joints and c.images and c.task and c.grip_state and c.diag,
           "joint states, an image, task status, gripper state and diagnostics")
    with c.lock:
        js, img, task, grip = c.joints[-1], c.images[-1], c.task[-1], c.grip_state[-1]
    assert len(js.name) == 7 and len(js.position) == 7
    assert grip > 0.5  # the gripper command was applied (1 = closed)
    assert (img.encoding, img.height, img.width, img.step, len(img.data)) == ("rgb8", 48, 64, 192, 48 * 64 * 3)
    assert task.startswith("stages=0/3 success=false")
    assert c.last_diag().level == DiagnosticStatus.OK


def test_stale_command_holds_position(stack):
    node, c = stack
    c.wait(lambda: len(c.poses) > 0, "the first /arm/ee_pose")
    p0 = c.latest_pose()
    c.target = Pose(p0.position + np.array([0.0, 0.0, 0.05]), p0.quat_xyzw)
    c.wait(lambda: len(c.clock) > 10, "11 /clock ticks")
    c.target = None  # executor stalls; the last command was moving the arm up
    c.wait(lambda: c.level() == DiagnosticStatus.WARN, "a WARN diagnostic (stale command)")
    assert "holding position" in c.last_diag().message
    held = c.latest_pose().position
    n = len(c.clock)
    # lock-step keeps stepping after lockstep_wait_s without commands
    c.wait(lambda: len(c.clock) > n + 20, "20 more /clock ticks while holding")
    assert np.linalg.norm(c.latest_pose().position - held) < 0.003
    # commands resume -> OK again
    c.target = Pose(held, p0.quat_xyzw)
    c.wait(lambda: c.level() == DiagnosticStatus.OK, "an OK diagnostic once commands resume")


def test_workspace_fault_recover_and_reset_episode(stack):
    node, c = stack
    c.wait(lambda: len(c.poses) > 0, "the first /arm/ee_pose")
    p0 = c.latest_pose()
    c.target = Pose(np.array([p0.position[0], p0.position[1], 1.2]), p0.quat_xyzw)  # z > 0.8
    c.wait(lambda: c.level() == DiagnosticStatus.ERROR, "an ERROR diagnostic (workspace)")
    st = c.last_diag()
    assert "workspace" in st.message and values_of(st)["fault_code"] == "workspace"
    driver_received_after(node, c.aim(Pose(p0.position + np.array([0.0, 0.02, 0.0]), p0.quat_xyzw)),
                          "driver_node to receive a target inside the workspace")
    resp = call_service(c.recover)
    assert resp.success, resp.message
    c.wait(lambda: c.level() == DiagnosticStatus.OK, "an OK diagnostic after /driver/recover")
    c.wait(lambda: np.linalg.norm(c.latest_pose().position - c.target.position) < 0.003,
           "the EE within 3 mm of the target after recovery")
    c.target = None
    resp = call_service(c.reset)
    assert resp.success and "pot" in resp.message.lower(), resp.message
    n = len(c.clock)
    c.wait(lambda: len(c.clock) > n + 3, "3 /clock ticks after the reset")
    assert node.driver.sim_time < 0.5  # the driver's sim time restarted with the episode ...
    with c.lock:
        assert np.all(np.diff(c.clock) >= 0)  # ... but /clock never runs backwards


def test_bad_commands_rejected_with_reason(stack):
    node, c = stack
    c.wait(lambda: len(c.poses) > 0, "the first /arm/ee_pose")
    p0 = c.latest_pose()
    c.frame_id = "world"
    c.target = Pose(p0.position + np.array([0.0, 0.05, 0.0]), p0.quat_xyzw)
    c.grip.publish(Float64(data=3.0))

    def rejected():
        return int(values_of(c.diag[-1].status[0])["rejected_commands"])

    c.wait(lambda: c.diag and rejected() >= 2, "rejected_commands >= 2 on /diagnostics")
    c.target = None
    assert np.linalg.norm(c.latest_pose().position - p0.position) < 0.003  # nothing applied


def test_unknown_backend_lists_all_including_ros2_control():
    from hermite_vla_ros.nodes.driver_node import make_driver
    from robot_drivers.base import DriverError

    with pytest.raises(ValueError, match=r"driver.backend = 'kuka': must be one of "
                                         r"\['mujoco', 'franka', 'arx', 'ros2_control'\]"):
        _cfg(backend="kuka")
    with pytest.raises(DriverError, match=r"'ros2_control' needs \['node'\] from its host"):
        make_driver(None, _cfg(backend="ros2_control"))  # the ROS-side backend needs the node


def test_dual_arm_lockstep_one_prefix_per_arm(ros):
    cfg = load_config("bimanual_sim")
    mj = dataclasses.replace(cfg.driver.mujoco, cameras=("wrist",), camera_width=32,
                             camera_height=32)
    cfg = dataclasses.replace(cfg, driver=dataclasses.replace(
        cfg.driver, mujoco=mj, real_time_factor=0.0, lockstep_wait_s=2.0))
    node = ros.make(DriverNode, cfg, before_stop="close")
    probe = ros.node("dual_arm_probe")
    lock = threading.Lock()
    poses = {"left": [], "right": []}
    joints, images, start = [], [], {}
    pubs = {a: probe.create_publisher(PoseStamped, T.ee_command(a), 10) for a in poses}
    for a in poses:
        probe.create_subscription(PoseStamped, T.ee_pose(a), lambda m, a=a: poses[a].append(m), 10)
    probe.create_subscription(JointState, T.JOINT_STATES, joints.append, 10)
    probe.create_subscription(Image, T.camera_image("right_wrist"), images.append, 10)

    def on_clock(msg):
        with lock:
            if len(start) != 2:
                return
            t = from_stamp(msg.clock)  # command both arms at every tick: left up, right sideways
            for a, d in (("left", [0.0, 0.0, 0.03]), ("right", [0.0, 0.03, 0.0])):
                pubs[a].publish(pose_to_msg(Pose(start[a].position + d, start[a].quat_xyzw), t, "base"))

    probe.create_subscription(Clock, T.CLOCK, on_clock, 10)
    ros.spin()
    wait_for(lambda: all(poses.values()), 90, what="the first ee_pose of both arms")
    with lock:
        for a in poses:
            start[a] = msg_to_pose(poses[a][-1])[0]
        n0 = node.gate_released
    wait_for(lambda: node.gate_released >= n0 + 45, 90,
             what="45 lock-step ticks released by both arms' commands",
             detail=lambda: f"released {node.gate_released - n0}, timeouts {node.gate_timeouts}")
    for a, d in (("left", [0.0, 0.0, 0.03]), ("right", [0.0, 0.03, 0.0])):
        err = np.linalg.norm(msg_to_pose(poses[a][-1])[0].position - (start[a].position + d))
        assert err < 0.003, f"{a}: {err * 1e3:.2f} mm"
    names = list(joints[-1].name)
    assert len(names) == 14 and names[0].startswith("left_") and names[7].startswith("right_")
    wait_for(lambda: images, what="an image on /camera/right_wrist")
    assert images[-1].width == 32
