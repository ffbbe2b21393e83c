"""ros2_control bridge through driver_node over FastDDS on localhost: in-process for the IK,
fault and timeout checks; as its own process (as the stack starts it) for the stream's
smoothness, which one starved Python process cannot carry at 30 Hz.

ros2_control itself is not installed here (no controller_manager), so a small node stands in
for the arm's ``joint_trajectory_controller`` + ``joint_state_broadcaster`` at exactly their
ROS interface: it takes ``trajectory_msgs/JointTrajectory`` on the controller topic,
samples it as JTC does (test/jtc_standin.py) and publishes ``/joint_states`` at 100 Hz.
IK is the real pinocchio DLS on the Z1 URDF (the Cybopal stand-in)."""
from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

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
from jtc_standin import JtcModel, velocity_steps  # noqa: E402
from ros_fixtures import TargetStreamer, call_service, driver_received_after, wait_for  # noqa: E402

pytestmark = pytest.mark.timeout(240)
ROOT = Path(__file__).resolve().parent.parent
TOPIC = "/arm_controller/joint_trajectory"


class ControllerStandIn:
    """joint_trajectory_controller + joint_state_broadcaster at their topic interface.

    The trajectory is sampled as JTC does (test/jtc_standin.py: each new trajectory starts
    from the controller's own state; linear / cubic / quintic by the fields the points
    carry); every 100 Hz tick publishes the sampled positions and velocities and records
    the velocities (``samples``: (monotonic s, velocities))."""

    def __init__(self, ros, joints, q0):
        self.node = ros.node("ros2_control_stand_in")
        self.joints = list(joints)
        self.q0 = np.array(q0, dtype=float)
        self.jtc = JtcModel(self.q0)
        self.q = np.array(q0, dtype=float)
        self.received: list[JointTrajectory] = []
        self.samples: list[tuple[float, np.ndarray]] = []
        self.rx: list[tuple] = []  # (monotonic s, points, start) of each trajectory
        self.publishing = True
        self.lock = threading.Lock()
        self.pub = self.node.create_publisher(JointState, T.JOINT_STATES, 10)
        self.node.create_subscription(JointTrajectory, TOPIC, self._on_traj, 10)
        self.node.create_timer(0.01, self._tick)

    def _on_traj(self, msg):
        idx = [msg.joint_names.index(j) for j in self.joints]

        def field(values):
            return np.array(values)[idx] if len(values) else None

        points = [(p.time_from_start.sec + p.time_from_start.nanosec * 1e-9,
                   field(p.positions), field(p.velocities), field(p.accelerations))
                  for p in msg.points]
        now = time.monotonic()
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        start = None  # a zero stamp: start on receipt; else the stamp on this clock
        if stamp > 0:
            start = now - (self.node.get_clock().now().nanoseconds * 1e-9 - stamp)
        with self.lock:
            self.received.append(msg)
            self.rx.append((now, points, start))
            self.jtc.replace(now, points, start)

    def _tick(self):
        now = time.monotonic()
        with self.lock:
            self.q, v, _ = self.jtc.sample(now)
            self.samples.append((now, v))
            if not self.publishing:
                return
            msg = JointState(name=self.joints, position=[float(x) for x in self.q],
                             velocity=[float(x) for x in v])
        msg.header.stamp = self.node.get_clock().now().to_msg()
        self.pub.publish(msg)


def _bridge(ros, **stream):
    cfg = load_config("cybopal_sim")
    rc = dataclasses.replace(cfg.driver.ros2_control, controller_topic=TOPIC,
                             state_timeout_s=1.0, point_time_s=0.1,  # generous: a loaded host
                             **stream)
    cfg = dataclasses.replace(cfg, driver=dataclasses.replace(
        cfg.driver, backend="ros2_control", ros2_control=rc, command_timeout_s=0.3))
    preset = get_preset("z1")
    from robot_drivers.kinematics import ArmKinematics

    kin = ArmKinematics.from_urdf(preset.urdf_path(), preset.ee_frame)
    ctrl = ControllerStandIn(ros, kin.joint_names, preset.home)
    ros.spin()  # the stand-in spins first: the driver's connect() waits for its state
    node = ros.make(DriverNode, cfg, before_stop="close")
    client = TargetStreamer(ros, "bridge_test_client")
    return node, ctrl, client


