"""recorder_node in-process (real rclpy + FastDDS on localhost): discovers stack topics,
records raw CDR, counts match what was published, bag reads back with both readers. A private
probed domain per test (conftest ``ros``); publishing is paced by what the recorder received
(no fixed sleeps), so a loaded machine cannot overflow its queues."""
from __future__ import annotations

import numpy as np
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Image
from std_msgs.msg import Header, String

from vla_contracts import topics as T
from hermite_vla_ros.nodes.recorder_node import RecorderNode
from ros_fixtures import wait_for
from test_recorder_core import read_both


def matched(rec: RecorderNode, topic: str) -> bool:
    """The recorder's subscription on ``topic`` has matched a publisher (best-effort samples
    sent before the reader side matched are lost)."""
    sub = rec._subs.get(topic)
    return sub is not None and sub.get_publisher_count() > 0


def test_records_discovered_topics_with_matching_counts(ros, tmp_path):
    bag = tmp_path / "bag"
    rec = ros.make(RecorderNode, params={"bag_path": str(bag), "recorder.discovery_period_s": 0.05,
                                         "recorder.split_size_mb": 0.2}, after_spin="close")
    pub_node = ros.node("test_publisher")
    ros.spin()
    seam = pub_node.create_publisher(Header, T.SEAM, 10)
    image = pub_node.create_publisher(Image, T.camera_image("scene"), qos_profile_sensor_data)
    other = pub_node.create_publisher(String, "/not_a_stack_topic", 10)
    wait_for(lambda: seam.get_subscription_count() and image.get_subscription_count()
             and matched(rec, T.camera_image("scene")),
             what="the recorder to subscribe to /executor/seam and the scene camera")
    received = rec.recorder.received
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
        # paced by the reliable seam topic: the next pair goes once this seam is recorded
        wait_for(lambda: received[T.SEAM] == i + 1, what=f"seam {i} at the recorder")
    # best effort: a camera frame may be lost, but not more than two of 40
    wait_for(lambda: received[T.camera_image("scene")] >= n - 2, what=f"{n - 2} of {n} images",
             detail=lambda: received[T.camera_image("scene")])
    ros.stop()  # spin thread joined, then the bag closed (after_spin)
    got_images = received[T.camera_image("scene")]
    assert received[T.SEAM] == n and rec.recorder.dropped[T.SEAM] == 0
    by_mcap, by_rosbags = read_both(bag)
    assert "/not_a_stack_topic" not in by_rosbags
    for decoded in (by_mcap, by_rosbags):
        assert [m.stamp.sec for m in decoded[T.SEAM]] == list(range(n))
        assert len(decoded[T.camera_image("scene")]) == got_images
        assert decoded[T.camera_image("scene")][-1].width == 64
    assert len(list(bag.glob("*.mcap"))) >= 2  # 40 x 12 KiB images split at 0.2 MiB


def test_best_effort_publisher_on_a_stack_topic_is_recorded(ros, tmp_path):
    """Stack topics are subscribed reliable at start; a best-effort publisher (which a
    reliable subscription would never match) gets a best-effort subscription instead."""
    from sensor_msgs.msg import JointState

    bag = tmp_path / "bag"
    rec = ros.make(RecorderNode, params={"bag_path": str(bag), "recorder.discovery_period_s": 0.05},
                   after_spin="close")
    assert T.JOINT_STATES in rec._subs  # subscribed before any publisher exists
    pub_node = ros.node("test_be_publisher")
    ros.spin()
    pub = pub_node.create_publisher(JointState, T.JOINT_STATES, qos_profile_sensor_data)
    wait_for(lambda: pub.get_subscription_count() > 0 and matched(rec, T.JOINT_STATES),
             what="a best-effort recorder subscription on /joint_states, matched both ways")
    received = rec.recorder.received
    for i in range(20):
        m = JointState(name=["j"], position=[float(i)])
        m.header.stamp.sec = i
        pub.publish(m)
        # paced: the next message goes once this one is recorded (none may be lost on
        # loopback with one message in flight)
        wait_for(lambda: received[T.JOINT_STATES] == i + 1, what=f"joint state {i} at the recorder")
    ros.stop()
    _, by_rosbags = read_both(bag)
    assert len(by_rosbags[T.JOINT_STATES]) == received[T.JOINT_STATES] == 20
    assert by_rosbags[T.JOINT_STATES][-1].position.tolist() == [19.0]
