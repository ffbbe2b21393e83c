"""The executor node's measured inputs (hermite_vla_ros/nodes/polled_inputs.py
``MeasuredInputs``) over a real rclpy publisher and polled raw subscriptions: told to, a read
takes the newest pose and gripper state at once; otherwise only every ``every``-th read does;
a bad message is ignored and the rest still read."""
from __future__ import annotations

import math

import numpy as np

from ros_fixtures import wait_for


def test_reads_the_newest_now_when_told_else_every_nth_call(ros):
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Float64

    from hermite_vla_ros.messages import pose_to_msg
    from hermite_vla_ros.nodes.polled_inputs import MeasuredInputs, PolledGroup
    from vla_contracts import topics as T
    from vla_contracts.poses import Pose

    node = ros.node("measured_inputs_probe")
    pose_pub = node.create_publisher(PoseStamped, T.ee_pose("arm"), 10)
    grip_pub = node.create_publisher(Float64, T.gripper_state("arm"), 10)
    seen: list[int] = []
    inputs = MeasuredInputs(node, ("arm",), PolledGroup(), lambda: seen.append(1), every=10)
    arrived: list[float] = []  # a plain subscription on the same topic: what was delivered
    node.create_subscription(PoseStamped, T.ee_pose("arm"),
                             lambda m: arrived.append(m.header.stamp.sec), 10)
    ros.spin()
    wait_for(lambda: pose_pub.get_subscription_count() >= 2 and grip_pub.get_subscription_count()
             >= 1, what="the subscriptions matched")

    def send(k: int, gripper: float) -> None:
        n = len(arrived)
        grip_pub.publish(Float64(data=gripper))
        pose_pub.publish(pose_to_msg(Pose(np.array([0.1 * k, 0, 0.3]), np.array([0, 0, 0, 1.0])),
                                     float(k), "base"))
        wait_for(lambda: len(arrived) > n, what=f"pose {k} delivered")

    for k in (1, 2):  # two poses waiting: a read takes the newest
        send(k, 0.25 * k)
    wait_for(lambda: inputs.read(True) or "arm" in inputs.poses and inputs.poses["arm"][1] == 2.0
             and inputs.grippers.get("arm") == 0.5, what="the newest pose and gripper read")
    assert inputs.gripper_arms == {"arm"} and len(seen) >= 2
    send(3, 1.0)
    calls = inputs._calls
    for _ in range(10):  # untold: only the call that makes the count a multiple of 10 reads
        before = inputs.poses["arm"][1]
        inputs.read(False)
        if inputs._calls % 10:
            assert inputs.poses["arm"][1] == before
    assert inputs._calls == calls + 10
    assert inputs.poses["arm"][1] == 3.0, "the 10th untold read did not take pose 3"
    grip_pub.publish(Float64(data=math.nan))  # ignored with a warning; the pose still read
    send(4, math.nan)
    wait_for(lambda: inputs.read(True) or inputs.poses["arm"][1] == 4.0, what="pose 4 read")
    assert inputs.grippers["arm"] == 1.0
