"""The LeRobot dataset layouts as LeRobot defines them (v3.0 and v2.1, written and read), numpy.

Shared by :mod:`policy_server.data.lerobot_write` (export) and :mod:`policy_server.data.lerobot`
(import). Layout of a v3.0 directory (LeRobot ``src/lerobot/datasets/utils.py``)::

    meta/info.json                      codebase_version, fps, features, path templates, totals
    meta/stats.json                     per feature: min max mean std count q01 q10 q50 q90 q99
    meta/tasks.parquet                  task_index, index = task (the instruction string)
    meta/episodes/chunk-000/file-000.parquet   one row per episode: length, tasks, row and
                                        video-time ranges, per-episode stats
    data/chunk-000/file-000.parquet     one row per frame
    videos/<key>/chunk-000/file-000.mp4 each camera, episodes one after another in time

v2.1 (the layout openpi's pinned LeRobot reads): ``data/chunk-XXX/episode_XXXXXX.parquet``,
``meta/episodes.jsonl``, ``meta/tasks.jsonl``, ``meta/episodes_stats.jsonl``,
``videos/chunk-XXX/<key>/episode_XXXXXX.mp4`` (one file per episode, each from t = 0), no
``fps`` inside the features.

This stack's features (conventions of :mod:`vla_contracts.chunk_spec`, named in ``names``):

- ``observation.state`` float32 ``8 * n_arms``: per arm ``<arm>_x <arm>_y <arm>_z`` (m, base
  frame), ``<arm>_qx .. <arm>_qw`` (unit quaternion xyzw), ``<arm>_gripper`` (0 open .. 1 closed);
- ``action`` float32 ``7 * n_arms``: per arm ``<arm>_dx <arm>_dy <arm>_dz`` (m per step),
  ``<arm>_droll <arm>_dpitch <arm>_dyaw`` (rad per step, left-multiplied xyz Euler rotation,
  base frame), ``<arm>_gripper`` (absolute target 0 open .. 1 closed);
- ``observation.images.<camera>`` video (H, W, 3) RGB;
- ``observation.environment_state`` float32 ``7 * n_objects`` (optional): per object position
  xyz and quaternion xyzw (privileged simulator state, :mod:`policy_server.data.objects`);
- ``expert_chunk`` float32 (T, D) (optional): the expert's own chunk queried at the frame
  (noise-injected demonstrations, :mod:`policy_server.data.episodes`);
- LeRobot's own ``timestamp`` (float32 s), ``frame_index``, ``episode_index``, ``index``,
  ``task_index`` (int64).

The episodes table carries one extra column, ``hermite/meta``: the episode's ``meta`` as JSON.
"""
from __future__ import annotations

import numpy as np

from vla_contracts.chunk_spec import DEFAULT_CHANNELS

CODEBASE_VERSION = "v3.0"
READABLE_VERSIONS = ("v3.0", "v2.1")
CHUNKS_SIZE = 1000  # files per chunk directory (LeRobot's DEFAULT_CHUNK_SIZE)
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
INFO_PATH = "meta/info.json"
STATS_PATH = "meta/stats.json"
TASKS_PATH = "meta/tasks.parquet"
EPISODES_PATH = "meta/episodes/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
LEGACY_EPISODES_PATH = "meta/episodes.jsonl"
LEGACY_TASKS_PATH = "meta/tasks.jsonl"
LEGACY_EPISODES_STATS_PATH = "meta/episodes_stats.jsonl"
LEGACY_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
LEGACY_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"

STATE_KEY = "observation.state"
ACTION_KEY = "action"
OBJECTS_KEY = "observation.environment_state"
CHUNK_KEY = "expert_chunk"
IMAGE_PREFIX = "observation.images."
META_COLUMN = "hermite/meta"
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)  # LeRobot's DEFAULT_QUANTILES -> q01 .. q99

STATE_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw", "gripper")
POSE_FIELDS = STATE_FIELDS[:7]