@pytest.fixture
def bridge(ros):
    return _bridge(ros)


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
    # the default stream: the target with velocities and accelerations, a look-ahead point,
    # and a last point at rest
    assert list(msg.joint_names) == list(ctrl.joints) and len(msg.points) == 3
    n = len(ctrl.joints)
    assert all(len(p.velocities) == n and len(p.accelerations) == n for p in msg.points)
    assert not any(msg.points[-1].velocities)
    times = [p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in msg.points]
    # the first point leads by LEAD_PERIODS stream periods, then one look-ahead period and
    # half a period to rest; the period is the measured command period (<= MAX_PERIOD_S: a
    # starved in-process run measured 0.635 s for the last point at ~0.13 s per period)
    from hermite_vla_ros.driver.joint_stream import LEAD_PERIODS, MAX_PERIOD_S

    assert 0.0 < times[0] < times[1] < times[2] <= (LEAD_PERIODS + 1.5) * MAX_PERIOD_S + 1e-9
    # driver_node does not echo /joint_states: the arm's own broadcaster is the only publisher
    assert node.count_publishers(T.JOINT_STATES) == 1
    # the bridge declares that it is paced by command stamps: the node handed it the source
    assert node.driver.paced_by_command_stamps
    assert node.driver.command_stamp == node.core.buffer.newest_stamp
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



class _CircleStreamer:
    """Streams a 3 cm EE circle (period 2 s, y-z plane through ``p0``) at 30 Hz on the arm's
    command topic from its own thread (not behind the executor's callbacks), each pose
    computed at its own stamp as the executor's are (``None`` start: hold ``p0``)."""

    def __init__(self, ros, p0):
        from geometry_msgs.msg import PoseStamped

        from hermite_vla_ros.messages import pose_to_msg

        self.node, self.p0, self.start = ros.node("circle_streamer"), p0, None
        self.stop = threading.Event()
        pub = self.node.create_publisher(PoseStamped, T.ee_command("arm"), 10)

        def run():
            next_t = time.monotonic()
            while not self.stop.is_set():
                now = self.node.get_clock().now().nanoseconds * 1e-9
                pos = self.p0.position
                if self.start is not None:
                    w = 2 * np.pi * (now - self.start) / 2.0
                    pos = pos + 0.03 * np.array([0.0, np.sin(w), 1 - np.cos(w)])
                pub.publish(pose_to_msg(Pose(pos, self.p0.quat_xyzw), now, "base"))
                next_t = max(next_t + 1.0 / 30.0, time.monotonic())
                self.stop.wait(next_t - time.monotonic())

        self.thread = threading.Thread(target=run, daemon=True)
        self.thread.start()


@dataclasses.dataclass(frozen=True)
class Smoothness:
    """The stand-in controller's joint velocity over a window: largest joint velocity step
    per 1 ms sample (rad/s): median over the replacements (the sample across each receipt),
    p99 and largest over the window; trajectories received in it and the longest gap (ms)."""

    at_replacement: float
    p99: float
    largest: float
    n: int
    gap_ms: float

    def __str__(self) -> str:
        return (f"{self.n} trajectories (longest gap {self.gap_ms:.0f} ms), velocity step "
                f"per ms at a replacement {self.at_replacement:.4f}, p99 {self.p99:.4f}, "
                f"largest {self.largest:.4f} rad/s")


def _replay(rx: list[tuple], q0: np.ndarray, t_from: float, t_to: float) -> Smoothness:
    """The controller's joint velocity at 1 kHz over [t_from, t_to] (monotonic s): its
    trajectory replayed from every replacement ``rx`` it received (the 100 Hz timer of a
    loaded host samples unevenly)."""
    jtc = JtcModel(q0)
    ts, vs, i = np.arange(t_from, t_to, 0.001), [], 0
    for t in ts:
        while i < len(rx) and rx[i][0] <= t:
            jtc.replace(*rx[i])
            i += 1
        vs.append(jtc.sample(t)[1])
    steps = velocity_steps(np.array(vs))  # steps[k]: from ts[k] to ts[k + 1]
    got = np.array([r[0] for r in rx if ts[0] < r[0] < ts[-1]])
    at_rx = steps[np.searchsorted(ts, got) - 1]
    return Smoothness(float(np.median(at_rx)), float(np.percentile(steps, 99)),
                      float(steps.max()), len(got), 1e3 * float(np.diff(got).max()))


