"""driver_node: a thin ROS shell over any ``Driver`` backend (``driver.backend``).

Publishes ``/joint_states``, ``/<arm>/ee_pose``, ``/<arm>/gripper_state``,
``/camera/<name>/image_raw`` (rgb8, when the driver has a new frame), ``/task/status``,
``/clock`` and ``/sim/objects/<name>/pose`` (simulated backends; the objects' poses in the
first arm's base frame, privileged simulator state for ``state``-mode policies),
``/diagnostics`` (faults, holding); subscribes
``/<arm>/ee_command`` (PoseStamped) and ``/<arm>/gripper_command`` (Float64); services
``/driver/reset_episode`` and ``/driver/recover`` (std_srvs/Trigger; commands stamped before
a recovery are dropped, the executor re-anchors on the measured pose). Parameters are the
platform YAML's flat ``ros__parameters`` (``--params-file config/<platform>.yaml``).

The clock, the lock-step / real-time tick loop and the diagnostics state are the pure core
:class:`hermite_vla_ros.driver.loop.DriverLoop` (its docstring explains the clocking); this
node builds the backend, feeds the core the commands it receives and publishes what the core
hands it each tick, every stamp on the stack clock.
"""
from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, String
from std_srvs.srv import Trigger

from vla_contracts import topics as T
from hermite_vla_ros.nodes.node_main import run_node
from hermite_vla_ros.config import ConfigError
from hermite_vla_ros.node_params import NODE_SCHEMAS
from hermite_vla_ros.nodes.param_descriptors import declare_node_parameters
from hermite_vla_ros.driver.loop import DriverLoop
from hermite_vla_ros.messages import diagnostics_msg, msg_to_pose, pose_to_msg, to_stamp
from robot_drivers.base import Driver, DriverError, RobotState
from robot_drivers.registry import create_driver


def make_driver(node: Node | None, cfg) -> Driver:
    """The configured backend (:mod:`robot_drivers.registry`); a backend that needs the node
    (ROS-side, such as ``ros2_control``) is built on ``node``."""
    return create_driver(cfg.driver, tuple(cfg.chunk.arms), node=node)


