"""recorder_node in-process (real rclpy + FastDDS on localhost): discovers stack topics,
records raw CDR, counts match what was published, bag reads back with both readers."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image
from std_msgs.msg import Header, String

from vla_contracts import topics as T
from hermite_vla_ros.nodes.recorder_node import RecorderNode
from test_recorder_core import read_both


@pytest.fixture
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c)
    yield c
    rclpy.shutdown(context=c)


def wait_for(pred, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_records_discovered_topics_with_matching_counts(ctx, tmp_path):
    bag = tmp_path / "bag"
    rec = RecorderNode(context=ctx, parameter_overrides=[
        Parameter("bag_path", value=str(bag)),
        Parameter("recorder.discovery_period_s", value=0.05),
        Parameter("recorder.split_size_mb", value=0.2),
    ])
    pub_node = rclpy.create_node("test_publisher", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rec)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    try:
        seam = pub_node.create_publisher(Header, T.SEAM, 10)
        image = pub_node.create_publisher(Image, T.camera_image("scene"), qos_profile_sensor_data)
        other = pub_node.create_publisher(String, "/not_a_stack_topic", 10)
        assert wait_for(lambda: seam.get_subscription_count() and image.get_subscription_count())
        n = 40
        for i in range(n):
            h = Header(frame_id=f"s{i}")
            h.stamp.sec = i
            seam.publish(h)
            img = Image(height=64, width=64, encoding="rgb8", step=192,
                        data=np.full(64 * 64 * 3, i, np.uint8).tobytes())
            img.header.stamp.sec = i
            image.publish(img)
            other.publish(String(data="x"))
            time.sleep(0.005)
        assert wait_for(lambda: rec.recorder.received[T.SEAM] == n
                        and rec.recorder.received[T.camera_image("scene")] >= n - 2)
        got_images = rec.recorder.received[T.camera_image("scene")]  # best effort: may lose some
    finally:
        ex.shutdown()
        spin.join(5)
        rec.close()
        rec.destroy_node()
        pub_node.destroy_node()
    assert rec.recorder.dropped[T.SEAM] == 0
    by_mcap, by_rosbags = read_both(bag)
    assert "/not_a_stack_topic" not in by_rosbags
    for decoded in (by_mcap, by_rosbags):
        assert [m.stamp.sec for m in decoded[T.SEAM]] == list(range(n))
        assert len(decoded[T.camera_image("scene")]) == got_images
        assert decoded[T.camera_image("scene")][-1].width == 64
    assert len(list(bag.glob("*.mcap"))) >= 2  # 40 x 12 KiB images split at 0.2 MiB


def test_best_effort_publisher_on_a_stack_topic_is_recorded(ctx, tmp_path):
    """Stack topics are subscribed reliable at start; a best-effort publisher (which a
    reliable subscription would never match) gets a best-effort subscription instead."""
    from sensor_msgs.msg import JointState

    bag = tmp_path / "bag"
    rec = RecorderNode(context=ctx, parameter_overrides=[
        Parameter("bag_path", value=str(bag)), Parameter("recorder.discovery_period_s", value=0.05)])
    assert T.JOINT_STATES in rec._subs  # subscribed before any publisher exists
    pub_node = rclpy.create_node("test_be_publisher", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rec)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    try:
        pub = pub_node.create_publisher(JointState, T.JOINT_STATES, qos_profile_sensor_data)
        assert wait_for(lambda: pub.get_subscription_count() > 0)
        for i in range(20):
            m = JointState(name=["j"], position=[float(i)])
            m.header.stamp.sec = i
            pub.publish(m)
            time.sleep(0.01)
        assert wait_for(lambda: rec.recorder.received[T.JOINT_STATES] >= 18)
    finally:
        ex.shutdown()
        spin.join(5)
        rec.close()
        rec.destroy_node()
        pub_node.destroy_node()
    _, by_rosbags = read_both(bag)
    assert len(by_rosbags[T.JOINT_STATES]) == rec.recorder.received[T.JOINT_STATES]
    assert by_rosbags[T.JOINT_STATES][-1].position.tolist() == [19.0]
