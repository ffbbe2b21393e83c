"""``foxglove_bridge_node``: the stack's topics, live, on a Foxglove WebSocket server.

Thin ROS shell around :class:`hermite_vla_ros.foxglove.live.LiveView` (no ROS install is
needed on the viewing side: Foxglove connects to ``ws://<host>:<port>``). Subscribes
(best-effort, compatible with every publisher) to the EE commands and measured poses, the
grippers, ``/action_chunk`` (shown as the planned path), ``/executor/seam``,
``/executor/chunk_request``, ``/episode``, ``/instruction``, ``/task/status``,
``/diagnostics``, the cameras the config names and every other ``/camera/<name>/image_raw``
that appears (graph scan each second).
Headerless messages are stamped with the node clock (sim time under ``use_sim_time``).

Parameters: the platform YAML plus ``foxglove_host`` (string, default ``127.0.0.1``) and
``foxglove_port`` (int, default 8765; 0 = any free port). The node logs
``FOXGLOVE_SERVER ws://<host>:<port>`` once the server listens.
"""
from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image
from std_msgs.msg import Float64, Header, String
from trajectory_msgs.msg import JointTrajectory

from hermite_vla_ros.node_params import NODE_SCHEMAS
from hermite_vla_ros.nodes.param_descriptors import declare_node_parameters
from hermite_vla_ros.foxglove.live import LiveView
from hermite_vla_ros.messages import ChunkFormatError, msg_to_chunk
from hermite_vla_ros.nodes.node_main import run_node
from hermite_vla_ros.recorder.topic_table import CAMERA_PREFIX
from vla_contracts import topics as T

QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)


class FoxgloveBridgeNode(Node):
    """Forwards the stack's topics to a :class:`LiveView`."""

    def __init__(self, **kwargs) -> None:
        super().__init__("foxglove_bridge_node", **kwargs)
        self.cfg, flat = declare_node_parameters(self, NODE_SCHEMAS["foxglove_bridge_node"])
        host, port = flat["foxglove_host"], flat["foxglove_port"]  # validated (node_params)
        cameras = [T.camera_image(n) for n in
                   dict.fromkeys((*self.cfg.model.cameras, *self.cfg.driver.mujoco.cameras))]
        self.view = LiveView(self.cfg.chunk, host=host, port=port, image_topics=tuple(cameras))
        self.bad_chunks = 0
        clock = self.get_clock()
        for arm in self.cfg.chunk.arms:
            for topic in (T.ee_command(arm), T.ee_pose(arm)):
                self.create_subscription(PoseStamped, topic, lambda m, t=topic: self.view.on_pose(t, m), QOS)
            for topic in (T.gripper_command(arm), T.gripper_state(arm)):
                self.create_subscription(Float64, topic, lambda m, t=topic: self.view.on_float(
                    t, m, clock.now().nanoseconds), QOS)
        for topic in (T.SEAM, T.CHUNK_REQUEST):
            self.create_subscription(Header, topic, lambda m, t=topic: self.view.on_header(t, m), QOS)
        for topic in (T.EPISODE, T.INSTRUCTION, T.TASK_STATUS):
            self.create_subscription(String, topic, lambda m, t=topic: self.view.on_string(
                t, m, clock.now().nanoseconds), QOS)
        self.create_subscription(DiagnosticArray, T.DIAGNOSTICS, self.view.on_diagnostics, QOS)
        self.create_subscription(JointTrajectory, T.ACTION_CHUNK, self._on_chunk, QOS)
        self._cameras: set[str] = set()
        # the cameras the config names at once (no wait for a graph scan to find them on a
        # busy machine), any other that appears on the next scan
        for topic in cameras:
            self._subscribe_camera(topic)
        self.create_timer(1.0, self._discover, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._discover()
        self.get_logger().info(f"FOXGLOVE_SERVER ws://{host}:{self.view.port}")

    def _on_chunk(self, msg: JointTrajectory) -> None:
        try:
            chunk, stamp_s = msg_to_chunk(msg, self.cfg.chunk)
        except ChunkFormatError as exc:  # the executor rejects it too; the view shows nothing
            self.bad_chunks += 1
            self.get_logger().warning(f"/action_chunk not shown: {exc}", throttle_duration_sec=5.0)
            return
        self.view.on_chunk(chunk, int(round(stamp_s * 1e9)))

    def _discover(self) -> None:
        for topic, _types in self.get_topic_names_and_types():
            if topic.startswith(CAMERA_PREFIX) and topic.endswith("/image_raw"):
                self._subscribe_camera(topic)

    def _subscribe_camera(self, topic: str) -> None:
        if topic not in self._cameras:
            self._cameras.add(topic)
            self.create_subscription(Image, topic, lambda m, t=topic: self.view.on_image(t, m), QOS)


def _finish(node: FoxgloveBridgeNode) -> int:
    node.view.close()
    return 0


def main(args: list[str] | None = None) -> int:
    return run_node(FoxgloveBridgeNode, args, name="foxglove_bridge_node", finish=_finish)


if __name__ == "__main__":
    sys.exit(main())
