"""The executor node's command bytes (hermite_vla_ros/messages_cdr.py ``PoseStampedWriter``,
``float64_bytes``) against rclpy's serializer, and its gripper-state reader (``float64_of``,
``polled_inputs.gripper_from_bytes``) against rclpy's deserializer."""
from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float64

from hermite_vla_ros.messages import msg_to_pose, set_pose_msg, to_stamp
from hermite_vla_ros.messages_cdr import PoseStampedWriter, float64_bytes, float64_of
from vla_contracts.poses import Pose


def _padding(frame_len: int) -> slice:
    """Bytes between the frame_id's NUL and the first float64 (rclpy leaves them as they
    were in its buffer, so only these may differ)."""
    end = 4 + 12 + frame_len + 1
    return slice(end, 4 + ((12 + frame_len + 1 + 7) & ~7))


def test_pose_writer_gives_rclpys_bytes_at_every_alignment():
    rng = np.random.default_rng(11)
    stamps = [0.0, 1.9999999996, 1.0000000004, 12.5, 1.7e9 + 0.123456789, 2.0 ** 31 - 1.0]
    for frame_len in range(0, 12):  # shifts where the float64s start
        frame = "f" * frame_len
        writer = PoseStampedWriter(frame)
        msg = PoseStamped()
        msg.header.frame_id = frame
        for stamp in stamps + list(rng.uniform(0, 2e9, 10)):
            pose = Pose(rng.normal(size=3), rng.normal(size=4))
            ours = writer.write(pose.position, pose.quat_xyzw, float(stamp))
            ref = serialize_message(set_pose_msg(msg, pose, float(stamp)))
            pad = _padding(frame_len)
            assert len(ours) == len(ref)
            assert ours[:pad.start] == ref[:pad.start] and ours[pad.stop:] == ref[pad.stop:]
            back = deserialize_message(ours, PoseStamped)
            assert back.header.frame_id == frame
            t = to_stamp(float(stamp))
            assert (back.header.stamp.sec, back.header.stamp.nanosec) == (t.sec, t.nanosec)
            got, _ = msg_to_pose(back)
            assert np.array_equal(got.position, pose.position)
            assert [back.pose.orientation.x, back.pose.orientation.y, back.pose.orientation.z,
                    back.pose.orientation.w] == list(pose.quat_xyzw)


def test_pose_writer_refuses_bad_stamps_like_to_stamp():
    writer = PoseStampedWriter("base")
    for bad in (-1e-3, math.nan, math.inf):
        with pytest.raises(ValueError, match="finite non-negative"):
            writer.write(np.zeros(3), np.array([0, 0, 0, 1.0]), bad)
        with pytest.raises(ValueError, match="finite non-negative"):
            to_stamp(bad)


def test_float64_bytes_and_reader_match_rclpy():
    for value in (0.0, -0.0, 1.0, 0.3, -2.5e-300, 1e300):
        raw = serialize_message(Float64(data=value))
        assert float64_bytes(value) == raw
        got = float64_of(raw)
        assert got == value and math.copysign(1, got) == math.copysign(1, value)
    for bad in (math.nan, math.inf, -math.inf):
        assert float64_of(serialize_message(Float64(data=bad))) is None
    raw = serialize_message(Float64(data=0.5))
    assert float64_of(raw[:-1]) is None  # short
    assert float64_of(b"\x01\x01" + raw[2:]) is None  # another encoding than plain CDR LE
    assert float64_of(b"\x00\x01\x00\x00" + struct.pack("<d", 0.25)) == 0.25


def test_gripper_reader_falls_back_and_names_the_problem():
    from hermite_vla_ros.nodes.polled_inputs import gripper_from_bytes

    assert gripper_from_bytes(serialize_message(Float64(data=0.75))) == 0.75
    with pytest.raises(ValueError, match="not finite"):
        gripper_from_bytes(serialize_message(Float64(data=math.nan)))
    with pytest.raises(ValueError, match="unreadable Float64"):
        gripper_from_bytes(b"\x00\x01\x00\x00\x01")
