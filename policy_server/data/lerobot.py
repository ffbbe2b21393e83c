"""Training episodes from a LeRobot dataset directory (v3.0 or v2.1 layout), no ROS, no LeRobot.

The layout and the features are :mod:`policy_server.data.lerobot_format`'s (as LeRobot's
source defines them). A directory is a LeRobot dataset when it has ``meta/info.json``
(:func:`is_lerobot_dir`). Per episode: ``observation.state`` -> ``Episode.state``, ``action``
-> ``Episode.actions`` (float32, bit for bit), ``observation.images.<camera>`` (video or image
features) -> ``Episode.images[camera]``, ``observation.environment_state`` ->
``Episode.objects``, ``expert_chunk`` -> ``Episode.chunks``, the first frame's task -> the
prompt, ``1 / fps`` -> ``dt``; the ``hermite/meta`` column (if any) -> ``meta``, plus
``meta["lerobot"] = {"root", "episode_index"}``.

This stack trains EE-delta actions: a dataset whose ``action`` is not 7 values per arm of
``observation.state`` (8 per arm) is refused with its shapes and names.
"""
from __future__ import annotations

import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from policy_server.data import lerobot_format as F
from policy_server.data.episodes import Episode, EpisodeFormatError
from policy_server.data.lerobot_video import decode_ranges


def is_lerobot_dir(path: str | Path) -> bool:
    """True when ``path`` is a directory holding ``meta/info.json``."""
    return (Path(path) / F.INFO_PATH).is_file()


