"""The executor node's messages read and written straight as serialized bytes (no rclpy).

Why: at a 1 kHz control rate the executor node's single thread has one 1 ms period per tick for
everything. rclpy's deserialization of a ``JointTrajectory`` chunk (T = 50 points) builds 50
point objects and takes most of such a period (figures: docs/bench/executor_node.md). The node
needs only the positions, the joint names and the stamp, so it subscribes raw (``raw=True``) and
reads those fields here with ``struct`` and one numpy gather. Anything this reader does not
expect (another encoding than plain little-endian CDR, other joint names or counts, velocities
in the points, non-finite values, a short buffer) returns ``None`` and the caller takes rclpy's
deserializer and the checks of :func:`hermite_vla_ros.messages.msg_to_chunk` /
:func:`~hermite_vla_ros.messages.msg_to_pose`, so every error message still comes from one
place. ``test/test_messages_cdr.py`` checks the reader against rclpy's serializer. The node's
gripper state (``Float64``) is read the same way, and its per-tick commands are written here
(:class:`PoseStampedWriter`, :func:`float64_bytes`) and published as bytes: rclpy's conversion
of a ``PoseStamped`` costs more than publishing its bytes (docs/bench/executor_node.md);
``test/test_messages_cdr_write.py`` checks the bytes against rclpy's serializer.

Layout read (XCDR1 / plain CDR, little-endian, encapsulation ``00 01``; offsets are counted
from the end of the 4-byte encapsulation header, every primitive aligned to its size):
``std_msgs/Header`` = int32 sec, uint32 nanosec, string frame_id (uint32 length incl. the
NUL, bytes); ``JointTrajectory`` = Header, sequence<string> joint_names, sequence<
JointTrajectoryPoint> points; a point = sequence<float64> positions, velocities,
accelerations, effort, then ``Duration`` (int32, uint32); ``PoseStamped`` = Header, 3 + 4
float64; ``Float64`` = one float64.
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
_F64 = struct.Struct("<d")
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


def float64_of(raw: bytes) -> float | None:
    """A serialized ``std_msgs/Float64`` -> its finite value; None for anything else."""
    if len(raw) < _HEAD + 8 or raw[:2] != CDR_LE:
        return None
    (value,) = _F64.unpack_from(raw, _HEAD)
    return value if math.isfinite(value) else None


def stamp_parts(stamp_s: float) -> tuple[int, int]:
    """(sec, nanosec) of ``stamp_s`` (s), rounded to the nearest nanosecond (the fields of
    ``builtin_interfaces/Time``; :func:`hermite_vla_ros.messages.to_stamp` builds one).

    Raises:
        ValueError: ``stamp_s`` is negative or not finite.
    """
    if not math.isfinite(stamp_s) or stamp_s < 0:
        raise ValueError(f"stamp must be a finite non-negative number of seconds, got "
                         f"{stamp_s!r}")
    ns = int(round(stamp_s * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


class PoseStampedWriter:
    """Serialized ``PoseStamped`` messages of one ``frame_id`` (a buffer rewritten in place:
    only the stamp and the 7 values change from one tick's command to the next).

    Args:
        frame_id: the header's frame.
    """

    def __init__(self, frame_id: str) -> None:
        name = frame_id.encode() + b"\0"
        self._values_at = _HEAD + _align(12 + len(name), 8)
        buf = bytearray(self._values_at + _POSE.size)
        buf[:_HEAD] = CDR_LE + b"\0\0"
        _U32.pack_into(buf, _HEAD + 8, len(name))
        buf[_HEAD + 12:_HEAD + 12 + len(name)] = name
        self._buf = buf

    def write(self, position, quat_xyzw, stamp_s: float) -> bytes:
        """The bytes of the pose ``position`` (3, m) / ``quat_xyzw`` (4) stamped ``stamp_s``
        (s); what ``serialize_message`` gives for the same message, bit for bit.

        Raises:
            ValueError: ``stamp_s`` is negative or not finite.
        """
        _STAMP.pack_into(self._buf, _HEAD, *stamp_parts(stamp_s))
        p, q = position, quat_xyzw
        _POSE.pack_into(self._buf, self._values_at, float(p[0]), float(p[1]), float(p[2]),
                        float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        return bytes(self._buf)


def float64_bytes(value: float) -> bytes:
    """The serialized ``std_msgs/Float64`` of ``value``."""
    return CDR_LE + b"\0\0" + _F64.pack(float(value))
