"""The stack's ROS messages -> Foxglove messages (``foxglove-sdk`` schemas or JSON dicts).

Pure functions of the message fields (duck-typed: any object with the ROS message's
attributes), no rclpy. Times are nanoseconds of the stack clock (sim time on the stand-in).
JSON mirrors keep the ROS field names (``stamp.sec``, ``data``, ``status[i].values``) so that
one Foxglove layout (``config/foxglove_layout.json``) reads the same paths from a live run
and from a recorded bag.
"""
from __future__ import annotations

import numpy as np
from foxglove.messages import (
    Color, LinePrimitive, LinePrimitiveLineType, Log, LogLevel, Point3, Pose, PoseInFrame,
    PosesInFrame, Quaternion, RawImage, SceneEntity, SceneUpdate, Timestamp, Vector3)

from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.deltas import integrate_chunk

DIAGNOSTIC_LEVELS = {0: "OK", 1: "WARN", 2: "ERROR", 3: "STALE"}
"""diagnostic_msgs/DiagnosticStatus level byte -> name."""
PATH_COLORS = ((0.1, 0.6, 1.0, 1.0), (1.0, 0.5, 0.1, 1.0))
"""RGBA of the planned path per arm (first arm blue, second orange)."""


def stamp_ns(stamp) -> int:
    """builtin_interfaces/Time (``sec``, ``nanosec``) -> integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def timestamp(ns: int) -> Timestamp:
    """Nanoseconds -> Foxglove Timestamp."""
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _pose(p: np.ndarray, q: np.ndarray) -> Pose:
    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
                orientation=Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))


def pose_arrays(msg) -> tuple[np.ndarray, np.ndarray]:
    """geometry_msgs/PoseStamped -> (position (3,) m, quaternion (4,) xyzw)."""
    p, q = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z]), np.array([q.x, q.y, q.z, q.w])


def pose_in_frame(msg) -> PoseInFrame:
    """geometry_msgs/PoseStamped -> PoseInFrame (same ``pose.position.x`` paths)."""
    p, q = pose_arrays(msg)
    return PoseInFrame(timestamp=timestamp(stamp_ns(msg.header.stamp)),
                       frame_id=msg.header.frame_id, pose=_pose(p, q))


def raw_image(msg) -> RawImage:
    """sensor_msgs/Image (rgb8 / bgr8 / mono8 ...) -> RawImage with the same encoding."""
    return RawImage(timestamp=timestamp(stamp_ns(msg.header.stamp)), frame_id=msg.header.frame_id,
                    width=int(msg.width), height=int(msg.height), encoding=msg.encoding,
                    step=int(msg.step), data=bytes(msg.data))


def header_json(msg) -> dict:
    """std_msgs/Header (``/executor/seam``, ``/executor/chunk_request``) -> the same fields."""
    return {"stamp": {"sec": int(msg.stamp.sec), "nanosec": int(msg.stamp.nanosec)},
            "frame_id": msg.frame_id}


def data_json(msg) -> dict:
    """std_msgs/Float64 or String -> ``{"data": ...}``."""
    return {"data": msg.data}


def diagnostics_json(msg) -> dict:
    """diagnostic_msgs/DiagnosticArray -> the same structure, ``level`` as an int 0..3."""
    return {"header": header_json(msg.header),
            "status": [{"level": int.from_bytes(s.level, "little") if isinstance(s.level, bytes)
                        else int(s.level), "name": s.name, "message": s.message,
                        "hardware_id": s.hardware_id,
                        "values": [{"key": kv.key, "value": kv.value} for kv in s.values]}
                       for s in msg.status]}


def diagnostics_logs(msg) -> list[Log]:
    """diagnostic_msgs/DiagnosticArray -> one Foxglove Log per status that is not OK (a
    Log panel then lists the warnings and errors of the run)."""
    out = []
    levels = {1: LogLevel.Warning, 2: LogLevel.Error, 3: LogLevel.Warning}
    for s in diagnostics_json(msg)["status"]:
        if s["level"] in levels:
            text = f"{DIAGNOSTIC_LEVELS[s['level']]}: {s['message']} " + " ".join(
                f"{kv['key']}={kv['value']}" for kv in s["values"])
            out.append(Log(timestamp=timestamp(stamp_ns(msg.header.stamp)), level=levels[s["level"]],
                           message=text.strip(), name=s["name"], file="", line=0))
    return out


def event_log(text: str, ns: int, name: str) -> Log:
    """A stack event (``/episode``, ``/instruction``) as an Info Log."""
    return Log(timestamp=timestamp(ns), level=LogLevel.Info, message=text, name=name, file="", line=0)


def planned_path(chunk: np.ndarray, stamp: int, anchors: dict[str, tuple[np.ndarray, np.ndarray]],
                 spec: ChunkSpec) -> tuple[SceneUpdate, dict[str, PosesInFrame]]:
    """The EE path a chunk plans, integrated from the commanded pose at the chunk's stamp
    (what the executor integrates from, before blending and limits).

    Args:
        chunk: (T, D) deltas (``ChunkSpec`` layout: per arm dx dy dz droll dpitch dyaw grip).
        stamp: the chunk's observation stamp, ns.
        anchors: arm -> (position (3,) m, quaternion (4,) xyzw) at ``stamp``; arms without
            an anchor are left out.
        spec: the chunk layout.

    Returns:
        ``(SceneUpdate with one line entity "planned_path/<arm>" per arm, arm -> PosesInFrame
        of the T + 1 planned poses)``.
    """
    entities, poses = [], {}
    ts = timestamp(stamp)
    for a, arm in enumerate(spec.arms):
        if arm not in anchors:
            continue
        cols = chunk[:, spec.arm_slice(arm)]
        p0, q0 = anchors[arm]
        pos, quat, _ = integrate_chunk(np.asarray(p0, float)[None], np.asarray(q0, float)[None],
                                       cols[:, None, 0:3], cols[:, None, 3:6])
        pos, quat = pos[:, 0], quat[:, 0]
        r, g, b, alpha = PATH_COLORS[a % len(PATH_COLORS)]
        line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=4.0, scale_invariant=True,
                             points=[Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in pos],
                             color=Color(r=r, g=g, b=b, a=alpha))
        entities.append(SceneEntity(timestamp=ts, frame_id=spec.frame_id, id=f"planned_path/{arm}",
                                    frame_locked=False, lines=[line]))
        poses[arm] = PosesInFrame(timestamp=ts, frame_id=spec.frame_id,
                                  poses=[_pose(p, q) for p, q in zip(pos, quat)])
    return SceneUpdate(entities=entities), poses
