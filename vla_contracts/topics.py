"""Topic and service names of the stack (docs/design.md message contracts). Pure Python."""
from __future__ import annotations

ACTION_CHUNK = "/action_chunk"  # trajectory_msgs/JointTrajectory
CHUNK_REQUEST = "/executor/chunk_request"  # std_msgs/Header: stamp = executor time of request
SEAM = "/executor/seam"  # std_msgs/Header: stamp of first tick from a new chunk
EPISODE = "/episode"  # std_msgs/String: "start <n>", "end <n> success|failure|discard stages=<k>"
INSTRUCTION = "/instruction"  # std_msgs/String
DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/DiagnosticArray
JOINT_STATES = "/joint_states"  # sensor_msgs/JointState
CLOCK = "/clock"  # rosgraph_msgs/Clock (stand-in only)
TASK_STATUS = "/task/status"  # std_msgs/String: "stages=<k>/<n> success=<true|false>"
TELEOP_EVENT = "/teleop/event"  # std_msgs/String: "start" | "success" | "discard" | "quit"

EXECUTOR_START = "/executor/start"  # std_srvs/Trigger
EXECUTOR_STOP = "/executor/stop"  # std_srvs/Trigger
EXECUTOR_RESET = "/executor/reset"  # std_srvs/Trigger
EXECUTOR_SUSPEND = "/executor/suspend"  # std_srvs/Trigger: command nothing until reset
EXECUTOR_HOME = "/executor/home"  # std_srvs/Trigger: message "moving home: duration_s=<s>"
DRIVER_RESET = "/driver/reset_episode"  # std_srvs/Trigger: new episode; message = instruction
DRIVER_RECOVER = "/driver/recover"  # std_srvs/Trigger


def ee_command(arm: str) -> str:
    """geometry_msgs/PoseStamped: absolute EE target each control tick."""
    return f"/{arm}/ee_command"


def gripper_command(arm: str) -> str:
    """std_msgs/Float64: gripper target (0 open .. 1 closed) each control tick."""
    return f"/{arm}/gripper_command"


def ee_pose(arm: str) -> str:
    """geometry_msgs/PoseStamped: measured EE pose."""
    return f"/{arm}/ee_pose"


def gripper_state(arm: str) -> str:
    """std_msgs/Float64: measured gripper (0 open .. 1 closed)."""
    return f"/{arm}/gripper_state"


def object_pose(name: str) -> str:
    """geometry_msgs/PoseStamped: pose of scene object ``name`` (pot, lid, block) in the first
    arm's base frame. Published by the simulated driver only: privileged simulator state for
    the ``state`` observation mode, no real arm has it."""
    return f"/sim/objects/{name}/pose"


def camera_image(name: str) -> str:
    """sensor_msgs/Image (rgb8)."""
    return f"/camera/{name}/image_raw"

# History depth of the stack's publishers of per-tick data (commands, state, seams, requests,
# diagnostics): deep enough that a briefly lagging reliable subscriber (the recorder under CPU
# load) loses nothing. Camera images keep a short history (large messages).
PUBLISH_DEPTH = 100
IMAGE_PUBLISH_DEPTH = 5
