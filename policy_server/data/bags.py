"""Import episodes from bags the stack records (rosbag2 directory or bare ``.mcap``), no ROS.

Messages are decoded with ``mcap_ros2.reader``. All times are the recorder's log times (one
clock domain). Per episode (``/episode`` ``start <n>`` .. ``end <n> ...``; the whole bag if it
has no episode events) the streams are sampled on a grid of the chunk period ``dt`` from the
first instant every needed stream has a message:

- observation at grid time t: the latest image of each camera, ``/<arm>/ee_pose`` and
  ``/<arm>/gripper_state`` (the gripper command when no state is recorded);
- action at t: delta between the commanded poses ``/<arm>/ee_command`` latest at t and at
  t + dt (ChunkSpec conventions), and the latest ``/<arm>/gripper_command``;
- prompt: the latest ``/instruction`` before the episode ends.
"""
from __future__ import annotations

import warnings
from bisect import bisect_right
from pathlib import Path
from typing import Sequence

import numpy as np

from vla_contracts.deltas import deltas_from_targets
from policy_server.data.episodes import Episode, EpisodeFormatError

# Copies of hermite_vla_ros.topics (policy_server must not import hermite_vla_ros).
EPISODE_TOPIC = "/episode"
INSTRUCTION_TOPIC = "/instruction"


def ee_command_topic(arm: str) -> str:
    return f"/{arm}/ee_command"


def gripper_command_topic(arm: str) -> str:
    return f"/{arm}/gripper_command"


def ee_pose_topic(arm: str) -> str:
    return f"/{arm}/ee_pose"


def gripper_state_topic(arm: str) -> str:
    return f"/{arm}/gripper_state"


def camera_topic(name: str) -> str:
    return f"/camera/{name}/image_raw"


def mcap_files(path: str | Path) -> list[Path]:
    """The ``.mcap`` files of a bag (a file, or a rosbag2 directory in name order)."""
    p = Path(path)
    if p.is_file() and p.suffix == ".mcap":
        return [p]
    if p.is_dir():
        files = sorted(p.glob("*.mcap"))
        if files:
            return files
    raise EpisodeFormatError(f"{p} is neither a .mcap file nor a rosbag2 directory holding "
                             ".mcap files")


class _Stream:
    """Time-sorted samples of one topic."""

    def __init__(self) -> None:
        self.t: list[int] = []
        self.v: list = []

    def add(self, t: int, v) -> None:
        self.t.append(t)
        self.v.append(v)

    def sort(self) -> None:
        order = np.argsort(np.asarray(self.t, dtype=np.int64), kind="stable")
        self.t = [self.t[i] for i in order]
        self.v = [self.v[i] for i in order]

    def at(self, t: int):
        """Latest value at or before t (None before the first sample)."""
        i = bisect_right(self.t, t) - 1
        return self.v[i] if i >= 0 else None


def _image(msg) -> np.ndarray:
    enc = msg.encoding.lower()
    if enc not in ("rgb8", "bgr8"):
        raise EpisodeFormatError(f"camera image encoding {msg.encoding!r} not supported; "
                                 "use rgb8 or bgr8")
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8)
    img = raw.reshape(msg.height, msg.step)[:, : msg.width * 3].reshape(msg.height, msg.width, 3)
    return np.ascontiguousarray(img[..., ::-1] if enc == "bgr8" else img)


def _pose(msg) -> np.ndarray:
    p, q = msg.pose.position, msg.pose.orientation
    return np.array([p.x, p.y, p.z, q.x, q.y, q.z, q.w], dtype=np.float64)