def default_features() -> dict[str, dict]:
    """LeRobot's per-frame bookkeeping features (``DEFAULT_FEATURES``)."""
    one = {"shape": [1], "names": None}
    return {"timestamp": {"dtype": "float32", **one}, "frame_index": {"dtype": "int64", **one},
            "episode_index": {"dtype": "int64", **one}, "index": {"dtype": "int64", **one},
            "task_index": {"dtype": "int64", **one}}


def state_names(arms: tuple[str, ...]) -> list[str]:
    """``observation.state`` channel names: ``<arm>_x`` .. ``<arm>_gripper`` per arm."""
    return [f"{arm}_{f}" for arm in arms for f in STATE_FIELDS]


def action_names(arms: tuple[str, ...]) -> list[str]:
    """``action`` channel names: ``<arm>_dx`` .. ``<arm>_gripper`` per arm (ChunkSpec order)."""
    return [f"{arm}_{ch}" for arm in arms for ch in DEFAULT_CHANNELS]


def object_names(objects: tuple[str, ...]) -> list[str]:
    """``observation.environment_state`` names: ``<object>_x`` .. ``<object>_qw``."""
    return [f"{obj}_{f}" for obj in objects for f in POSE_FIELDS]


def fps_of(dt: float) -> int:
    """LeRobot's integer frame rate for a step period ``dt`` (s).

    Raises:
        ValueError: ``1 / dt`` is not an integer number of Hz (LeRobot stores ``fps`` as int).
    """
    fps = 1.0 / dt
    if abs(fps - round(fps)) > 1e-6 * fps or round(fps) < 1:
        raise ValueError(f"LeRobot stores an integer fps; step period {dt!r} s is {fps:.6g} Hz "
                         "(export data recorded at a whole number of Hz)")
    return int(round(fps))


def vector_stats(x: np.ndarray) -> dict[str, list]:
    """LeRobot stats of a (N, ...) float array over axis 0: min max mean std count q01..q99."""
    x = np.asarray(x, dtype=np.float64)
    out = {"min": x.min(0), "max": x.max(0), "mean": x.mean(0), "std": x.std(0),
           "count": np.array([x.shape[0]])}
    for q in QUANTILES:
        out[f"q{int(round(q * 100)):02d}"] = np.quantile(x, q, axis=0)
    return {k: v.tolist() for k, v in out.items()}


def pixel_histogram(frames: np.ndarray) -> np.ndarray:
    """Per-channel counts of the 256 uint8 values of (N, H, W, 3) frames: int64 (3, 256)."""
    flat = np.asarray(frames, dtype=np.uint8).reshape(-1, 3)
    return np.stack([np.bincount(flat[:, c], minlength=256) for c in range(3)]).astype(np.int64)


def image_stats(hist: np.ndarray, n_frames: int) -> dict[str, list]:
    """LeRobot image stats from :func:`pixel_histogram` counts: per channel, shape (3, 1, 1),
    pixel values scaled to [0, 1]; ``count`` is the number of frames."""
    values = np.arange(256, dtype=np.float64) / 255.0
    total = hist.sum(1, keepdims=True).astype(np.float64)
    mean = (hist * values).sum(1) / total[:, 0]
    var = (hist * (values[None] - mean[:, None]) ** 2).sum(1) / total[:, 0]
    cdf = np.cumsum(hist, 1) / total
    out = {"min": [values[np.flatnonzero(h)[0]] for h in hist],
           "max": [values[np.flatnonzero(h)[-1]] for h in hist],
           "mean": mean, "std": np.sqrt(var)}
    for q in QUANTILES:
        out[f"q{int(round(q * 100)):02d}"] = [values[np.searchsorted(c, q)] for c in cdf]
    shaped = {k: np.asarray(v, dtype=np.float64).reshape(3, 1, 1).tolist() for k, v in out.items()}
    return shaped | {"count": [int(n_frames)]}