class DriverNode(Node):
    """One driver, its publishers, command subscriptions and services over a :class:`DriverLoop`."""

    def __init__(self, **kwargs) -> None:
        super().__init__("driver_node", **kwargs)
        self.cfg, _ = declare_node_parameters(self, NODE_SCHEMAS["driver_node"])
        cfg = self.cfg
        self.arms = tuple(cfg.chunk.arms)
        self.frame_id = cfg.chunk.frame_id
        self.driver = make_driver(self, cfg)
        self.driver.connect()
        self.core = DriverLoop(self.driver, cfg, self._publish,
                               lambda: self.get_clock().now().nanoseconds * 1e-9,
                               self._on_failure, commanders=self._commanders)
        if self.driver.paced_by_command_stamps:  # e.g. ros2_control: rates from the stamps
            self.driver.use_command_stamps(self.core.buffer.newest_stamp)
        self._make_io()
        self.core.start()
        self.get_logger().info(
            f"driver_node: backend {cfg.driver.backend!r}, arms {list(self.arms)}, "
            f"{'lock-step' if self.core.lockstep else 'real-time'} at "
            f"{1.0 / self.core.period:g} Hz")

    def _commanders(self) -> bool:
        """Lock-step: some node publishes every arm's ``ee_command`` (else a tick steps at
        once: nobody to wait for)."""
        return all(self.count_publishers(T.ee_command(a)) > 0 for a in self.arms)

    @property
    def gate_released(self) -> int:
        """Lock-step ticks whose command arrived in time."""
        return self.core.gate_released

    @property
    def gate_timeouts(self) -> int:
        """Lock-step ticks stepped after ``driver.lockstep_wait_s`` without the command of a
        commanding executor (ticks nobody was going to answer count as ``lockstep_idle``)."""
        return self.core.gate_timeouts

    # ------------------------------------------------------------------ I/O
    def _make_io(self) -> None:
        echo_joints = self.driver.joint_states_source() == T.JOINT_STATES
        sim = self.core.simulated
        pub = self.create_publisher
        self._pub_joints = None if echo_joints else pub(JointState, T.JOINT_STATES, T.PUBLISH_DEPTH)
        self._pub_pose = {a: pub(PoseStamped, T.ee_pose(a), T.PUBLISH_DEPTH) for a in self.arms}
        self._pub_grip = {a: pub(Float64, T.gripper_state(a), T.PUBLISH_DEPTH) for a in self.arms}
        self._pub_cam = {c: self.create_publisher(Image, T.camera_image(c), T.IMAGE_PUBLISH_DEPTH)
                         for c in self.driver.camera_names()}
        self._pub_diag = self.create_publisher(DiagnosticArray, T.DIAGNOSTICS, T.PUBLISH_DEPTH)
        self._pub_clock = self.create_publisher(Clock, T.CLOCK, T.PUBLISH_DEPTH) if sim else None
        self._pub_task = pub(String, T.TASK_STATUS, T.PUBLISH_DEPTH) if sim else None
        self._pub_obj = {k: pub(PoseStamped, T.object_pose(k), T.PUBLISH_DEPTH)
                         for k in self.core.object_poses()}
        for arm in self.arms:
            self.create_subscription(PoseStamped, T.ee_command(arm),
                                     lambda m, a=arm: self._on_pose(a, m), 10)
            self.create_subscription(Float64, T.gripper_command(arm),
                                     lambda m, a=arm: self._on_gripper(a, m), 10)
        self.create_service(Trigger, T.DRIVER_RESET, self._on_reset)
        self.create_service(Trigger, T.DRIVER_RECOVER, self._on_recover)

    def _on_pose(self, arm: str, msg: PoseStamped) -> None:
        if msg.header.frame_id not in ("", self.frame_id):
            self._reject(f"{T.ee_command(arm)}: frame_id {msg.header.frame_id!r}, expected "
                         f"{self.frame_id!r} (chunk.frame_id) or empty")
            return
        try:
            pose, stamp = msg_to_pose(msg)
        except ValueError as exc:
            self._reject(f"{T.ee_command(arm)}: {exc}")
            return
        self.core.put_pose(arm, pose, stamp)

    def _on_gripper(self, arm: str, msg: Float64) -> None:
        if not 0.0 <= msg.data <= 1.0:
            self._reject(f"{T.gripper_command(arm)}: {msg.data} is outside [0, 1] "
                         "(0 open, 1 closed)")
            return
        self.core.put_gripper(arm, msg.data)

    def _reject(self, why: str) -> None:
        self.core.count_rejected()
        self.get_logger().warning(f"rejected command: {why}", throttle_duration_sec=1.0)

    def _on_reset(self, _req, resp):
        if not self.core.simulated:
            resp.success = False
            resp.message = (f"backend {self.cfg.driver.backend!r} is real hardware: no episode to "
                            "reset (reset_episode needs a simulated backend such as 'mujoco')")
            return resp
        resp.message = self.core.reset_episode()
        resp.success = True
        self.get_logger().info(f"new episode: {resp.message!r}")
        return resp

    def _on_recover(self, _req, resp):
        try:
            self.core.recover()  # drops commands stamped before the recovery
        except DriverError as exc:
            resp.success, resp.message = False, str(exc)
            return resp
        resp.success, resp.message = True, "recovered"
        return resp

    # ------------------------------------------------------------------ publishing
    def _publish(self, state: RobotState, stamp_s: float) -> None:
        """One tick's messages (called by the core on its thread, driver lock held)."""
        stamp = to_stamp(stamp_s)
        if self._pub_clock is not None:
            self._pub_clock.publish(Clock(clock=stamp))
        if self._pub_joints is not None:
            js = JointState()
            js.header.stamp = stamp
            for arm in self.arms:
                a = state.arms[arm]
                js.name.extend(a.joint_names)
                js.position.extend(float(v) for v in a.joint_positions)
                js.velocity.extend(float(v) for v in a.joint_velocities)
            self._pub_joints.publish(js)
        for arm in self.arms:
            a = state.arms[arm]
            self._pub_pose[arm].publish(pose_to_msg(a.ee_pose, stamp_s, self.frame_id))
            self._pub_grip[arm].publish(Float64(data=float(a.gripper)))
        if self._pub_obj:
            for name, pose in self.core.object_poses().items():
                self._pub_obj[name].publish(pose_to_msg(pose, stamp_s, self.frame_id))
        for name, frame, frame_stamp in self.core.new_frames(self._pub_cam, stamp_s):
            h, w = frame.rgb.shape[:2]
            img = Image(height=h, width=w, encoding="rgb8", is_bigendian=0, step=3 * w)
            img.header.stamp, img.header.frame_id = to_stamp(frame_stamp), name
            img.data = frame.rgb.tobytes()
            self._pub_cam[name].publish(img)
        if self._pub_task is not None:
            text = self.core.task_text(stamp_s)
            if text is not None:
                self._pub_task.publish(String(data=text))
        self._publish_diag(stamp)

    def _publish_diag(self, stamp, force: bool = False) -> None:
        diag = self.core.diagnostics(force)
        if diag is None:
            return
        level, message, values = diag
        self._pub_diag.publish(diagnostics_msg("driver_node", level, message,
                                               self.cfg.driver.backend, values, stamp))

    def _on_failure(self, why: str) -> None:
        self.get_logger().error(why)
        self._publish_diag(self.get_clock().now().to_msg(), force=True)

    def close(self) -> None:
        """Stop the tick thread and release the driver (idempotent)."""
        self.core.close()


def main(args: list[str] | None = None) -> int:
    # bad config or an unreachable arm: say which, exit 1
    return run_node(DriverNode, args, name="driver_node", fatal=(DriverError, ConfigError),
                    finish=lambda node: node.close())


if __name__ == "__main__":
    sys.exit(main())
