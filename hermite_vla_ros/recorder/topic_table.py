"""Which topics the recorder takes by default: every topic of the docs/design.md table, per arm,
plus any camera topic (``/camera/<name>/image_raw``) that appears. Pure core."""
from __future__ import annotations

from vla_contracts import topics as T

CAMERA_PREFIX = "/camera/"
IMAGE_TYPE = "sensor_msgs/msg/Image"


def stack_topics(arms: tuple[str, ...]) -> dict[str, str]:
    """Topic name -> message type of every fixed stack topic for these arm prefixes."""
    table = {
        T.ACTION_CHUNK: "trajectory_msgs/msg/JointTrajectory",
        T.CHUNK_REQUEST: "std_msgs/msg/Header",
        T.SEAM: "std_msgs/msg/Header",
        T.EPISODE: "std_msgs/msg/String",
        T.INSTRUCTION: "std_msgs/msg/String",
        T.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
        T.JOINT_STATES: "sensor_msgs/msg/JointState",
        T.CLOCK: "rosgraph_msgs/msg/Clock",
        T.TASK_STATUS: "std_msgs/msg/String",
    }
    for arm in arms:
        table[T.ee_command(arm)] = "geometry_msgs/msg/PoseStamped"
        table[T.gripper_command(arm)] = "std_msgs/msg/Float64"
        table[T.ee_pose(arm)] = "geometry_msgs/msg/PoseStamped"
        table[T.gripper_state(arm)] = "std_msgs/msg/Float64"
    return table


def wanted(topic: str, configured: tuple[str, ...], arms: tuple[str, ...], all_topics: bool) -> bool:
    """Whether a discovered topic is recorded under the recorder configuration."""
    if all_topics:
        return True
    if configured:
        return topic in configured
    return topic in stack_topics(arms) or (topic.startswith(CAMERA_PREFIX) and topic.endswith("/image_raw"))
