"""ros2_control bridge backend (``driver.backend: ros2_control``) for arms that already run a
ROS 2 driver (Cybopal, or any arm under ros2_control).

EE targets become joint targets with pinocchio damped-least-squares IK
(``robot_drivers.kinematics.ArmKinematics``) on the configured URDF, published each tick as a
``trajectory_msgs/JointTrajectory`` on the arm's trajectory-controller topic. By default its
points carry the stream's joint velocities and
accelerations (finite differences of the commanded joint targets) and a short look-ahead,
so the controller's quintic interpolation keeps the joint velocity continuous across ticks;
the header stamp is zero (start on receipt) unless ``stamp_trajectories`` (the send time,
ROS clock). ``point_fields: positions`` sends the original one positions-only point at
``point_time_s`` (hermite_vla_ros/driver/joint_stream.py). State comes from the
arm's ``/joint_states`` (joint_state_broadcaster): EE pose and twist are FK of it.

It speaks ROS, so it lives here (not in ``robot_drivers/``) and is built on driver_node's own
node: publishers and the subscription belong to that node and are spun by its executor.

Faults: ``workspace`` (target outside ``driver.workspace_min/max``), ``bad_target``,
``state_timeout`` (no /joint_states for ``state_timeout_s``). connect() fails unless every
arm joint has appeared in /joint_states (several publishers on the topic are merged).
Gripper: commanded on ``gripper_topic`` (Float64) when set; the reported gripper state is
the last commanded value (/joint_states carries no standard gripper closure).
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
from builtin_interfaces.msg import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from hermite_vla_ros.driver.joint_stream import JointStream, StreamPoint
from robot_drivers.base import ArmState, Driver, DriverError, RobotState
from robot_drivers.targets import TargetRules

from vla_contracts.poses import EETarget
from robot_drivers.config import DriverConfig
from robot_drivers.kinematics import ArmKinematics, KinematicsError
from robot_drivers.workspace import WorkspaceBox


def _kinematics(cfg: DriverConfig) -> ArmKinematics:
    rc = cfg.ros2_control
    try:
        if rc.urdf_path:
            return ArmKinematics.from_urdf(rc.urdf_path, rc.ee_frame)
        from robot_drivers.mujoco_sim.presets import get_preset

        p = get_preset("z1")  # labelled 6-DoF kinematic stand-in for Cybopal
        return ArmKinematics.from_urdf(p.urdf_path(), p.ee_frame, posture=np.array(p.home),
                                       tcp_xyz=p.tool_xyz, tcp_rpy=p.tool_rpy)
    except KinematicsError as exc:
        raise DriverError(f"ros2_control: cannot build kinematics: {exc}") from None


def _duration(sec: float) -> Duration:
    ns = int(round(sec * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _point(p: StreamPoint) -> JointTrajectoryPoint:
    msg = JointTrajectoryPoint(positions=[float(v) for v in p.positions],
                               time_from_start=_duration(p.time_from_start))
    if p.velocities is not None:
        msg.velocities = [float(v) for v in p.velocities]
    if p.accelerations is not None:
        msg.accelerations = [float(v) for v in p.accelerations]
    return msg


@dataclass
class _ArmIO:
    kin: ArmKinematics
    joints: tuple[str, ...]  # names as they appear in /joint_states and the trajectory
    traj_pub: object
    grip_pub: object | None
    stream: JointStream
    q_ref: np.ndarray | None = None
    last_stamp: float | None = None  # command stamp of the last trajectory sent
    last_key: bytes = b""  # its EE target
    gripper: float = 0.0


@dataclass
class Ros2ControlBridge(Driver):
    """Driver over ros2_control controllers, on an existing rclpy node.

    Args:
        node: the node that owns the bridge's publishers/subscription (driver_node).
        config: the whole ``driver`` section (``ros2_control`` settings and workspace box).
        arms: arm prefixes; with two or more arms ``controller_topic`` must contain ``{arm}``.
    """

    node: Node | None = None
    config: DriverConfig = field(default_factory=DriverConfig)
    _io: dict[str, _ArmIO] = field(default_factory=dict, init=False, repr=False)
    _joints: dict[str, tuple[float, float]] = field(default_factory=dict, init=False, repr=False)
    _stamp: float = field(default=0.0, init=False, repr=False)
    _msg_wall: float = field(default=-np.inf, init=False, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)
    _sub: object = field(default=None, init=False, repr=False)
    _state: RobotState | None = field(default=None, init=False, repr=False)  # read by command()
    # the newest command's stamp (s, stack clock), set by driver_node; None: arrival times
    command_stamp: Callable[[], float] | None = field(default=None, repr=False)
    target_rules = TargetRules(label="ros2_control", arms="known", pose="rotation")
    paced_by_command_stamps = True

    def __post_init__(self) -> None:
        if self.node is None:
            raise DriverError("ros2_control bridge needs the rclpy node it publishes on")
        rc = self.config.ros2_control
        if len(self.arms) > 1 and "{arm}" not in rc.controller_topic:
            raise DriverError(
                f"driver.ros2_control.controller_topic {rc.controller_topic!r} must contain "
                f"'{{arm}}' for arms {list(self.arms)} (one controller per arm)")
        self.workspace = WorkspaceBox.from_driver_config(self.config)

    def joint_states_source(self) -> str:
        """Topic the arm's own driver publishes joint states on (driver_node does not echo it)."""
        return self.config.ros2_control.joint_states_topic

    def use_command_stamps(self, newest_stamp: Callable[[], float]) -> None:
        """Pace the output by ``newest_stamp`` (read by :meth:`command`: ``command_stamp``)."""
        self.command_stamp = newest_stamp

    def _prefix(self, arm: str) -> str:
        rc = self.config.ros2_control
        if rc.joint_prefix:
            return rc.joint_prefix.format(arm=arm)
        return "" if len(self.arms) == 1 else f"{arm}_"

    # ----------------------------------------------------------------- lifecycle
    def connect(self) -> None:
        """Build IK, create publishers/subscription, wait for the first joint state.

        Raises:
            DriverError: bad URDF / frame, or no /joint_states with every arm joint within
                ``connect_timeout_s``.
        """
        rc, node = self.config.ros2_control, self.node
        for arm in self.arms:
            kin = _kinematics(self.config)
            grip = (node.create_publisher(Float64, rc.gripper_topic.format(arm=arm), 10)
                    if rc.gripper_topic else None)
            self._io[arm] = _ArmIO(
                kin=kin, joints=tuple(self._prefix(arm) + n for n in kin.joint_names),
                traj_pub=node.create_publisher(JointTrajectory,
                                               rc.controller_topic.format(arm=arm), 10),
                grip_pub=grip, stream=JointStream(rc.point_fields, rc.point_time_s,
                                                  rc.lookahead_points))
        self._sub = node.create_subscription(JointState, rc.joint_states_topic, self._on_js, 20)
        deadline = time.monotonic() + rc.connect_timeout_s
        # driver_node connects before its executor spins: spin a private one meanwhile
        ex = None if node.executor is not None else SingleThreadedExecutor(context=node.context)
        try:
            if ex is not None:
                ex.add_node(node)
            while time.monotonic() < deadline:
                if ex is None:
                    time.sleep(0.02)
                else:
                    ex.spin_once(timeout_sec=0.05)
                with self._lock:
                    if not self._missing():
                        return
        finally:
            if ex is not None:
                ex.remove_node(node)
                ex.shutdown()
        missing = self._missing() if self._joints else "no message at all"
        raise DriverError(
            f"ros2_control: no usable {rc.joint_states_topic} within {rc.connect_timeout_s} s "
            f"(missing joints: {missing}); is the arm's ros2_control driver running?")

    def close(self) -> None:
        """Destroy the bridge's publishers and subscription (idempotent)."""
        node, self._io = self.node, {}
        if self._sub is not None:
            node.destroy_subscription(self._sub)
            self._sub = None

    def _on_js(self, msg: JointState) -> None:
        """Merge a joint state (several publishers may share the topic with disjoint joints)."""
        ours = {j for io in self._io.values() for j in io.joints}
        has_vel = len(msg.velocity) == len(msg.name)
        with self._lock:
            hit = False
            for i, name in enumerate(msg.name):
                if name in ours and i < len(msg.position):
                    self._joints[name] = (float(msg.position[i]),
                                          float(msg.velocity[i]) if has_vel else 0.0)
                    hit = True
            if hit:
                self._stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
                self._msg_wall = time.monotonic()

    def _missing(self) -> list[str]:
        return [j for io in self._io.values() for j in io.joints if j not in self._joints]

    # ----------------------------------------------------------------- state
    def _joint_arrays(self, io: _ArmIO) -> tuple[np.ndarray, np.ndarray]:
        q = np.array([self._joints[j][0] for j in io.joints], dtype=float)
        dq = np.array([self._joints[j][1] for j in io.joints], dtype=float)
        return q, dq

    def read_state(self) -> RobotState:
        """FK of the latest /joint_states for every arm (faults on stale or incomplete state).

        Raises:
            DriverError: not connected.
        """
        if not self._io:
            raise DriverError("ros2_control: not connected; call connect() first")
        rc = self.config.ros2_control
        with self._lock:
            age = time.monotonic() - self._msg_wall
            missing = self._missing()
            if missing:  # connect() guarantees every joint arrived once
                raise DriverError(f"ros2_control: {rc.joint_states_topic} lacks joints {missing}")
            arrays = {arm: self._joint_arrays(io) for arm, io in self._io.items()}
            stamp = self._stamp
        if age > rc.state_timeout_s:
            self._latch_fault("state_timeout", f"no {rc.joint_states_topic} for {age:.2f} s "
                              f"(limit {rc.state_timeout_s} s)", stamp)
        arms = {}
        for arm, io in self._io.items():
            q, dq = arrays[arm]
            arms[arm] = ArmState(joint_names=io.joints, joint_positions=q, joint_velocities=dq,
                                 ee_pose=io.kin.fk(q), ee_twist=io.kin.ee_twist(q, dq),
                                 gripper=io.gripper)
        return RobotState(stamp=stamp, arms=arms)

    # ----------------------------------------------------------------- commands
    def _refresh(self) -> None:
        self._state = self.read_state()

    def _fault_stamp(self, arm: str) -> float:
        return self._state.stamp

    def _send(self, targets: Mapping[str, EETarget]) -> None:
        """IK each arm's EE target and publish the joint trajectory to its controller.

        With a ``command_stamp`` source (driver_node's newest command stamp, stack clock),
        a tick that brings no new command publishes nothing: the running trajectory and
        its look-ahead go on (a repeated stamp with another pose, the driver holding, is
        sent at rest)."""
        state = self._state
        dt = self.config.ros2_control.point_time_s
        stamp = self.command_stamp() if self.command_stamp is not None else None
        if stamp is not None and not np.isfinite(stamp):
            stamp = None
        now = time.monotonic()
        stack_now = self.node.get_clock().now().nanoseconds * 1e-9  # the stamps' clock
        for arm, t in targets.items():
            io = self._io[arm]
            key = (np.asarray(t.pose.position, dtype=float).tobytes()
                   + np.asarray(t.pose.quat_xyzw, dtype=float).tobytes())
            repeat = stamp is not None and stamp == io.last_stamp
            if not (repeat and key == io.last_key):
                if repeat:  # same command stamp, another pose: a hold, sent at rest
                    io.stream.reset()
                q_now = state.arms[arm].joint_positions
                start = io.q_ref if io.q_ref is not None else q_now
                io.q_ref = io.kin.solve_ik(start, t.pose, dt)
                pts = io.stream.points(io.q_ref, now, None if repeat else stamp, stack_now)
                if pts:  # none: a burst's second command, the running trajectory covers it
                    traj = JointTrajectory(joint_names=list(io.joints))
                    traj.points = [_point(p) for p in pts]
                    rc = self.config.ros2_control
                    if rc.stamp_trajectories and io.stream.fields != "positions":
                        traj.header.stamp = self.node.get_clock().now().to_msg()
                    io.traj_pub.publish(traj)
                io.last_stamp, io.last_key = stamp, key
            io.gripper = float(np.clip(t.gripper, 0.0, 1.0))
            if io.grip_pub is not None:
                io.grip_pub.publish(Float64(data=io.gripper))

    def recover(self) -> None:
        """Clear the fault; IK restarts from the measured joints."""
        for io in self._io.values():
            io.q_ref = None
            io.stream.reset()
            io.last_stamp, io.last_key = None, b""
        self._fault = None


def create(config: DriverConfig, arms: tuple[str, ...], node: Node) -> Ros2ControlBridge:
    """Registry factory (``driver.backend: ros2_control``, :mod:`hermite_vla_ros.driver.backends`):
    an unconnected bridge on the hosting ``node``."""
    return Ros2ControlBridge(node=node, config=config, arms=tuple(arms))
