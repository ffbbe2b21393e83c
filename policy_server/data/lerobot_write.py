"""Write :class:`Episode` objects as a LeRobot dataset (pyarrow parquet, PyAV MP4), v3.0 or v2.1.

The layouts and the features are :mod:`policy_server.data.lerobot_format`'s. Episodes stream in
one at a time (:meth:`LeRobotWriter.add`), so an export holds one episode in memory. v3.0: each
camera goes to one MP4 and the frames to one parquet file (LeRobot's readers take any file
size; its size limits only steer its own writer); v2.1: one parquet and one MP4 per camera per
episode. ``state``, ``actions``, ``objects``
and ``chunks`` are stored as float32, exactly as the episode holds them.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from policy_server.data import lerobot_format as F
from policy_server.data.episodes import Episode, EpisodeFormatError
from policy_server.data.lerobot_video import DEFAULT_CRF, VideoWriter, check_video_options, codec_info


@dataclass(frozen=True)
class VideoOptions:
    """Camera encoding (:mod:`policy_server.data.lerobot_video`)."""

    codec: str = "h264"
    pix_fmt: str = "yuv420p"
    crf: int = DEFAULT_CRF


def _vectors(x: np.ndarray) -> pa.Array:
    """(N, d) float32 -> fixed-size list column (LeRobot's ``Sequence(length=d)``)."""
    x = np.ascontiguousarray(x, dtype=np.float32)
    return pa.FixedSizeListArray.from_arrays(pa.array(x.reshape(-1)), x.shape[1])


def _matrices(x: np.ndarray) -> pa.Array:
    """(N, T, D) float32 -> list<list<float32>> column (LeRobot's ``Array2D``)."""
    n, t, d = x.shape
    inner = pa.ListArray.from_arrays(pa.array(np.arange(0, n * t * d + 1, d, dtype=np.int32)),
                                     pa.array(np.ascontiguousarray(x, np.float32).reshape(-1)))
    return pa.ListArray.from_arrays(pa.array(np.arange(0, n * t + 1, t, dtype=np.int32)), inner)


def _tasks_table(tasks: list[str]) -> pa.Table:
    """``meta/tasks.parquet``: column ``task_index``, pandas index ``task`` (as LeRobot reads it
    with ``pandas.read_parquet``; the pandas metadata below restores that index)."""
    pandas_meta = {
        "index_columns": ["task"], "column_indexes": [],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode",
                     "numpy_type": "object", "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()),
                      "task": pa.array(tasks, pa.string())})
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


