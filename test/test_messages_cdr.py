"""The executor node's raw readers (hermite_vla_ros/messages_cdr.py) against rclpy's own
serializer: whatever they return is what rclpy's deserializer plus ``msg_to_chunk`` /
``msg_to_pose`` return, bit for bit; whatever they do not expect gives None (never a wrong
value, never an exception)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message, serialize_message
from trajectory_msgs.msg import JointTrajectory

from hermite_vla_ros.config import load_config
from hermite_vla_ros.messages import ChunkFormatError, chunk_to_msg, msg_to_chunk, msg_to_pose
from hermite_vla_ros.messages_cdr import chunk_positions, pose_of
from vla_contracts.poses import Pose

SPECS = [load_config("franka_sim").chunk, load_config("bimanual_sim").chunk]


def _chunk_msg(rng, spec, frame="base"):
    chunk = rng.normal(0, 0.01, (spec.T, spec.D))
    msg = chunk_to_msg(chunk, float(rng.uniform(0, 2e9)), spec)
    msg.header.frame_id = frame
    return msg


def _reference(raw: bytes, spec):
    try:
        return msg_to_chunk(deserialize_message(raw, JointTrajectory), spec)
    except ChunkFormatError:
        return None


@pytest.mark.parametrize("spec", SPECS, ids=["one_arm", "two_arms"])
def test_chunk_reader_gives_rclpys_values(spec):
    rng = np.random.default_rng(3)
    for frame_len in range(0, 12):  # shifts the alignment of everything after the header
        msg = _chunk_msg(rng, spec, "f" * frame_len)
        raw = serialize_message(msg)
        got = chunk_positions(raw, spec)
        ref = msg_to_chunk(deserialize_message(raw, JointTrajectory), spec)
        assert got is not None, frame_len
        assert np.array_equal(got[0], ref[0]) and got[1] == ref[1]


def test_chunk_reader_refuses_what_it_does_not_read():
    spec = SPECS[0]
    rng = np.random.default_rng(4)
    other = dataclasses.replace(spec, T=spec.T - 1)
    cases = {}
    m = _chunk_msg(rng, spec)
    m.joint_names[0] = m.joint_names[0] + "x"
    cases["names"] = m
    m = _chunk_msg(rng, spec)
    m.joint_names = m.joint_names[:-1]
    cases["name count"] = m
    m = _chunk_msg(rng, spec)
    m.points = m.points[:-1]
    cases["points"] = m
    m = _chunk_msg(rng, spec)
    m.points[7].positions = list(m.points[7].positions) + [0.0]
    cases["width"] = m
    m = _chunk_msg(rng, spec)
    m.points[3].velocities = [0.0] * spec.D
    cases["velocities"] = m
    m = _chunk_msg(rng, spec)
    m.points[5].positions[2] = float("nan")
    cases["nan"] = m
    for what, msg in cases.items():
        assert chunk_positions(serialize_message(msg), spec) is None, what
    assert chunk_positions(serialize_message(_chunk_msg(rng, spec)), other) is None
    raw = serialize_message(_chunk_msg(rng, spec))
    assert chunk_positions(b"\x01\x00" + raw[2:], spec) is None  # big-endian encapsulation
    assert chunk_positions(b"", spec) is None


def test_chunk_reader_never_raises_nor_invents_on_damaged_bytes():
    """Every truncation and random byte damage: None, or exactly what rclpy reads."""
    spec = SPECS[0]
    rng = np.random.default_rng(5)
    raw = serialize_message(_chunk_msg(rng, spec))
    accepted = 0
    for n in range(0, 600, 7):  # truncated before the last point's positions
        assert chunk_positions(raw[:n], spec) is None
    for _ in range(400):
        b = bytearray(raw)
        # not the frame_id's characters (bytes 16-20: rclpy decodes them, the reader skips them)
        for i in rng.choice(np.r_[0:16, 21:len(b)], int(rng.integers(1, 4))):
            b[i] = int(rng.integers(0, 256))
        got = chunk_positions(bytes(b), spec)
        if got is None:
            continue
        accepted += 1
        try:
            ref = _reference(bytes(b), spec)
        except Exception:  # rclpy cannot read it at all: the reader must not have either
            pytest.fail("read a message rclpy cannot deserialize")
        assert ref is not None and np.array_equal(got[0], ref[0]) and got[1] == ref[1]
    assert accepted > 50  # damage in the values themselves is read like rclpy reads it


def test_pose_reader_gives_rclpys_values_and_refuses_bad_poses():
    rng = np.random.default_rng(6)
    for frame_len in range(0, 12):
        msg = PoseStamped()
        msg.header.frame_id = "w" * frame_len
        msg.header.stamp.sec, msg.header.stamp.nanosec = int(rng.integers(0, 2**31)), int(
            rng.integers(0, 10**9))
        p, q = rng.normal(size=3), rng.normal(size=4)
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = p.tolist()
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = q.tolist()
        raw = serialize_message(msg)
        got, ref = pose_of(raw), msg_to_pose(deserialize_message(raw, PoseStamped))
        assert got is not None
        assert np.array_equal(got[0].position, ref[0].position)
        assert np.array_equal(got[0].quat_xyzw, ref[0].quat_xyzw) and got[1] == ref[1]
    for bad in ({"x": float("nan")}, {"qw": float("inf")}, {"zero": True}):
        msg = PoseStamped()
        msg.pose.orientation.w = 1.0
        if "x" in bad:
            msg.pose.position.x = bad["x"]
        if "qw" in bad:
            msg.pose.orientation.w = bad["qw"]
        if "zero" in bad:
            msg.pose.orientation.w = 0.0
        assert pose_of(serialize_message(msg)) is None, bad
        with pytest.raises(ValueError):
            msg_to_pose(msg)
    raw = serialize_message(PoseStamped())  # frame "": the values end at byte 4 + 72
    assert isinstance(pose_of(raw)[0], Pose)
    assert all(pose_of(raw[:n]) is None for n in range(76))


def test_node_readers_fall_back_to_rclpy_and_name_the_problem():
    from hermite_vla_ros.nodes.polled_inputs import chunk_from_bytes, pose_from_bytes

    spec = SPECS[0]
    rng = np.random.default_rng(7)
    msg = _chunk_msg(rng, spec)
    msg.points[2].velocities = [0.1] * spec.D  # not the plain layout: rclpy reads it
    chunk, stamp = chunk_from_bytes(serialize_message(msg), spec)
    assert np.array_equal(chunk, msg_to_chunk(msg, spec)[0]) and stamp == msg_to_chunk(msg, spec)[1]
    msg.joint_names[1] = "elbow"
    with pytest.raises(ChunkFormatError, match="joint_names"):
        chunk_from_bytes(serialize_message(msg), spec)
    with pytest.raises(ChunkFormatError, match="unreadable JointTrajectory bytes"):
        chunk_from_bytes(b"\x00\x01\x00\x00" + b"\xff" * 40, spec)
    bad = PoseStamped()
    bad.pose.orientation.w = float("nan")
    with pytest.raises(ValueError, match="invalid pose"):
        pose_from_bytes(serialize_message(bad))
    with pytest.raises(ValueError, match="unreadable PoseStamped"):
        pose_from_bytes(b"\x00\x01\x00\x00\x01")


def test_driver_fault_codes_read_only_the_drivers_statuses():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from hermite_vla_ros.nodes.polled_inputs import driver_fault_codes

    def array(*statuses):
        return serialize_message(DiagnosticArray(status=[
            DiagnosticStatus(name=name, values=[KeyValue(key=k, value=v) for k, v in kv])
            for name, kv in statuses]))

    own = array(("chunk_executor", [("fault_code", "x"), ("state", "running")]))
    assert driver_fault_codes(own) == []
    assert driver_fault_codes(b"\x00\x01\x00\x00" + b"\xff" * 30) == []  # never read
    both = array(("chunk_executor", [("fault_code", "x")]),
                 ("driver_node", [("state", "ok"), ("fault_code", "workspace")]),
                 ("driver_node", [("fault_code", "")]), ("driver_node", [("state", "ok")]))
    assert driver_fault_codes(both) == ["workspace", ""]
    with pytest.raises(ValueError, match="unreadable DiagnosticArray"):
        driver_fault_codes(b"\x00\x01\x00\x00driver_node")
