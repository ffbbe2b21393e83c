"""Decode the stack's contract topics from a bag into numpy arrays (no rclpy).

The per-type decoders (:func:`decode_pose`, :func:`decode_stamp`) serve both seam analysis
(:func:`read_bag`, one arm's command / measured / seam streams) and training
(:mod:`vla_contracts.bags.streams`). :func:`read_bag` reads ``/<arm>/ee_command`` and ``/<arm>/ee_pose`` (PoseStamped), ``/executor/seam`` (Header),
``/episode`` (String), optionally ``/action_chunk`` (JointTrajectory), ``/<arm>/ee_pose``,
``/<arm>/gripper_state`` and ``/diagnostics`` (for the seam strategy label). Header stamps are
kept as integer nanoseconds in the publisher's clock; ``log_ns`` is the recorder's clock.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from typing import Any, Callable

import numpy as np

from vla_contracts import topics as T
from vla_contracts.bags.cdr_fast import decode_header, decode_pose_stamped
from vla_contracts.bags.source import (UNDECODABLE, MissingTopicError, ReadNotes,
                                       SkippedMessages, UnknownTypeError, iter_raw, list_topics)

POSE_TYPE = "geometry_msgs/msg/PoseStamped"
HEADER_TYPE = "std_msgs/msg/Header"
STRING_TYPE = "std_msgs/msg/String"
CHUNK_TYPE = "trajectory_msgs/msg/JointTrajectory"
FLOAT_TYPE = "std_msgs/msg/Float64"
DIAG_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
IMAGE_TYPE = "sensor_msgs/msg/Image"
STRATEGY_KEYS = ("blend", "strategy", "seam_strategy")

__all__ = ["BagData", "PoseSeries", "ChunkRecord", "read_bag", "find_arms", "check_types",
           "decode_pose", "decode_stamp"]


@dataclass(frozen=True)
class PoseSeries:
    """A PoseStamped stream sorted by header stamp.

    Attributes:
        stamp_ns: (N,) int64 header stamps, ns.
        log_ns: (N,) int64 recorder receive times, ns.
        pos: (N, 3) float64 positions, m.
        quat: (N, 4) float64 orientations, xyzw.
        frame_id: frame of the first message.
    """

    stamp_ns: np.ndarray
    log_ns: np.ndarray
    pos: np.ndarray
    quat: np.ndarray
    frame_id: str

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])

    def select(self, mask: np.ndarray) -> PoseSeries:
        return PoseSeries(self.stamp_ns[mask], self.log_ns[mask], self.pos[mask],
                          self.quat[mask], self.frame_id)


@dataclass(frozen=True)
class ChunkRecord:
    """One ``/action_chunk`` message: ``actions`` (T x D), observation ``stamp_ns``,
    recorder ``log_ns``, ``joint_names`` and ``frame_id`` as published."""

    stamp_ns: int
    log_ns: int
    actions: np.ndarray
    joint_names: tuple[str, ...]
    frame_id: str
    step_ns: int


@dataclass
class BagData:
    """Everything seam analysis reads from one bag."""

    path: str
    arm: str
    arms: list[str]
    topics: dict[str, str]
    command: PoseSeries
    measured: PoseSeries | None
    seam_stamp_ns: np.ndarray
    seam_log_ns: np.ndarray
    episodes: list[tuple[int, str]]
    chunks: list[ChunkRecord] = field(default_factory=list)
    gripper_state: tuple[np.ndarray, np.ndarray] | None = None  # (log_ns, value)
    strategy_events: list[tuple[int, str]] = field(default_factory=list)  # (log_ns, label)
    notes: ReadNotes = field(default_factory=ReadNotes)


def find_arms(topics: dict[str, str]) -> list[str]:
    """Arm prefixes with an ``/<arm>/ee_command`` topic, ``arm``/``left``/``right`` first."""
    arms = [t.split("/")[1] for t in topics if t.startswith("/") and t.endswith("/ee_command")
            and t.count("/") == 2]
    order = {"arm": 0, "left": 1, "right": 2}
    return sorted(arms, key=lambda a: (order.get(a, 3), a))


def check_types(topics: dict[str, str], expect: dict[str, str], purpose: str) -> dict[str, str]:
    """The expected topics that the bag holds, after checking their types.

    Args:
        topics: topic -> type of the bag (:func:`list_topics`).
        expect: topic -> the contract's type.
        purpose: who reads (``seam analysis``, ``training``), named in the error.

    Raises:
        UnknownTypeError: a present topic has another type than expected (both are named).
    """
    wanted = {t: ty for t, ty in expect.items() if t in topics}
    for t, want in wanted.items():
        if topics[t] != want:
            raise UnknownTypeError(f"topic {t!r} has type {topics[t]!r}; {purpose} expects "
                                   f"{want!r}")
    return wanted


def decode_pose(data: bytes, decode: Callable[[bytes], Any]
                ) -> tuple[int, str, tuple[float, ...]]:
    """A PoseStamped payload -> ``(stamp_ns, frame_id, (px, py, pz, qx, qy, qz, qw))`` (m,
    xyzw); the fast CDR path, else the channel's generic ``decode``."""
    fast = decode_pose_stamped(data)
    if fast is None:
        m = decode(data)
        p, q = m.pose.position, m.pose.orientation
        fast = (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                m.header.frame_id, (p.x, p.y, p.z, q.x, q.y, q.z, q.w))
    return fast


