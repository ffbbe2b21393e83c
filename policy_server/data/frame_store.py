"""Camera frames for training, stored once per rendered frame and read lazily from disk.

Per camera one raw file ``frames_<cam>.u8`` holds uint8 (M, h, w, 3) RGB frames at the
model's ``image_size`` (rows are frames, C order, no header; ``manifest.json`` gives the row
count and size), so it is also a memory-mappable array (``np.memmap(path, np.uint8, "r",
shape=(M, h, w, 3))``). A batch is read with one ``os.pread`` per frame: the frames go through
the page cache, not into the process, so the training process's resident memory does not grow
with the dataset (a ``np.memmap`` would count every page it touched as resident).

:func:`build_frame_store` moves the frames of episodes into a store one episode at a time and
returns the episodes without their images, with ``frame_index`` rewritten to rows of the
store (:mod:`policy_server.data.episodes`), so at most one episode's frames are in memory.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from policy_server.data.episodes import Episode, EpisodeFormatError

MANIFEST = "manifest.json"


def resize_frames(frames: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """uint8 (M, H, W, 3) -> uint8 (M, h, w, 3) at ``size`` = (h, w) (antialiased bilinear,
    the resize of :func:`policy_server.models.inputs.images_to_tensor`); unchanged if equal."""
    if tuple(frames.shape[1:3]) == tuple(size):
        return np.ascontiguousarray(frames, dtype=np.uint8)
    import torch

    from policy_server.models.inputs import images_to_tensor

    x = images_to_tensor(frames, size)
    x = ((x + 1.0) * 127.5).round().clamp(0, 255).to(torch.uint8)
    return x.permute(0, 2, 3, 1).contiguous().numpy()


class FrameFile:
    """One camera's frames, uint8 (rows, h, w, 3), in a raw file or in memory."""

    def __init__(self, rows: int, size: tuple[int, int], path: Path | None = None,
                 array: np.ndarray | None = None) -> None:
        self.rows, self.size, self.path = int(rows), (int(size[0]), int(size[1])), path
        self.frame_bytes = self.size[0] * self.size[1] * 3
        self._array = array
        self._fd: int | None = None
        self._pid = -1

    def _file(self) -> int:
        if self._fd is None or self._pid != os.getpid():  # reopen in a forked process
            assert self.path is not None
            self._fd, self._pid = os.open(self.path, os.O_RDONLY), os.getpid()
        return self._fd

    def read(self, rows: np.ndarray) -> np.ndarray:
        """uint8 (B, h, w, 3) frames of ``rows`` (any order, repeats allowed)."""
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size and (rows.min() < 0 or rows.max() >= self.rows):
            raise IndexError(f"frame rows must be in [0, {self.rows}), got "
                             f"[{rows.min()}, {rows.max()}]")
        if self._array is not None:
            return self._array[rows]
        out = np.empty((len(rows), *self.size, 3), dtype=np.uint8)
        flat = out.reshape(len(rows), self.frame_bytes)
        fd, n = self._file(), self.frame_bytes
        for i, r in enumerate(rows):
            got = os.preadv(fd, [memoryview(flat[i])], int(r) * n)
            if got != n:
                raise EpisodeFormatError(f"{self.path}: frame {r} is truncated ({got} of {n} "
                                         "bytes); delete the frame store to rebuild it")
        return out

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __getstate__(self) -> dict:  # picklable for spawned data-parallel ranks
        return {**self.__dict__, "_fd": None}


