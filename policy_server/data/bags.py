"""Training episodes from bags the stack records (rosbag2 directory or bare ``.mcap``), no ROS.

Reading (files, splits, splits left open by a killed recorder, truncated files) and cutting at
``/episode`` events are :mod:`vla_contracts.bags`; this module only turns the decoded streams
into :class:`Episode` objects. All times are the recorder's log times (one clock domain). Per
episode (``/episode`` ``start <n>`` .. ``end <n> ...``; the whole bag if it has no episode
events) the streams are sampled on a grid of the chunk period ``dt`` from the first instant
every needed stream has a message:

- observation at grid time t: the latest image of each camera (each received image stored
  once, with the step's ``frame_index`` and ``frame_age`` since it was received),
  ``/<arm>/ee_pose`` and
  ``/<arm>/gripper_state`` (the gripper command when no state is recorded);
- action at t: delta between the commanded poses ``/<arm>/ee_command`` latest at t and at
  t + dt (ChunkSpec conventions, :func:`vla_contracts.deltas.deltas_from_targets`), and the
  latest ``/<arm>/gripper_command``;
- prompt: the latest ``/instruction`` before the episode ends.

What the reader recovered from a damaged bag, and ``/episode`` events it could not pair, are
reported as :class:`BagReadWarning` and kept in each episode's ``meta["bag_notes"]``.
"""
from __future__ import annotations

import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from vla_contracts import topics as T
from vla_contracts.bags.episodes import parse_episodes
from vla_contracts.bags.reader import FLOAT_TYPE, IMAGE_TYPE, POSE_TYPE, STRING_TYPE
from vla_contracts.bags.source import BagError, ReadNotes
from vla_contracts.bags.streams import TopicStream, read_streams
from vla_contracts.deltas import deltas_from_targets
from policy_server.data.episodes import Episode, EpisodeFormatError


class BagReadWarning(UserWarning):
    """A bag was read only in part (truncated file, unpaired episode event); see the text."""


def _expected(arms: Sequence[str], cameras: Sequence[str]) -> dict[str, str]:
    """Topic -> contract type of every stream training reads."""
    expect = {T.EPISODE: STRING_TYPE, T.INSTRUCTION: STRING_TYPE}
    for arm in arms:
        expect |= {T.ee_command(arm): POSE_TYPE, T.ee_pose(arm): POSE_TYPE,
                   T.gripper_command(arm): FLOAT_TYPE, T.gripper_state(arm): FLOAT_TYPE}
    return expect | {T.camera_image(c): IMAGE_TYPE for c in cameras}


def _sample(s: TopicStream, grid: np.ndarray) -> list:
    """The latest value of ``s`` at each grid time (``None`` before its first)."""
    return [s.values[i] if i >= 0 else None for i in s.indices_at(grid)]


def _latest_frames(s: TopicStream, grid: np.ndarray):
    """The images received by each grid time, each stored once: ``(frames (M, H, W, 3),
    frame_index (N,), frame_age (N,) s since the frame was received)``."""
    got = s.indices_at(grid)
    used, index = np.unique(got, return_inverse=True)
    frames = np.stack([s.values[int(i)] for i in used])
    age = (grid - np.asarray(s.log_ns, dtype=np.int64)[got]) * 1e-9
    return frames, index.astype(np.int64), age.astype(np.float32)


def episodes_from_bag(path: str | Path, arms: Sequence[str], cameras: Sequence[str],
                      dt: float, min_steps: int = 2) -> list[Episode]:
    """Cut a recorded bag into :class:`Episode` objects at chunk period ``dt`` (s).

    Raises:
        EpisodeFormatError: the path is not a readable bag (the reader's message names why),
            a topic has another type than the contract's, the bag lacks a needed topic (the
            missing ones and the present ones are named) or it yields no episode of at least
            ``min_steps`` steps.
    """
    read = ReadNotes()
    try:
        streams = read_streams(path, _expected(arms, cameras), "training", read)
    except BagError as exc:
        raise EpisodeFormatError(str(exc)) from exc
    need = [T.ee_command(a) for a in arms] + [T.gripper_command(a) for a in arms]
    need += [T.ee_pose(a) for a in arms] + [T.camera_image(c) for c in cameras]
    missing = [t for t in need if not streams[t]]
    if missing:
        present = sorted(t for t, s in streams.items() if s)
        report = f" (reader: {'; '.join(read.messages)})" if read.messages else ""
        raise EpisodeFormatError(f"{path}: no messages on {missing}; found {present}{report}")
    step_ns = int(round(dt * 1e9))
    first = max(streams[t].log_ns[0] for t in need)
    last = min(streams[t].log_ns[-1] for t in need)
    notes = list(read.messages)
    events = list(zip(streams[T.EPISODE].log_ns, streams[T.EPISODE].values))
    # events that pair into no episode at all: the whole bag is one (as without events)
    windows = parse_episodes(events, first, last, notes) or parse_episodes([], first, last, [])
    for note in notes:
        warnings.warn(f"{path}: {note}", BagReadWarning, stacklevel=2)
    out: list[Episode] = []
    for window in windows:
        if window.outcome == "discard":  # a demonstration its demonstrator discarded
            continue
        grid = np.arange(max(window.start_ns, first), min(window.end_ns, last) + 1, step_ns,
                         dtype=np.int64)
        if len(grid) < min_steps:
            continue
        images, frame_index, frame_age = {}, {}, {}
        for c in cameras:
            images[c], frame_index[c], frame_age[c] = _latest_frames(
                streams[T.camera_image(c)], grid)
        states, actions = [], []
        for arm in arms:
            pose = np.stack(_sample(streams[T.ee_pose(arm)], grid))
            cmd = np.stack(_sample(streams[T.ee_command(arm)], grid))
            g_cmd = np.array(_sample(streams[T.gripper_command(arm)], grid), dtype=np.float64)
            g_state = np.array([s if s is not None else c for s, c in
                                zip(_sample(streams[T.gripper_state(arm)], grid), g_cmd)])
            states.append(np.concatenate([pose, g_state[:, None]], 1))
            actions.append(deltas_from_targets(cmd[:, :3], cmd[:, 3:], g_cmd))
        prompt = streams[T.INSTRUCTION].at(window.end_ns) or ""
        meta = {"source": str(path), "start_ns": int(grid[0])}
        if notes:
            meta["bag_notes"] = list(notes)
        out.append(Episode(images, np.concatenate(states, 1), np.concatenate(actions, 1),
                           prompt, dt, meta, frame_index=frame_index, frame_age=frame_age))
    if not out:
        raise EpisodeFormatError(f"{path}: no episode with at least {min_steps} steps of "
                                 f"{dt:.4g} s")
    return out
