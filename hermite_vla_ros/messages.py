"""numpy <-> ROS message conversions for the stack's contracts (docs/design.md).

Uses the message packages only (no rclpy), so node shells and tests share one definition of
``/action_chunk``, poses and stamps. Times are float seconds in the node's clock domain.
"""
from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np
from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from hermite_vla_ros.messages_cdr import stamp_parts
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose


DIAGNOSTIC_LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN,
                     "error": DiagnosticStatus.ERROR}


class ChunkFormatError(ValueError):
    """An ``/action_chunk`` message does not match the configured chunk layout."""


def to_stamp(sec: float) -> Time:
    """Float seconds -> builtin_interfaces/Time (non-negative; ValueError otherwise)."""
    s, ns = stamp_parts(sec)
    return Time(sec=s, nanosec=ns)


def from_stamp(t: Time) -> float:
    """builtin_interfaces/Time -> float seconds."""
    return t.sec + t.nanosec * 1e-9


def _duration(sec: float) -> Duration:
    ns = int(round(sec * 1e9))
    return Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def chunk_to_msg(chunk: np.ndarray, stamp_s: float, spec: ChunkSpec) -> JointTrajectory:
    """T x D chunk -> JointTrajectory (stamp = observation stamp, time_from_start=(i+1) dt)."""
    chunk = np.asarray(chunk, dtype=np.float64)
    if chunk.shape != (spec.T, spec.D):
        raise ChunkFormatError(f"chunk must have shape (T={spec.T}, D={spec.D}), got {chunk.shape}")
    msg = JointTrajectory()
    msg.header.stamp = to_stamp(stamp_s)
    msg.header.frame_id = spec.frame_id
    msg.joint_names = list(spec.joint_names)
    msg.points = [
        JointTrajectoryPoint(positions=row.tolist(), time_from_start=_duration((i + 1) * spec.dt))
        for i, row in enumerate(chunk)
    ]
    return msg


def msg_to_chunk(msg: JointTrajectory, spec: ChunkSpec) -> tuple[np.ndarray, float]:
    """JointTrajectory -> (T x D float64 chunk, observation stamp in seconds).

    Raises:
        ChunkFormatError: wrong joint names, step count, row width, or non-finite values;
            the message says what was expected.
    """
    names = tuple(msg.joint_names)
    if names != spec.joint_names:
        raise ChunkFormatError(
            f"joint_names {list(names)} do not match the configured channels {list(spec.joint_names)}"
        )
    if len(msg.points) != spec.T:
        raise ChunkFormatError(f"chunk has {len(msg.points)} points, expected T={spec.T}")
    widths = {len(p.positions) for p in msg.points}
    if widths != {spec.D}:
        raise ChunkFormatError(f"every point needs D={spec.D} positions, got widths {sorted(widths)}")
    chunk = np.array([p.positions for p in msg.points], dtype=np.float64)
    if not np.all(np.isfinite(chunk)):
        bad = np.argwhere(~np.isfinite(chunk))[0]
        raise ChunkFormatError(
            f"non-finite value at step {bad[0]}, channel {spec.joint_names[bad[1]]!r}"
        )
    return chunk, from_stamp(msg.header.stamp)


def pose_to_msg(pose: Pose, stamp_s: float, frame_id: str) -> PoseStamped:
    """Pose (position m, quaternion xyzw) -> PoseStamped."""
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    return set_pose_msg(msg, pose, stamp_s)


def set_pose_msg(msg: PoseStamped, pose: Pose, stamp_s: float) -> PoseStamped:
    """Write ``pose`` and the stamp ``stamp_s`` (s) into ``msg`` (the frame is kept): a node
    publishing every tick reuses one message (publishing serializes it at once)."""
    stamp = to_stamp(stamp_s)
    msg.header.stamp.sec, msg.header.stamp.nanosec = stamp.sec, stamp.nanosec
    p, q = pose.position, pose.quat_xyzw
    pos = msg.pose.position
    pos.x, pos.y, pos.z = float(p[0]), float(p[1]), float(p[2])
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return msg


def msg_to_pose(msg: PoseStamped) -> tuple[Pose, float]:
    """PoseStamped -> (Pose, stamp seconds). The quaternion is normalised.

    Raises:
        ValueError: non-finite values or a zero quaternion.
    """
    p = msg.pose.position
    o = msg.pose.orientation
    pos = np.array([p.x, p.y, p.z], dtype=np.float64)
    quat = np.array([o.x, o.y, o.z, o.w], dtype=np.float64)
    norm = float(np.linalg.norm(quat))
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))) or norm < 1e-9:
        raise ValueError(f"invalid pose: position {pos.tolist()}, quaternion {quat.tolist()}")
    return Pose(pos, quat / norm), from_stamp(msg.header.stamp)


def diagnostics_msg(name: str, level: str, message: str, hardware_id: str,
                    values: Mapping[str, object] | Iterable[tuple[str, object]],
                    stamp: Time) -> DiagnosticArray:
    """The ``/diagnostics`` message every node publishes: one ``DiagnosticStatus``.

    Args:
        name: the node's status name (``driver_node``, ``policy_node``, ``chunk_executor``,
            ``recorder_node``).
        level: ``ok``, ``warn`` or ``error``.
        message: one-line summary.
        hardware_id: what the status is about (backend, arms, bag path).
        values: key -> value pairs, in order; values are sent as ``str(value)``.
        stamp: header stamp (the node's clock).

    Raises:
        ValueError: unknown level (lists the valid ones).
    """
    if level not in DIAGNOSTIC_LEVELS:
        raise ValueError(f"diagnostic level {level!r}: must be one of {list(DIAGNOSTIC_LEVELS)}")
    pairs = values.items() if isinstance(values, Mapping) else values
    status = DiagnosticStatus(level=DIAGNOSTIC_LEVELS[level], name=name, message=message,
                              hardware_id=hardware_id,
                              values=[KeyValue(key=k, value=str(v)) for k, v in pairs])
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = stamp
    return msg