class LeRobotWriter:
    """Streams episodes into a new LeRobot directory; :meth:`close` writes ``meta/``.

    Args:
        out: the dataset directory; must not exist or be empty.
        arms: arm prefixes, in the chunk's order (name the state / action channels).
        objects: object names of an ``objects`` array (name its channels); default
            ``object<i>``.
        robot_type: ``info.json``'s ``robot_type`` (free text, e.g. ``franka``).
        video: camera encoding.
        version: ``v3.0`` (LeRobot today) or ``v2.1`` (openpi's pinned LeRobot).
    """

    def __init__(self, out: str | Path, arms: tuple[str, ...], *,
                 objects: tuple[str, ...] | None = None, robot_type: str | None = None,
                 video: VideoOptions = VideoOptions(),
                 version: str = F.CODEBASE_VERSION) -> None:
        if version not in F.READABLE_VERSIONS:
            raise ValueError(f"LeRobot version {version!r} cannot be written; choose one of "
                             f"{list(F.READABLE_VERSIONS)}")
        self.root = Path(out)
        if self.root.exists() and (not self.root.is_dir() or any(self.root.iterdir())):
            raise FileExistsError(f"{self.root} exists and is not an empty directory; "
                                  "export into a new directory")
        check_video_options(video.codec, video.pix_fmt, video.crf, 2, 2)
        self.arms, self.objects, self.robot_type, self.video = tuple(arms), objects, robot_type, video
        self.version, self.v3 = version, version == "v3.0"
        self.fps: int | None = None
        self._shape: dict[str, tuple] = {}
        self._tasks: list[str] = []
        self._episodes: list[dict] = []
        self._frames = 0
        self._data: pq.ParquetWriter | None = None
        self._videos: dict[str, VideoWriter] = {}
        self._video_info: dict[str, dict] = {}
        self._vectors: dict[str, list[np.ndarray]] = {}
        self._hist: dict[str, np.ndarray] = {}

    def _first(self, ep: Episode) -> None:
        self.fps = F.fps_of(ep.dt)
        if ep.state.shape[1] != 8 * len(self.arms):
            raise EpisodeFormatError(f"state has {ep.state.shape[1]} values; {len(self.arms)} "
                                     f"arm(s) {list(self.arms)} need {8 * len(self.arms)}")
        self._shape = {F.STATE_KEY: ep.state.shape[1:], F.ACTION_KEY: ep.actions.shape[1:]}
        if ep.objects is not None:
            self._shape[F.OBJECTS_KEY] = ep.objects.shape[1:]
        if ep.chunks is not None:
            self._shape[F.CHUNK_KEY] = ep.chunks.shape[1:]
        for cam, img in sorted(ep.images.items()):
            check_video_options(self.video.codec, self.video.pix_fmt, self.video.crf,
                                img.shape[1], img.shape[2])
            self._shape[F.IMAGE_PREFIX + cam] = img.shape[1:]

    def _columns(self, ep: Episode) -> dict[str, np.ndarray]:
        cols = {F.STATE_KEY: ep.state, F.ACTION_KEY: ep.actions, F.OBJECTS_KEY: ep.objects,
                F.CHUNK_KEY: ep.chunks}
        cols |= {F.IMAGE_PREFIX + c: ep.step_frames(c) for c in ep.images}  # one per step
        return {k: v for k, v in cols.items() if v is not None}

    def add(self, ep: Episode) -> None:
        """Append one episode (same fps, cameras, sizes and arrays as the first one).

        Raises:
            EpisodeFormatError: the episode differs from the first (named), or its step
                period is not a whole number of Hz.
        """
        index = len(self._episodes)
        try:
            if self.fps is None:
                self._first(ep)
            elif F.fps_of(ep.dt) != self.fps:
                raise EpisodeFormatError(f"step period {ep.dt} s, not 1/{self.fps} s")
        except ValueError as exc:
            raise EpisodeFormatError(f"episode {index}: {exc}") from None
        cols = self._columns(ep)
        got = {k: v.shape[1:] for k, v in cols.items()}
        if got != self._shape:
            raise EpisodeFormatError(f"episode {index}: arrays {got} differ from the first "
                                     f"episode's {self._shape}; one export holds one layout")
        if ep.prompt not in self._tasks:
            self._tasks.append(ep.prompt)
        n = ep.length
        self._write_frames(ep, index, cols)
        stats, videos = {}, {}
        for key, img in ((k, v) for k, v in cols.items() if k.startswith(F.IMAGE_PREFIX)):
            start = self._write_video(key, index, img)
            videos |= {f"videos/{key}/chunk_index": 0, f"videos/{key}/file_index": 0,
                       f"videos/{key}/from_timestamp": start,
                       f"videos/{key}/to_timestamp": start + n / self.fps}
            hist = F.pixel_histogram(img)
            self._hist[key] = self._hist.get(key, 0) + hist
            stats[key] = F.image_stats(hist, n)
        for key, x in ((k, v) for k, v in cols.items() if not k.startswith(F.IMAGE_PREFIX)):
            self._vectors.setdefault(key, []).append(x)
            stats[key] = F.vector_stats(x)
        row = {"episode_index": index, "tasks": [ep.prompt], "length": n}
        if self.v3:
            row |= {"data/chunk_index": 0, "data/file_index": 0,
                    "dataset_from_index": self._frames, "dataset_to_index": self._frames + n}
            row |= videos | {f"stats/{k}/{s}": v for k, st in stats.items() for s, v in st.items()}
            row |= {"meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0}
        else:
            row["stats"] = stats
        self._episodes.append(row | {F.META_COLUMN: json.dumps(ep.meta)})
        self._frames += n

    def _ids(self, index: int) -> dict[str, int]:
        """v2.1 path fields of episode ``index``."""
        return {"episode_chunk": index // F.CHUNKS_SIZE, "episode_index": index}

    def _write_video(self, key: str, index: int, frames: np.ndarray) -> float:
        """Encode one episode's frames; returns its ``from_timestamp`` in its file (s)."""
        if self.v3 and key in self._videos:
            start = self._videos[key].frames / self.fps
            self._videos[key].write(frames)
            return start
        path = self.root / (F.VIDEO_PATH.format(video_key=key, chunk_index=0, file_index=0)
                            if self.v3 else
                            F.LEGACY_VIDEO_PATH.format(video_key=key, **self._ids(index)))
        writer = VideoWriter(path, self.fps, frames.shape[1], frames.shape[2],
                             codec=self.video.codec, pix_fmt=self.video.pix_fmt,
                             crf=self.video.crf)
        writer.write(frames)
        if self.v3:
            self._videos[key] = writer
        else:
            writer.close()
            self._video_info.setdefault(key, codec_info(path))
        return 0.0

    def _write_frames(self, ep: Episode, index: int, cols: dict[str, np.ndarray]) -> None:
        n = ep.length
        arrays = {k: (_matrices(v) if v.ndim == 3 else _vectors(v)) for k, v in cols.items()
                  if not k.startswith(F.IMAGE_PREFIX)}
        arrays |= {"timestamp": pa.array(np.arange(n, dtype=np.float32) / np.float32(self.fps)),
                   "frame_index": pa.array(np.arange(n, dtype=np.int64)),
                   "episode_index": pa.array(np.full(n, index, dtype=np.int64)),
                   "index": pa.array(np.arange(self._frames, self._frames + n, dtype=np.int64)),
                   "task_index": pa.array(np.full(n, self._tasks.index(ep.prompt), np.int64))}
        table = pa.table(arrays)
        if not self.v3:
            path = self.root / F.LEGACY_DATA_PATH.format(**self._ids(index))
            path.parent.mkdir(parents=True, exist_ok=True)
            pq.write_table(table, path)
            return
        if self._data is None:
            path = self.root / F.DATA_PATH.format(chunk_index=0, file_index=0)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._data = pq.ParquetWriter(path, table.schema, compression="snappy")
        self._data.write_table(table)  # one row group per episode, as LeRobot writes

    def _features(self) -> dict[str, dict]:
        fps = {"fps": self.fps} if self.v3 else {}  # v2.1 features carry no fps
        feats: dict[str, dict] = {}
        names = {F.STATE_KEY: F.state_names(self.arms), F.ACTION_KEY: F.action_names(self.arms)}
        if F.OBJECTS_KEY in self._shape:
            n_obj = self._shape[F.OBJECTS_KEY][0] // 7
            objs = self.objects if self.objects and len(self.objects) == n_obj else tuple(
                f"object{i}" for i in range(n_obj))
            names[F.OBJECTS_KEY] = F.object_names(objs)
        if F.CHUNK_KEY in self._shape:
            names[F.CHUNK_KEY] = {"steps": None, "channels": F.action_names(self.arms)}
        for key, shape in self._shape.items():
            if key.startswith(F.IMAGE_PREFIX):
                feats[key] = {"dtype": "video", "shape": list(shape),
                              "names": ["height", "width", "channels"],
                              "info": self._video_info[key]}
            else:
                feats[key] = {"dtype": "float32", "shape": list(shape), "names": names[key]}
                feats[key] |= fps
        return feats | {k: v | fps for k, v in F.default_features().items()}

    def close(self) -> Path:
        """Finish the files and write ``meta/``; returns the dataset directory.

        Raises:
            EpisodeFormatError: no episode was added.
        """
        if not self._episodes:
            raise EpisodeFormatError(f"{self.root}: no episode to export")
        if self._data is not None:
            self._data.close()
        for key, writer in self._videos.items():
            writer.close()
            self._video_info[key] = codec_info(writer.path)
        n_eps = len(self._episodes)
        info = {"codebase_version": self.version, "robot_type": self.robot_type,
                "total_episodes": n_eps, "total_frames": self._frames,
                "total_tasks": len(self._tasks)}
        if self.v3:
            info |= {"chunks_size": F.CHUNKS_SIZE,
                     "data_files_size_in_mb": F.DATA_FILES_SIZE_IN_MB,
                     "video_files_size_in_mb": F.VIDEO_FILES_SIZE_IN_MB}
        else:
            info |= {"total_videos": n_eps * len(self._video_info),
                     "total_chunks": (n_eps - 1) // F.CHUNKS_SIZE + 1,
                     "chunks_size": F.CHUNKS_SIZE}
        paths = (F.DATA_PATH, F.VIDEO_PATH) if self.v3 else (F.LEGACY_DATA_PATH,
                                                              F.LEGACY_VIDEO_PATH)
        info |= {"fps": self.fps, "splits": {"train": f"0:{n_eps}"}, "data_path": paths[0],
                 "video_path": paths[1] if self._video_info else None,
                 "features": self._features()}
        meta = self.root / "meta"
        meta.mkdir(parents=True, exist_ok=True)
        (meta / "info.json").write_text(json.dumps(info, indent=4))
        if self.v3:
            self._write_v3_meta()
        else:
            self._write_v21_meta()
        return self.root

    def _write_v3_meta(self) -> None:
        stats = {k: F.vector_stats(np.concatenate(v)) for k, v in self._vectors.items()}
        stats |= {k: F.image_stats(h, self._frames) for k, h in self._hist.items()}
        (self.root / F.STATS_PATH).write_text(json.dumps(stats, indent=4))
        pq.write_table(_tasks_table(self._tasks), self.root / F.TASKS_PATH)
        path = self.root / F.EPISODES_PATH.format(chunk_index=0, file_index=0)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(pa.Table.from_pylist(self._episodes), path)

    def _write_v21_meta(self) -> None:
        def lines(rows) -> str:
            return "".join(json.dumps(r) + "\n" for r in rows)

        (self.root / F.LEGACY_TASKS_PATH).write_text(lines(
            {"task_index": i, "task": t} for i, t in enumerate(self._tasks)))
        (self.root / F.LEGACY_EPISODES_PATH).write_text(lines(
            {k: v for k, v in r.items() if k != "stats"} for r in self._episodes))
        (self.root / F.LEGACY_EPISODES_STATS_PATH).write_text(lines(
            {"episode_index": r["episode_index"], "stats": r["stats"]} for r in self._episodes))