def decode_stamp(data: bytes, decode: Callable[[bytes], Any]) -> tuple[int, str]:
    """A payload that starts with a std_msgs/Header (the Header itself, or a message whose
    first field is its ``header``, e.g. JointTrajectory) -> ``(stamp_ns, frame_id)``; fast
    path, else the channel's generic ``decode``."""
    h = decode_header(data)
    if h is None:
        m = decode(data)
        m = getattr(m, "header", m)
        h = (m.stamp.sec * 1_000_000_000 + m.stamp.nanosec, m.frame_id)
    return h


MAX_POSITION_M = 1e3
"""A recorded EE position farther than this from the base (m) is damage, not a pose."""
QUAT_NORM_TOLERANCE = 0.05
"""A recorded orientation whose quaternion norm differs from 1 by more is damage."""


def check_pose(vals: tuple[float, ...]) -> None:
    """Refuse a decoded pose ``(px, py, pz, qx, qy, qz, qw)`` that no arm records: a value
    that is not finite, a position over ``MAX_POSITION_M`` from the base, or a quaternion
    that is not unit (``QUAT_NORM_TOLERANCE``). The bags carry no checksums, so this is how
    flipped payload bytes are told from a pose.

    Raises:
        ValueError: naming the values.
    """
    px, py, pz, qx, qy, qz, qw = vals  # plain floats: numpy per message would dominate
    n2 = qx * qx + qy * qy + qz * qz + qw * qw
    lo, hi = (1.0 - QUAT_NORM_TOLERANCE) ** 2, (1.0 + QUAT_NORM_TOLERANCE) ** 2
    if not (abs(px) <= MAX_POSITION_M and abs(py) <= MAX_POSITION_M
            and abs(pz) <= MAX_POSITION_M and lo <= n2 <= hi):  # NaN fails every comparison
        raise ValueError(f"implausible pose {list(vals)} (position over {MAX_POSITION_M:g} m, "
                         f"not finite, or quaternion norm {n2 ** 0.5 if n2 >= 0 else n2:.3g})")


class _PoseAcc:
    def __init__(self) -> None:
        self.stamp: list[int] = []
        self.log: list[int] = []
        self.vals: list[tuple[float, ...]] = []
        self.frame = ""
        self.duplicates = 0

    def add(self, log_ns: int, data: bytes, decode: Callable[[bytes], Any]) -> None:
        stamp, frame, vals = decode_pose(data, decode)
        check_pose(vals)
        if not self.stamp:
            self.frame = frame
        self.stamp.append(stamp)
        self.log.append(log_ns)
        self.vals.append(vals)

    def series(self) -> PoseSeries:
        stamp = np.asarray(self.stamp, dtype=np.int64)
        log = np.asarray(self.log, dtype=np.int64)
        vals = np.asarray(self.vals, dtype=np.float64).reshape(-1, 7)
        order = np.argsort(stamp, kind="stable")
        stamp, log, vals = stamp[order], log[order], vals[order]
        keep = np.ones(len(stamp), dtype=bool)
        keep[:-1] = stamp[1:] != stamp[:-1]  # repeated stamp: the later message wins
        self.duplicates = int((~keep).sum())
        return PoseSeries(stamp[keep], log[keep], vals[keep, :3], vals[keep, 3:], self.frame)


def _chunk(log_ns: int, m) -> ChunkRecord:
    pts = m.points
    actions = np.array([list(p.positions) for p in pts], dtype=np.float64)
    step_ns = 0
    if pts:
        tfs = pts[0].time_from_start
        step_ns = int(tfs.sec) * 1_000_000_000 + int(tfs.nanosec)
    return ChunkRecord(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, log_ns,
                       actions, tuple(m.joint_names), m.header.frame_id, step_ns)


def _strategy(m) -> str | None:
    for status in m.status:
        for kv in status.values:
            if kv.key in STRATEGY_KEYS and kv.value:
                return str(kv.value)
    return None


