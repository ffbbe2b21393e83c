"""Episode format for demonstrations: one compressed ``.npz`` per episode in a directory.

An :class:`Episode` of N steps at period ``dt`` (seconds) holds, for step i:

- ``images[cam][i]``: uint8 (H, W, 3) RGB seen at step i;
- ``state[i]``: float32 ``8 * n_arms`` (per arm: EE position xyz m, quaternion xyzw, gripper
  0 open .. 1 closed) measured at step i;
- ``actions[i]``: float32 D, the action taken at step i in ChunkSpec conventions: per arm the
  EE delta from the commanded pose at step i to the one at step i + 1 (dx dy dz in m, droll
  dpitch dyaw in rad, left-multiplied ``Rotation.from_euler("xyz", ...)``, base frame), then
  the absolute gripper target at step i. The last step's deltas are zero (the pose is held).
- ``objects[i]`` (optional): float32 ``7 * n_objects``, the scene objects' poses at step i
  (privileged simulator state, layout in :mod:`policy_server.data.objects`);
- ``chunks[i]`` (optional): float32 (T, D), the expert's own chunk queried in the state of
  step i (noise-injected demonstrations); training then uses it instead of cutting
  ``actions[i : i + T]``.

An episode needs at least one camera or the ``objects`` array.

File keys (format_version 1): ``format_version``, ``prompt`` (str), ``dt``, ``state``,
``actions``, ``image.<cam>`` per camera, and optional ``objects``, ``chunks``, ``meta`` (a JSON
string).
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

EPISODE_FORMAT_VERSION = 1
EPISODE_GLOB = "episode_*.npz"


class EpisodeFormatError(ValueError):
    """An episode file or object does not follow the format above."""


@dataclass
class Episode:
    """One demonstration (see the module docstring for the per-step meaning).

    Attributes:
        images: camera name -> uint8 (N, H, W, 3).
        state: float32 (N, 8 * n_arms).
        actions: float32 (N, D).
        prompt: language instruction.
        dt: step period in seconds.
        meta: free-form JSON-able info (task, success, seed, source, ...).
        objects: float32 (N, 7 * n_objects) or None.
        chunks: float32 (N, T, D) or None.
    """

    images: dict[str, np.ndarray]
    state: np.ndarray
    actions: np.ndarray
    prompt: str
    dt: float
    meta: dict[str, Any] = field(default_factory=dict)
    objects: np.ndarray | None = None
    chunks: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.state = np.asarray(self.state, dtype=np.float32)
        self.actions = np.asarray(self.actions, dtype=np.float32)
        if self.objects is not None:
            self.objects = np.asarray(self.objects, dtype=np.float32)
        if self.chunks is not None:
            self.chunks = np.asarray(self.chunks, dtype=np.float32)
        self.images = {str(k): np.asarray(v) for k, v in self.images.items()}
        self.validate()

    @property
    def length(self) -> int:
        return int(self.state.shape[0])

    def validate(self) -> None:
        """Raise :class:`EpisodeFormatError` naming the first inconsistency."""
        if self.state.ndim != 2 or self.state.shape[1] % 8 or self.state.shape[1] == 0:
            raise EpisodeFormatError(f"state must be (N, 8 * n_arms), got {self.state.shape}")
        n, n_arms = self.state.shape[0], self.state.shape[1] // 8
        if n < 1:
            raise EpisodeFormatError("an episode needs at least one step")
        if self.actions.shape != (n, 7 * n_arms):
            raise EpisodeFormatError(f"actions must be (N={n}, D={7 * n_arms}) for {n_arms} "
                                     f"arm(s), got {self.actions.shape}")
        if not self.images and self.objects is None:
            raise EpisodeFormatError("an episode needs at least one camera in images or the "
                                     "objects array")
        if self.objects is not None and (self.objects.ndim != 2 or self.objects.shape[0] != n
                                         or self.objects.shape[1] % 7 or
                                         not np.all(np.isfinite(self.objects))):
            raise EpisodeFormatError(f"objects must be finite (N={n}, 7 * n_objects), got "
                                     f"{self.objects.shape}")
        if self.chunks is not None and (self.chunks.ndim != 3 or self.chunks.shape[0] != n
                                        or self.chunks.shape[2] != 7 * n_arms
                                        or not np.all(np.isfinite(self.chunks))):
            raise EpisodeFormatError(f"chunks must be finite (N={n}, T, D={7 * n_arms}), got "
                                     f"{self.chunks.shape}")
        for cam, img in self.images.items():
            if img.dtype != np.uint8 or img.ndim != 4 or img.shape[0] != n or img.shape[3] != 3:
                raise EpisodeFormatError(f"images[{cam!r}] must be uint8 (N={n}, H, W, 3), "
                                         f"got {img.dtype} {img.shape}")
        if not np.all(np.isfinite(self.state)) or not np.all(np.isfinite(self.actions)):
            raise EpisodeFormatError("state / actions contain NaN or inf")
        if not isinstance(self.prompt, str):
            raise EpisodeFormatError(f"prompt must be a str, got {type(self.prompt).__name__}")
        if not (isinstance(self.dt, (int, float)) and self.dt > 0):
            raise EpisodeFormatError(f"dt must be a positive number of seconds, got {self.dt!r}")


def save_episode(directory: str | Path, episode: Episode, index: int | None = None) -> Path:
    """Write ``episode`` as ``<directory>/episode_<index:06d>.npz`` (compressed).

    Args:
        directory: created if missing.
        episode: validated again before writing.
        index: file number; default is one past the highest existing index.

    Returns:
        The written file.
    """
    episode.validate()
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    if index is None:
        existing = [int(p.stem.split("_")[1]) for p in out.glob(EPISODE_GLOB)
                    if p.stem.split("_")[1].isdigit()]
        index = max(existing, default=-1) + 1
    path = out / f"episode_{index:06d}.npz"
    arrays = {f"image.{cam}": img for cam, img in episode.images.items()}
    for key in ("objects", "chunks"):
        if getattr(episode, key) is not None:
            arrays[key] = getattr(episode, key)
    np.savez_compressed(
        path, format_version=np.int64(EPISODE_FORMAT_VERSION), prompt=np.str_(episode.prompt),
        dt=np.float64(episode.dt), state=episode.state, actions=episode.actions,
        meta=np.str_(json.dumps(episode.meta)), **arrays,
    )
    return path


def load_episode(path: str | Path) -> Episode:
    """Read one episode file.

    Raises:
        EpisodeFormatError: unreadable file, missing keys or an unsupported version.
    """
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise EpisodeFormatError(f"{p}: not a readable episode .npz ({exc})") from None
    missing = sorted({"format_version", "prompt", "dt", "state", "actions"} - set(data))
    if missing:
        raise EpisodeFormatError(f"{p}: missing keys {missing}; present: {sorted(data)}")
    version = int(data["format_version"])
    if version != EPISODE_FORMAT_VERSION:
        raise EpisodeFormatError(f"{p}: episode format_version {version} is not supported "
                                 f"(this build reads {EPISODE_FORMAT_VERSION})")
    images = {k.split(".", 1)[1]: v for k, v in data.items() if k.startswith("image.")}
    meta = json.loads(str(data["meta"])) if "meta" in data else {}
    try:
        return Episode(images, data["state"], data["actions"], str(data["prompt"]),
                       float(data["dt"]), meta, data.get("objects"), data.get("chunks"))
    except EpisodeFormatError as exc:
        raise EpisodeFormatError(f"{p}: {exc}") from None


def episode_files(directory: str | Path) -> list[Path]:
    """Sorted episode files of a directory."""
    return sorted(Path(directory).glob(EPISODE_GLOB))


def load_episodes(directory: str | Path) -> list[Episode]:
    """All episodes of a directory, in file order.

    Raises:
        EpisodeFormatError: the directory does not exist or holds no episode files.
    """
    d = Path(directory)
    if not d.is_dir():
        raise EpisodeFormatError(f"episode directory {d} does not exist")
    files = episode_files(d)
    if not files:
        raise EpisodeFormatError(f"{d} holds no {EPISODE_GLOB} files")
    return [load_episode(f) for f in files]