def _read(path: Path, arms: Sequence[str], cameras: Sequence[str]) -> dict[str, _Stream]:
    with warnings.catch_warnings():  # the module warns on import that it is "high level"
        warnings.simplefilter("ignore", DeprecationWarning)
        from mcap_ros2.reader import read_ros2_messages

    wanted = {EPISODE_TOPIC, INSTRUCTION_TOPIC}
    for arm in arms:
        wanted |= {ee_command_topic(arm), gripper_command_topic(arm), ee_pose_topic(arm),
                   gripper_state_topic(arm)}
    wanted |= {camera_topic(c) for c in cameras}
    scalars = {gripper_command_topic(a) for a in arms} | {gripper_state_topic(a) for a in arms}
    poses = {ee_command_topic(a) for a in arms} | {ee_pose_topic(a) for a in arms}
    images = {camera_topic(c) for c in cameras}
    streams = {t: _Stream() for t in wanted}
    for f in mcap_files(path):
        for m in read_ros2_messages(str(f), topics=sorted(wanted)):
            topic, msg = m.channel.topic, m.ros_msg
            if topic in images:
                value = _image(msg)
            elif topic in scalars:
                value = float(msg.data)
            elif topic in poses:
                value = _pose(msg)
            else:
                value = str(msg.data)
            streams[topic].add(m.log_time_ns, value)
    for s in streams.values():
        s.sort()
    return streams


def _intervals(events: _Stream, first: int, last: int) -> list[tuple[int, int]]:
    spans, open_t = [], None
    for t, text in zip(events.t, events.v):
        word = text.split()[0] if text.split() else ""
        if word == "start":
            open_t = t
        elif word == "end" and open_t is not None:
            spans.append((open_t, t))
            open_t = None
    if open_t is not None:
        spans.append((open_t, last))
    return spans or [(first, last)]


def episodes_from_bag(path: str | Path, arms: Sequence[str], cameras: Sequence[str],
                      dt: float, min_steps: int = 2) -> list[Episode]:
    """Cut a recorded bag into :class:`Episode` objects at chunk period ``dt`` (s).

    Raises:
        EpisodeFormatError: the bag lacks a needed topic (the missing ones and the present
            ones are named) or yields no episode of at least ``min_steps`` steps.
    """
    streams = _read(Path(path), arms, cameras)
    need = [ee_command_topic(a) for a in arms] + [gripper_command_topic(a) for a in arms]
    need += [ee_pose_topic(a) for a in arms] + [camera_topic(c) for c in cameras]
    missing = [t for t in need if not streams[t].t]
    if missing:
        present = sorted(t for t, s in streams.items() if s.t)
        raise EpisodeFormatError(f"{path}: no messages on {missing}; found {present}")
    step_ns = int(round(dt * 1e9))
    first = max(streams[t].t[0] for t in need)
    last = min(streams[t].t[-1] for t in need)
    out: list[Episode] = []
    for start, end in _intervals(streams[EPISODE_TOPIC], first, last):
        grid = np.arange(max(start, first), min(end, last) + 1, step_ns, dtype=np.int64)
        if len(grid) < min_steps:
            continue
        images = {c: np.stack([streams[camera_topic(c)].at(t) for t in grid]) for c in cameras}
        states, actions = [], []
        for arm in arms:
            pose = np.stack([streams[ee_pose_topic(arm)].at(t) for t in grid])
            gs = streams[gripper_state_topic(arm)]
            gc = streams[gripper_command_topic(arm)]
            cmd = np.stack([streams[ee_command_topic(arm)].at(t) for t in grid])
            g_cmd = np.array([gc.at(t) for t in grid], dtype=np.float64)
            g_state = np.array([gs.at(t) if gs.at(t) is not None else gc.at(t) for t in grid])
            states.append(np.concatenate([pose, g_state[:, None]], 1))
            actions.append(deltas_from_targets(cmd[:, :3], cmd[:, 3:], g_cmd))
        prompt = streams[INSTRUCTION_TOPIC].at(end) or ""
        out.append(Episode(images, np.concatenate(states, 1), np.concatenate(actions, 1),
                           prompt, dt, {"source": str(path), "start_ns": int(grid[0])}))
    if not out:
        raise EpisodeFormatError(f"{path}: no episode with at least {min_steps} steps of "
                                 f"{dt:.4g} s")
    return out
