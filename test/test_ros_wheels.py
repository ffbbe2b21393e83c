"""The ROS 2 Jazzy wheels work in the project's environment: two rclpy nodes exchange a
trajectory_msgs/JointTrajectory over FastDDS on localhost (private context and domain)."""
from __future__ import annotations

import os
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from trajectory_msgs.msg import JointTrajectory

from hermite_vla_ros.messages import chunk_to_msg, msg_to_chunk
from vla_contracts.chunk_spec import ChunkSpec


def test_environment_is_localhost_only():
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 1 <= int(os.environ["ROS_DOMAIN_ID"]) <= 100
    assert os.environ["ROS_LOG_DIR"]


def test_joint_trajectory_between_two_nodes():
    spec = ChunkSpec(T=10, W=5)
    chunk = np.random.default_rng(0).normal(size=(spec.T, spec.D)) * 1e-3
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    received: list[JointTrajectory] = []
    got = threading.Event()
    try:
        pub_node = rclpy.create_node("wheel_test_pub", context=ctx)
        sub_node = rclpy.create_node("wheel_test_sub", context=ctx)

        def on_msg(msg: JointTrajectory) -> None:
            received.append(msg)
            got.set()

        sub_node.create_subscription(JointTrajectory, "/wheel_test/action_chunk", on_msg, 10)
        pub = pub_node.create_publisher(JointTrajectory, "/wheel_test/action_chunk", 10)
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(pub_node)
        executor.add_node(sub_node)
        spin = threading.Thread(target=executor.spin, daemon=True)
        spin.start()
        deadline = time.monotonic() + 20.0
        while not got.is_set() and time.monotonic() < deadline:
            pub.publish(chunk_to_msg(chunk, 3.25, spec))
            got.wait(0.2)
        assert got.is_set(), "no JointTrajectory arrived within 20 s"
        out, stamp = msg_to_chunk(received[0], spec)
        np.testing.assert_array_equal(out, chunk)
        assert stamp == 3.25
        executor.shutdown()
        pub_node.destroy_node()
        sub_node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
