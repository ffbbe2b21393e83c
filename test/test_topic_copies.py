"""policy_server keeps its own copy of the stack's topic names (it must not import
hermite_vla_ros); this test keeps the copy from drifting from hermite_vla_ros/topics.py."""
from __future__ import annotations

import pytest

from hermite_vla_ros import topics as T
from policy_server.data import bags as B


def test_fixed_topics_match():
    assert B.EPISODE_TOPIC == T.EPISODE
    assert B.INSTRUCTION_TOPIC == T.INSTRUCTION


@pytest.mark.parametrize("name", ["arm", "left", "right", "scene", "wrist"])
def test_per_arm_and_camera_topics_match(name):
    assert B.ee_command_topic(name) == T.ee_command(name)
    assert B.gripper_command_topic(name) == T.gripper_command(name)
    assert B.ee_pose_topic(name) == T.ee_pose(name)
    assert B.gripper_state_topic(name) == T.gripper_state(name)
    assert B.camera_topic(name) == T.camera_image(name)