def read_info(root: str | Path) -> dict[str, Any]:
    """``meta/info.json``, checked for a readable version and this stack's state / action.

    Raises:
        EpisodeFormatError: missing or unreadable file, an unsupported ``codebase_version``
            (the readable ones are listed), or state / action features this stack cannot
            train on (their shapes and names are given).
    """
    path = Path(root) / F.INFO_PATH
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise EpisodeFormatError(f"{path}: not a readable LeRobot info.json ({exc})") from None
    version = info.get("codebase_version")
    if version not in F.READABLE_VERSIONS:
        raise EpisodeFormatError(f"{path}: codebase_version {version!r} is not readable; this "
                                 f"build reads {list(F.READABLE_VERSIONS)}")
    feats = info.get("features", {})
    missing = [k for k in (F.STATE_KEY, F.ACTION_KEY) if k not in feats]
    if missing:
        raise EpisodeFormatError(f"{path}: features lack {missing}; present: {sorted(feats)}")
    s, a = (list(feats[k]["shape"]) for k in (F.STATE_KEY, F.ACTION_KEY))
    if len(s) != 1 or len(a) != 1 or s[0] % 8 or a[0] != 7 * (s[0] // 8) or not s[0]:
        raise EpisodeFormatError(
            f"{path}: this stack trains on {F.STATE_KEY} of 8 values per arm (x y z qx qy qz qw "
            f"gripper) and {F.ACTION_KEY} of 7 per arm (dx dy dz droll dpitch dyaw gripper); "
            f"the dataset has {F.STATE_KEY} {s} {feats[F.STATE_KEY].get('names')} and "
            f"{F.ACTION_KEY} {a} {feats[F.ACTION_KEY].get('names')}")
    return info


def camera_keys(info: dict[str, Any]) -> dict[str, str]:
    """Camera name -> feature key of every image / video feature."""
    return {k[len(F.IMAGE_PREFIX):] if k.startswith(F.IMAGE_PREFIX) else k: k
            for k, ft in info["features"].items() if ft["dtype"] in ("video", "image")}


def _numpy(col: pa.ChunkedArray, shape: Sequence[int]) -> np.ndarray:
    """A (nested) list column of n rows -> float32 (n, *shape)."""
    arr = col.combine_chunks()
    while pa.types.is_list(arr.type) or pa.types.is_fixed_size_list(arr.type) or \
            pa.types.is_large_list(arr.type):
        arr = arr.flatten()
    return arr.to_numpy(zero_copy_only=False).astype(np.float32, copy=False).reshape(
        len(col), *shape)


def _images_in_parquet(col: pa.ChunkedArray) -> np.ndarray:
    """LeRobot ``image`` feature (struct of encoded ``bytes``) -> uint8 (n, H, W, 3)."""
    from PIL import Image

    return np.stack([np.asarray(Image.open(io.BytesIO(v["bytes"])).convert("RGB"))
                     for v in col.to_pylist()])


def _episode_rows(root: Path, info: dict) -> list[dict[str, Any]]:
    """Per episode: ``episode_index``, ``length``, ``data`` file, ``tasks``, per video key
    (``videos/<key>/...``) file and ``from_timestamp``, and ``hermite/meta`` when present."""
    if info["codebase_version"] == "v3.0":
        files = sorted((root / "meta" / "episodes").glob("*/*.parquet"))
        if not files:
            raise EpisodeFormatError(f"{root}: no meta/episodes/*/*.parquet files")
        rows = [r for f in files for r in pq.read_table(f).to_pylist()]
        for r in rows:
            r["data"] = info["data_path"].format(chunk_index=r["data/chunk_index"],
                                                 file_index=r["data/file_index"])
            for key in camera_keys(info).values():
                if info["features"][key]["dtype"] == "video":
                    r[f"video:{key}"] = (info["video_path"].format(
                        video_key=key, chunk_index=r[f"videos/{key}/chunk_index"],
                        file_index=r[f"videos/{key}/file_index"]),
                        float(r[f"videos/{key}/from_timestamp"]))
        return sorted(rows, key=lambda r: r["episode_index"])
    path = root / F.LEGACY_EPISODES_PATH
    if not path.is_file():
        raise EpisodeFormatError(f"{root}: v2.1 dataset without {F.LEGACY_EPISODES_PATH}")
    rows = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    chunk = int(info.get("chunks_size", F.CHUNKS_SIZE))
    for r in rows:
        ids = {"episode_chunk": r["episode_index"] // chunk, "episode_index": r["episode_index"]}
        r["data"] = info["data_path"].format(**ids)
        for key in camera_keys(info).values():
            if info["features"][key]["dtype"] == "video":
                r[f"video:{key}"] = (info["video_path"].format(video_key=key, **ids), 0.0)
    return sorted(rows, key=lambda r: r["episode_index"])


def _tasks(root: Path, info: dict) -> dict[int, str]:
    """task_index -> task string (``meta/tasks.parquet`` or v2.1 ``meta/tasks.jsonl``)."""
    if info["codebase_version"] == "v3.0":
        if info.get("total_tasks", 1) == 0:
            return {}
        table = pq.read_table(root / F.TASKS_PATH)
        name = "task" if "task" in table.column_names else "__index_level_0__"
        return dict(zip(table["task_index"].to_pylist(), table[name].to_pylist()))
    path = root / F.LEGACY_TASKS_PATH
    lines = path.read_text().splitlines() if path.is_file() else []
    return {int(d["task_index"]): d["task"] for d in map(json.loads, filter(str.strip, lines))}


def load_lerobot(root: str | Path, cameras: Sequence[str] | None = None,
                 progress: bool = False) -> list[Episode]:
    """All episodes of a LeRobot dataset, in episode order.

    Args:
        root: the dataset directory (``meta/info.json`` inside).
        cameras: camera names to load (``observation.images.<name>``); default all.
        progress: a tqdm bar over episodes.

    Raises:
        EpisodeFormatError: see :func:`read_info`; a requested camera is absent (the present
            ones are listed); a data or video file is missing, unreadable or lacks frames of
            an episode (named).
    """
    root = Path(root)
    info = read_info(root)
    fps, feats = int(info["fps"]), info["features"]
    cams = camera_keys(info)
    wanted = list(cams) if cameras is None else list(cameras)
    absent = [c for c in wanted if c not in cams]
    if absent:
        raise EpisodeFormatError(f"{root}: no camera {absent}; the dataset has {sorted(cams)}")
    rows, tasks = _episode_rows(root, info), _tasks(root, info)
    arrays = {k: k for k in (F.STATE_KEY, F.ACTION_KEY, F.OBJECTS_KEY, F.CHUNK_KEY) if k in feats}
    in_parquet = [cams[c] for c in wanted if feats[cams[c]]["dtype"] == "image"]
    columns = [*arrays, *in_parquet, "episode_index", "frame_index", "task_index"]
    frames: dict[str, dict[int, np.ndarray]] = {cams[c]: {} for c in wanted}
    for key in (cams[c] for c in wanted if feats[cams[c]]["dtype"] == "video"):
        by_file: dict[str, list[dict]] = {}
        for r in rows:
            by_file.setdefault(r[f"video:{key}"][0], []).append(r)
        for file, eps in by_file.items():
            try:
                segs = decode_ranges(root / file, fps, [(r[f"video:{key}"][1], r["length"])
                                                        for r in eps])
            except ValueError as exc:
                raise EpisodeFormatError(f"{key}: {exc}") from None
            frames[key] |= {r["episode_index"]: s for r, s in zip(eps, segs)}
    tables: dict[str, pa.Table] = {}
    out: list[Episode] = []
    bar = rows
    if progress:
        from tqdm import tqdm

        bar = tqdm(rows, desc="lerobot episodes", unit="ep")
    for r in bar:
        e, n = int(r["episode_index"]), int(r["length"])
        if r["data"] not in tables:
            try:
                tables[r["data"]] = pq.read_table(root / r["data"], columns=columns)
            except (OSError, pa.ArrowException) as exc:
                raise EpisodeFormatError(f"{root / r['data']}: unreadable data file ({exc})") \
                    from None
        t = tables[r["data"]]
        mask = t["episode_index"].to_numpy() == e
        rows_e = t.filter(pa.array(mask))
        if rows_e.num_rows != n:
            raise EpisodeFormatError(f"{root / r['data']}: episode {e} has {rows_e.num_rows} "
                                     f"frames, meta/episodes says {n}")
        rows_e = rows_e.take(pa.array(np.argsort(rows_e["frame_index"].to_numpy(),
                                                 kind="stable")))
        vals = {k: _numpy(rows_e[k], feats[k]["shape"]) for k in arrays}
        images = {c: (frames[cams[c]][e] if cams[c] in frames and e in frames[cams[c]]
                      else _images_in_parquet(rows_e[cams[c]])) for c in wanted}
        meta = json.loads(r[F.META_COLUMN]) if r.get(F.META_COLUMN) else {}
        meta["lerobot"] = {"root": str(root), "episode_index": e}
        task = int(rows_e["task_index"][0].as_py()) if n else 0
        try:
            out.append(Episode(images, vals[F.STATE_KEY], vals[F.ACTION_KEY],
                               tasks.get(task, ""), 1.0 / fps, meta,
                               vals.get(F.OBJECTS_KEY), vals.get(F.CHUNK_KEY)))
        except EpisodeFormatError as exc:
            raise EpisodeFormatError(f"{root} episode {e}: {exc}") from None
    if not out:
        raise EpisodeFormatError(f"{root}: the dataset holds no episode")
    return out