def _driver_process(ros, tmp_path, fields: str | None):
    """driver_node as the stack starts it (hermite_vla_ros/stack/processes.py): its own
    process, ``config/cybopal_sim.yaml`` as params file, the ros2_control backend and the
    stream form ``fields`` (None: the default) as ``-p`` overrides (what a platform YAML
    would set)."""
    from hermite_vla_ros.ros_env import ros_environment
    from hermite_vla_ros.stack.processes import ProcessGroup, node_command

    overrides = {"driver.backend": "ros2_control", "driver.command_timeout_s": 0.3,
                 "driver.ros2_control.controller_topic": TOPIC,
                 "driver.ros2_control.state_timeout_s": 1.0,  # generous: a loaded host
                 "driver.ros2_control.connect_timeout_s": 30.0}
    if fields is not None:
        overrides["driver.ros2_control.point_fields"] = fields
    env = ros_environment(domain_id=ros.domain_id, log_dir=tmp_path / "ros_logs")
    group = ProcessGroup(env, tmp_path / "logs", cwd=ROOT)
    group.start("driver_node", node_command("driver_node", ROOT / "config" / "cybopal_sim.yaml",
                                            overrides))
    return group


def test_streamed_velocities_make_the_controller_velocity_smooth(ros, tmp_path):
    """A 3 cm EE circle (period 2 s) streamed at 30 Hz through driver_node, run as its own
    process as in deployment, first with ``point_fields: positions`` (the original one
    positions-only point), then with the default form (velocities, accelerations and the
    look-ahead): two driver processes one after the other, same stand-in controller, same
    load. The stand-in JTC's joint velocity (replayed at 1 kHz from the trajectories it
    received, when it received them) steps at every replacement with positions only (linear
    segments re-aimed each tick, a stop at the point when a tick is late) and is smooth
    with the stream's own velocities and the look-ahead (quintic segments from the
    controller's state).

    In one process with the driver (the other tests' fixture) the executor that carries
    commands, trajectories and joint states is starved by the GIL for 100-300 ms at a time
    on a loaded 2-core host (a 2 s window got 25-60 of 60 trajectories); this test's
    process holds only the stand-in, the streamer and one single-threaded executor."""
    from geometry_msgs.msg import PoseStamped

    from hermite_vla_ros.messages import msg_to_pose
    from robot_drivers.kinematics import ArmKinematics

    preset = get_preset("z1")
    kin = ArmKinematics.from_urdf(preset.urdf_path(), preset.ee_frame)
    ctrl = ControllerStandIn(ros, kin.joint_names, preset.home)
    probe = ros.node("ee_pose_probe")
    poses: list = []
    probe.create_subscription(PoseStamped, T.ee_pose("arm"), poses.append, 10)
    ros.spin()
    circle, measured = None, {}
    try:
        for fields in ("positions", None):
            form = fields or "default"
            group = _driver_process(ros, tmp_path / form, fields)
            try:
                n_pose = len(poses)
                wait_for(lambda: len(poses) > n_pose + 5 or group.exited(),
                         what=f"/arm/ee_pose from the driver_node process ({form})",
                         detail=lambda: group.log_tail("driver_node"))
                assert not group.exited(), group.log_tail("driver_node")
                if circle is None:
                    p0 = msg_to_pose(poses[-1])[0]
                    circle = _CircleStreamer(ros, p0)  # holds p0 until it starts
                with ctrl.lock:
                    n_rx = len(ctrl.rx)
                wait_for(lambda: len(ctrl.rx) > n_rx + 5, lock=ctrl.lock,
                         what=f"trajectories from the driver_node process ({form})")
                t0 = time.monotonic()
                circle.start = circle.node.get_clock().now().nanoseconds * 1e-9
                time.sleep(3.0)
                with ctrl.lock:
                    rx = list(ctrl.rx)
                circle.start = None
                measured[form] = _replay(rx, ctrl.q0, t0 + 1.0, t0 + 3.0)
                wait_for(lambda: np.linalg.norm(msg_to_pose(poses[-1])[0].position
                                                - p0.position) < 0.003,
                         what="the EE back at the start")
            finally:
                codes = group.stop_all(["driver_node"], timeout_s=10.0)
            assert codes["driver_node"] == 0, group.log_tail("driver_node")
    finally:
        if circle is not None:
            circle.stop.set()
            circle.thread.join(timeout=2.0)
    old, new = measured["positions"], measured["default"]
    report = "; ".join(f"{f}: {m}" for f, m in measured.items())
    print(report)
    # both driver processes and this one on a loaded 2-core machine (load 4-13): 40-61
    # trajectories of 60 seen, the longest gap 35-190 ms
    assert min(old.n, new.n) >= 30, report
    # measured at load 4-5: at a replacement 0.026-0.035 against 0.0009-0.0013 rad/s per ms,
    # p99 0.035-0.043 against 0.0014-0.0036, largest 0.046-0.25 against 0.0016-0.0045
    assert old.at_replacement > 5 * new.at_replacement, report
    assert old.p99 > 2.5 * new.p99 and old.largest > 5 * new.largest, report
