"""The executor node's two inputs read straight from their serialized bytes (no rclpy).

Why: at a 1 kHz control rate the executor node's single thread has ~1 ms per tick for
everything. rclpy's deserialization of a ``JointTrajectory`` chunk (T = 50 points) builds 50
point objects and costs ~420 us warm on the 2-core CI machine; ``rosbags``' CDR reader was
measured at ~400 us too. The node needs only the positions, the joint names and the stamp, so
it subscribes raw (``raw=True``) and reads those fields here with ``struct`` and one numpy
gather (~30-60 us). Anything this reader does not expect (another encoding than plain
little-endian CDR, other joint names or counts, velocities in the points, non-finite values,
a short buffer) returns ``None`` and the caller takes rclpy's deserializer and the checks of
:func:`hermite_vla_ros.messages.msg_to_chunk` / :func:`~hermite_vla_ros.messages.msg_to_pose`,
so every error message still comes from one place. ``test/test_messages_cdr.py`` checks the
reader against rclpy's serializer.

Layout read (XCDR1 / plain CDR, little-endian, encapsulation ``00 01``; offsets are counted
from the end of the 4-byte encapsulation header, every primitive aligned to its size):
``std_msgs/Header`` = int32 sec, uint32 nanosec, string frame_id (uint32 length incl. the
NUL, bytes); ``JointTrajectory`` = Header, sequence<string> joint_names, sequence<
JointTrajectoryPoint> points; a point = sequence<float64> positions, velocities,
accelerations, effort, then ``Duration`` (int32, uint32); ``PoseStamped`` = Header, 3 + 4
float64.
"""
from __future__ import annotations

import math
import struct

import numpy as np

from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose

CDR_LE = b"\x00\x01"
"""Encapsulation id of plain little-endian CDR (what FastDDS sends for these types)."""

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_POSE = struct.Struct("<7d")
_HEAD = 4  # encapsulation header bytes


def _header(raw: bytes) -> tuple[float, int] | None:
    """(stamp s, offset after the header's frame_id, from the CDR origin) or None."""
    if len(raw) < _HEAD + 12 or raw[:2] != CDR_LE:
        return None
    sec, nsec = _STAMP.unpack_from(raw, _HEAD)
    (n,) = _U32.unpack_from(raw, _HEAD + 8)
    end = 12 + n
    if n == 0 or _HEAD + end > len(raw):
        return None
    return sec + nsec * 1e-9, end


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) & ~(size - 1)


def chunk_positions(raw: bytes, spec: ChunkSpec) -> tuple[np.ndarray, float] | None:
    """A serialized ``JointTrajectory`` -> (T x D float64 chunk, stamp s), the values
    :func:`hermite_vla_ros.messages.msg_to_chunk` returns; None for anything but a plain
    chunk of ``spec``'s layout (the caller then deserializes it with rclpy and checks it)."""
    head = _header(raw)
    if head is None:
        return None
    stamp, off = head
    size = len(raw) - _HEAD
    off = _align(off, 4)
    if off + 4 > size:
        return None
    (count,) = _U32.unpack_from(raw, _HEAD + off)
    off += 4
    if count != len(spec.joint_names):
        return None
    for name in spec.joint_names:
        off = _align(off, 4)
        if off + 4 > size:
            return None
        (n,) = _U32.unpack_from(raw, _HEAD + off)
        start = _HEAD + off + 4
        if (n != len(name) + 1 or start + n > len(raw) or raw[start:start + n - 1] != name.encode()
                or raw[start + n - 1] != 0):
            return None
        off += 4 + n
    off = _align(off, 4)
    if off + 4 > size:
        return None
    (points,) = _U32.unpack_from(raw, _HEAD + off)
    off += 4
    if points != spec.T:
        return None
    starts = np.empty(spec.T, dtype=np.int64)
    for i in range(spec.T):
        off = _align(off, 4)
        if off + 4 > size:
            return None
        (n,) = _U32.unpack_from(raw, _HEAD + off)
        if n != spec.D:
            return None
        off = _align(off + 4, 8)
        starts[i] = off
        off += 8 * n
        if off + 20 > size:
            return None
        # velocities, accelerations, effort: empty (anything else: the general reader)
        if raw[_HEAD + off:_HEAD + off + 12] != bytes(12):
            return None
        off += 20  # the three lengths, time_from_start (int32 sec, uint32 nanosec)
    words = np.frombuffer(raw, dtype="<f8", count=(len(raw) - _HEAD) // 8, offset=_HEAD)
    chunk = words[(starts // 8)[:, None] + np.arange(spec.D)]
    if not np.isfinite(chunk).all():
        return None
    return chunk, stamp


def pose_of(raw: bytes) -> tuple[Pose, float] | None:
    """A serialized ``PoseStamped`` -> (Pose with the quaternion normalised, stamp s), the
    values :func:`hermite_vla_ros.messages.msg_to_pose` returns; None for anything else
    (another encoding, a short buffer, non-finite values, a zero quaternion)."""
    head = _header(raw)
    if head is None:
        return None
    stamp, off = head
    off = _align(off, 8)
    if _HEAD + off + 56 > len(raw):
        return None
    x, y, z, qx, qy, qz, qw = _POSE.unpack_from(raw, _HEAD + off)
    quat = np.array([qx, qy, qz, qw])
    norm = float(np.linalg.norm(quat))
    if not (math.isfinite(x + y + z) and math.isfinite(norm)) or norm < 1e-9:
        return None
    return Pose(np.array([x, y, z]), quat / norm), stamp