class FrameStore:
    """Frames of every camera (:class:`FrameFile` per camera name)."""

    def __init__(self, cameras: dict[str, FrameFile]) -> None:
        self.cameras = cameras

    def read(self, cam: str, rows: np.ndarray) -> np.ndarray:
        """uint8 (B, h, w, 3) frames of camera ``cam`` at ``rows``."""
        return self.cameras[cam].read(rows)

    @property
    def rows(self) -> dict[str, int]:
        return {c: f.rows for c, f in self.cameras.items()}

    def nbytes(self) -> int:
        """Bytes of all stored frames."""
        return sum(f.rows * f.frame_bytes for f in self.cameras.values())

    def close(self) -> None:
        for f in self.cameras.values():
            f.close()

    @classmethod
    def open(cls, directory: str | Path) -> "FrameStore":
        """A store written by :func:`build_frame_store`.

        Raises:
            EpisodeFormatError: no readable manifest, or a file shorter than it says.
        """
        d = Path(directory)
        try:
            manifest = json.loads((d / MANIFEST).read_text())
        except (OSError, ValueError) as exc:
            raise EpisodeFormatError(f"{d}: no readable frame store manifest ({exc})") from None
        cams = {}
        for cam, m in manifest["cameras"].items():
            path = d / m["file"]
            size = (int(m["height"]), int(m["width"]))
            need = int(m["rows"]) * size[0] * size[1] * 3
            have = path.stat().st_size if path.is_file() else -1
            if have != need:
                raise EpisodeFormatError(f"{path}: {have} bytes, the manifest says {need}; "
                                         "delete the frame store to rebuild it")
            cams[cam] = FrameFile(int(m["rows"]), size, path=path)
        return cls(cams)


def in_memory_store(episodes: Sequence[Episode], cameras: Sequence[str],
                    size: tuple[int, int]) -> tuple[FrameStore, list[Episode]]:
    """The frames of ``episodes`` in memory (small data sets, tests); same contract as
    :func:`build_frame_store` without a directory."""
    frames: dict[str, list[np.ndarray]] = {c: [] for c in cameras}
    light = []
    offset = {c: 0 for c in cameras}
    for ep in episodes:
        light.append(_move_frames(ep, cameras, size, offset, lambda c, f: frames[c].append(f)))
    store = FrameStore({c: FrameFile(offset[c], size, array=np.concatenate(v) if v else
                                     np.zeros((0, *size, 3), np.uint8))
                        for c, v in frames.items()})
    return store, light


def _move_frames(ep: Episode, cameras: Sequence[str], size: tuple[int, int],
                 offset: dict[str, int], write) -> Episode:
    """Hand ``ep``'s frames of ``cameras`` (resized) to ``write(cam, frames)`` and return the
    episode without images, its ``frame_index`` offset to rows of the store."""
    missing = [c for c in cameras if c not in ep.images]
    if missing:
        raise EpisodeFormatError(f"episode lacks cameras {missing}; model.cameras = "
                                 f"{list(cameras)}, episode has {sorted(ep.images)}")
    index = {}
    for cam in cameras:
        frames = resize_frames(ep.images[cam], size)
        write(cam, frames)
        index[cam] = ep.frame_index[cam] + offset[cam]
        offset[cam] += len(frames)
    return Episode({}, ep.state, ep.actions, ep.prompt, ep.dt, ep.meta, ep.objects, ep.chunks,
                   index, {c: ep.frame_age[c] for c in cameras})


def build_frame_store(episodes: Iterable[Episode], cameras: Sequence[str],
                      size: tuple[int, int], directory: str | Path
                      ) -> tuple[FrameStore, list[Episode]]:
    """Write the frames of ``episodes`` (consumed one at a time: pass a generator to keep
    one episode's frames in memory) into ``directory`` and return the store and the
    episodes without images (``frame_index`` = rows of the store).

    Args:
        episodes: episodes with images of every camera of ``cameras``.
        cameras: the cameras to keep (the model's).
        size: (h, w) pixels the frames are resized to (the model's ``image_size``).
        directory: created if missing; an earlier store there is replaced.

    Raises:
        EpisodeFormatError: an episode lacks a camera (named, with those it has).
    """
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    (d / MANIFEST).unlink(missing_ok=True)  # a store without manifest is incomplete
    files = {c: open(d / f"frames_{c}.u8", "wb") for c in cameras}
    offset = {c: 0 for c in cameras}
    light = []
    try:
        for ep in episodes:
            light.append(_move_frames(ep, cameras, size, offset,
                                      lambda c, f: files[c].write(f.tobytes())))
    finally:
        for f in files.values():
            f.close()
    manifest = {"cameras": {c: {"file": f"frames_{c}.u8", "rows": offset[c], "height": size[0],
                                "width": size[1]} for c in cameras}}
    (d / MANIFEST).write_text(json.dumps(manifest, indent=1))
    return FrameStore.open(d), light