def read_bag(path: str | Path, arm: str | None = None, *, chunks: bool = False,
             measured: bool = True) -> BagData:
    """Read one arm's seam-analysis topics from a bag.

    Args:
        path: rosbag2 directory or bare ``.mcap`` file.
        arm: arm prefix (``arm``, ``left``, ``right``); default the first one found.
        chunks: also decode ``/action_chunk`` (needed by replay and view).
        measured: also decode ``/<arm>/ee_pose`` and ``/<arm>/gripper_state``.

    Raises:
        MissingTopicError: no ``/<arm>/ee_command`` (names the topics the bag holds), or
            ``chunks=True`` and no ``/action_chunk``.
        UnknownTypeError: a contract topic has another type than the contract's.
        BagError: the path is not a readable bag.
    """
    path = Path(path)
    listing = ReadNotes()
    topics = list_topics(path, listing)
    arms = find_arms(topics)
    if not arms:
        damage = f" ({'; '.join(listing.messages)})" if listing.messages else ""
        raise MissingTopicError(f"{path}: no /<arm>/ee_command topic; the bag holds "
                                f"{sorted(topics) or 'no topics'}{damage}")
    if arm is None:
        arm = arms[0]
    elif arm not in arms:
        raise MissingTopicError(f"{path}: no {T.ee_command(arm)!r}; arms in this bag: {arms}")
    if chunks and T.ACTION_CHUNK not in topics:
        raise MissingTopicError(f"{path}: replay needs {T.ACTION_CHUNK!r}; the bag holds "
                                f"{sorted(topics)}")
    expect = {T.ee_command(arm): POSE_TYPE, T.SEAM: HEADER_TYPE, T.EPISODE: STRING_TYPE,
              T.DIAGNOSTICS: DIAG_TYPE}
    if measured:
        expect[T.ee_pose(arm)] = POSE_TYPE
        expect[T.gripper_state(arm)] = FLOAT_TYPE
    if chunks:
        expect[T.ACTION_CHUNK] = CHUNK_TYPE
    wanted = check_types(topics, expect, "seam analysis")

    notes = ReadNotes()
    cmd, meas = _PoseAcc(), _PoseAcc()
    seam_stamp: list[int] = []
    seam_log: list[int] = []
    episodes: list[tuple[int, str]] = []
    chunk_list: list[ChunkRecord] = []
    grip_log: list[int] = []
    grip_val: list[float] = []
    strategy: list[tuple[int, str]] = []
    cmd_topic, pose_topic = T.ee_command(arm), T.ee_pose(arm)
    skipped = SkippedMessages()

    def _add(raw) -> None:
        if raw.topic == cmd_topic:
            cmd.add(raw.log_ns, raw.data, raw.decode)
        elif raw.topic == pose_topic:
            meas.add(raw.log_ns, raw.data, raw.decode)
        elif raw.topic == T.SEAM:
            seam_stamp.append(decode_stamp(raw.data, raw.decode)[0])
            seam_log.append(raw.log_ns)
        elif raw.topic == T.EPISODE:
            episodes.append((raw.log_ns, str(raw.decode(raw.data).data)))
        elif raw.topic == T.ACTION_CHUNK:
            chunk_list.append(_chunk(raw.log_ns, raw.decode(raw.data)))
        elif raw.topic == T.gripper_state(arm):
            grip_log.append(raw.log_ns)
            grip_val.append(float(raw.decode(raw.data).data))
        elif raw.topic == T.DIAGNOSTICS:
            label = _strategy(raw.decode(raw.data))
            if label is not None:
                strategy.append((raw.log_ns, label))

    for raw in iter_raw(path, wanted, notes):
        try:
            _add(raw)
        except UnknownTypeError:
            raise
        except UNDECODABLE as exc:  # damaged payload: skip it, say where
            skipped.add(raw, exc)
    skipped.note(notes)
    if not cmd.stamp:
        raise MissingTopicError(f"{path}: {cmd_topic!r} is declared but holds no readable "
                                f"messages ({'; '.join(notes.messages) or 'empty'})")
    command = cmd.series()
    if cmd.duplicates:
        notes.note(f"{cmd_topic}: {cmd.duplicates} messages repeat an earlier stamp; kept the "
                   "last of each")
    order = np.argsort(np.asarray(seam_stamp, dtype=np.int64), kind="stable")
    grip = None
    if grip_log:
        g_order = np.argsort(np.asarray(grip_log), kind="stable")
        grip = (np.asarray(grip_log, dtype=np.int64)[g_order], np.asarray(grip_val)[g_order])
    return BagData(
        path=str(path), arm=arm, arms=arms, topics=topics, command=command,
        measured=meas.series() if meas.stamp else None,
        seam_stamp_ns=np.asarray(seam_stamp, dtype=np.int64)[order],
        seam_log_ns=np.asarray(seam_log, dtype=np.int64)[order],
        episodes=sorted(episodes, key=lambda e: e[0]),
        chunks=sorted(chunk_list, key=lambda c: c.log_ns),
        gripper_state=grip, strategy_events=sorted(strategy), notes=notes,
    )
