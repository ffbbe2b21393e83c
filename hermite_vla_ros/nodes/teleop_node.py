"""``teleop_node``: an input device drives the arm through the chunk executor.

Thin shell over :mod:`hermite_vla_ros.teleop` (devices and the state -> chunk mapping):

- reads the device (``teleop.device``: keyboard, spacemouse, gamepad, fake:FILE) at
  ``teleop.poll_hz`` on the node clock, once a measured pose of every arm has been seen and
  ``/teleop/event`` has ``teleop.wait_subscribers`` subscribers;
- answers each ``/executor/chunk_request`` with a chunk on ``/action_chunk`` stamped with the
  oldest of the latest ``/<arm>/ee_pose`` stamps (as policy_node stamps with its observation),
  so the executor applies its limits, workspace box and watchdog exactly as for a policy;
- publishes each press of an episode key on ``/teleop/event`` (``start``, ``success``,
  ``discard``, ``quit``; ``hermite-vla record-demos`` turns them into episodes);
- on ``/episode`` ``start <n>`` the gripper target is re-read from the measured gripper.

Parameters: the platform YAML plus ``teleop.*`` (:class:`~hermite_vla_ros.teleop.config.
TeleopConfig`), e.g. ``ros2 run hermite_vla_ros teleop_node --ros-args --params-file
config/franka_sim.yaml -p teleop.device:=spacemouse``. A device that cannot be opened ends the
node with one line saying what to install or plug in (exit code 1).
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.qos import QoSProfile, qos_profile_sensor_data
from std_msgs.msg import Float64, Header, String
from trajectory_msgs.msg import JointTrajectory

from vla_contracts import topics as T
from hermite_vla_ros.node_params import NODE_SCHEMAS
from hermite_vla_ros.nodes.param_descriptors import declare_node_parameters
from hermite_vla_ros.messages import chunk_to_msg, from_stamp
from hermite_vla_ros.nodes.node_main import run_node
from hermite_vla_ros.teleop.config import teleop_from_parameters
from hermite_vla_ros.teleop.devices import open_device
from hermite_vla_ros.teleop.fake import DeviceError
from hermite_vla_ros.teleop.mapping import TeleopMapper


class TeleopNode(Node):
    """Device -> chunks and episode events (see module docstring)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("teleop_node", **kwargs)
        self.cfg, flat = declare_node_parameters(self, NODE_SCHEMAS["teleop_node"])
        self.teleop = teleop_from_parameters(flat)
        ex = self.cfg.executor
        self.teleop.check(self.cfg.chunk, ex.max_step_translation_m, ex.max_step_rotation_rad)
        self.spec = self.cfg.chunk
        self.mapper = TeleopMapper(self.teleop, self.spec)
        self.device = open_device(self.teleop)
        self._stamps: dict[str, float] = {}
        self._grippers: dict[str, float] = {}
        self.chunks = 0
        self.events = 0
        self._reading = False
        self._chunk_pub = self.create_publisher(JointTrajectory, T.ACTION_CHUNK, QoSProfile(depth=10))
        self._event_pub = self.create_publisher(String, T.TELEOP_EVENT, 10)
        for arm in self.spec.arms:
            self.create_subscription(PoseStamped, T.ee_pose(arm), self._pose_cb(arm),
                                     qos_profile_sensor_data)
            self.create_subscription(Float64, T.gripper_state(arm), self._gripper_cb(arm),
                                     qos_profile_sensor_data)
        self.create_subscription(Header, T.CHUNK_REQUEST, self._on_request, 10)
        self.create_subscription(String, T.EPISODE, self._on_episode, 10)
        self.create_timer(1.0 / self.teleop.poll_hz, self._poll)
        self.get_logger().info(
            f"teleop: device {self.teleop.device} drives arm {self.mapper.arm!r} at up to "
            f"{self.teleop.max_speed_m_s:g} m/s, {self.teleop.max_rot_speed_rad_s:g} rad/s")

    def _now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _pose_cb(self, arm: str):
        def cb(msg: PoseStamped) -> None:
            self._stamps[arm] = from_stamp(msg.header.stamp)
        return cb

    def _gripper_cb(self, arm: str):
        def cb(msg: Float64) -> None:
            self._grippers[arm] = float(msg.data)
        return cb

    def _on_episode(self, msg: String) -> None:
        if msg.data.startswith("start"):
            self.mapper.sync_gripper(self._grippers.get(self.mapper.arm))
            if hasattr(self.device, "resume"):  # a scripted device waited for the episode
                self.device.resume(self._now())

    def _poll(self) -> None:
        now = self._now()
        if not self._reading:
            # sim time: before the first /clock the node clock reads 0; a script started then
            # would play all at once when the clock arrives (the fake device runs on this clock)
            if now <= 0.0 or len(self._stamps) < len(self.spec.arms):
                return
            if self._event_pub.get_subscription_count() < self.teleop.wait_subscribers:
                return
            self._reading = True
            self.get_logger().info("teleop: reading the device")
        for event in self.mapper.update(self.device.read(now)):
            self._event_pub.publish(String(data=event))
            self.events += 1
            if event == "start" and hasattr(self.device, "pause"):
                self.device.pause(now)
            self.get_logger().info(f"teleop: {event}")

    def _on_request(self, msg: Header) -> None:
        if len(self._stamps) < len(self.spec.arms):
            return
        stamp = min(self._stamps.values())
        chunk = self.mapper.chunk(self._grippers)
        self._chunk_pub.publish(chunk_to_msg(chunk, stamp, self.spec))
        self.chunks += 1


def _finish(node: TeleopNode) -> int:
    node.device.close()
    print(f"teleop_node: published {node.chunks} chunks, {node.events} events", flush=True)
    return 0


def main(args: list[str] | None = None) -> int:
    return run_node(TeleopNode, args, name="teleop_node", fatal=(DeviceError,), finish=_finish)


if __name__ == "__main__":
    sys.exit(main())
