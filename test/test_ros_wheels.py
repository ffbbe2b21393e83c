"""The ROS 2 Jazzy wheels work in the project's environment: two rclpy nodes exchange a
trajectory_msgs/JointTrajectory over FastDDS on localhost (private context, probed domain)."""
from __future__ import annotations

import os

import numpy as np
from trajectory_msgs.msg import JointTrajectory

from hermite_vla_ros.messages import chunk_to_msg, msg_to_chunk
from ros_fixtures import publish_until
from vla_contracts.chunk_spec import ChunkSpec


def test_environment_is_localhost_only():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= int(os.environ["ROS_DOMAIN_ID"]) <= 100
    assert os.environ["ROS_LOG_DIR"]


def test_joint_trajectory_between_two_nodes(ros):
    spec = ChunkSpec(T=10, W=5)
    chunk = np.random.default_rng(0).normal(size=(spec.T, spec.D)) * 1e-3
    received: list[JointTrajectory] = []
    pub_node = ros.node("wheel_test_pub")
    sub_node = ros.node("wheel_test_sub")
    sub_node.create_subscription(JointTrajectory, "/wheel_test/action_chunk", received.append, 10)
    pub = pub_node.create_publisher(JointTrajectory, "/wheel_test/action_chunk", 10)
    ros.spin()
    # published again every 0.2 s until one arrives (discovery may still be under way)
    publish_until(lambda: pub.publish(chunk_to_msg(chunk, 3.25, spec)), lambda: received,
                  what="a JointTrajectory on /wheel_test/action_chunk")
    out, stamp = msg_to_chunk(received[0], spec)
    np.testing.assert_array_equal(out, chunk)
    assert stamp == 3.25
