"""Fast little-endian CDR decoders for the two hot message types of the stack's bags.

``geometry_msgs/msg/PoseStamped`` and ``std_msgs/msg/Header`` arrive at the control rate
(tens of thousands of messages per 10-minute bag); decoding them with a generic dynamic
decoder dominates analysis time, so these two have hand-written decoders with fixed layouts.
Anything they do not recognise (big-endian payloads, short buffers) returns ``None`` and the
caller falls back to the generic ``mcap_ros2`` decoder. Tests check both paths agree.

CDR layout (XCDR1, little-endian encapsulation ``00 01 00 00``; alignment is relative to the
byte after the 4-byte encapsulation header):

- Header: ``int32 sec``, ``uint32 nanosec``, ``uint32 len`` + ``len`` bytes (NUL-terminated
  ``frame_id``).
- PoseStamped: Header, pad to 8, then 7 float64 (position x y z, orientation x y z w).
"""
from __future__ import annotations

import struct

_STAMP = struct.Struct("<iII")  # sec, nanosec, frame_id length
_POSE = struct.Struct("<7d")


def decode_header(data: bytes | memoryview) -> tuple[int, str] | None:
    """Decode a std_msgs/Header payload.

    Returns:
        ``(stamp_ns, frame_id)`` or ``None`` if the payload is not little-endian CDR of the
        expected size.
    """
    if len(data) < 16 or data[1] != 1:
        return None
    sec, nsec, n = _STAMP.unpack_from(data, 4)
    end = 16 + n
    if end > len(data) or n == 0:
        return None
    frame = bytes(data[16 : end - 1]).decode("utf-8", "replace")
    return sec * 1_000_000_000 + nsec, frame


def decode_pose_stamped(
    data: bytes | memoryview,
) -> tuple[int, str, tuple[float, float, float, float, float, float, float]] | None:
    """Decode a geometry_msgs/PoseStamped payload.

    Returns:
        ``(stamp_ns, frame_id, (px, py, pz, qx, qy, qz, qw))`` (metres, unit quaternion xyzw)
        or ``None`` if the payload is not little-endian CDR of the expected size.
    """
    if len(data) < 16 or data[1] != 1:
        return None
    sec, nsec, n = _STAMP.unpack_from(data, 4)
    end = 16 + n
    rel = end - 4
    start = end + ((-rel) % 8)
    if n == 0 or start + 56 > len(data):
        return None
    frame = bytes(data[16 : end - 1]).decode("utf-8", "replace")
    return sec * 1_000_000_000 + nsec, frame, _POSE.unpack_from(data, start)
