"""Episode format for demonstrations: one compressed ``.npz`` per episode in a directory.

An :class:`Episode` of N steps at period ``dt`` (seconds) holds, for step i:

- ``images[cam]``: uint8 (M, H, W, 3) RGB, every frame the camera rendered, once each (a
  camera renders slower than the control rate, so M < N; older files hold one frame per
  step, M = N);
- ``frame_index[cam][i]``: int64, the row of ``images[cam]`` holding the latest frame at
  step i, i.e. what the policy gets at deployment (the latest published frame);
- ``frame_age[cam][i]``: float32 seconds from that frame's render stamp to step i (>= 0; 0
  for per-step files, whose frame ages are unknown);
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

An episode needs at least one camera or the ``objects`` array. An episode whose frames were
moved into a :class:`policy_server.data.frame_store.FrameStore` for training keeps
``frame_index`` (rows of the store) and ``frame_age`` with ``images`` empty.

File keys (format_version 2): ``format_version``, ``prompt`` (str), ``dt``, ``state``,
``actions``, ``image.<cam>``, ``frame_index.<cam>`` and ``frame_age.<cam>`` per camera, and
optional ``objects``, ``chunks``, ``meta`` (a JSON string). Format 1 files (one frame per step,
no ``frame_index`` / ``frame_age``) are read too.
"""
from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

EPISODE_FORMAT_VERSION = 2
READABLE_EPISODE_VERSIONS = (1, 2)
EPISODE_GLOB = "episode_*.npz"


class EpisodeFormatError(ValueError):
    """An episode file or object does not follow the format above."""


@dataclass
class Episode:
    """One demonstration (see the module docstring for the per-step meaning).

    Attributes:
        images: camera name -> uint8 (M, H, W, 3), each rendered frame once.
        state: float32 (N, 8 * n_arms).
        actions: float32 (N, D).
        prompt: language instruction.
        dt: step period in seconds.
        meta: free-form JSON-able info (task, success, seed, source, ...).
        objects: float32 (N, 7 * n_objects) or None.
        chunks: float32 (N, T, D) or None.
        frame_index: camera name -> int64 (N,) row of the latest frame at each step (default:
            one frame per step, ``arange(N)``).
        frame_age: camera name -> float32 (N,) seconds since that frame was rendered (default
            zeros).
    """

    images: dict[str, np.ndarray]
    state: np.ndarray
    actions: np.ndarray
    prompt: str
    dt: float
    meta: dict[str, Any] = field(default_factory=dict)
    objects: np.ndarray | None = None
    chunks: np.ndarray | None = None
    frame_index: dict[str, np.ndarray] = field(default_factory=dict)
    frame_age: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.state = np.asarray(self.state, dtype=np.float32)
        self.actions = np.asarray(self.actions, dtype=np.float32)
        if self.objects is not None:
            self.objects = np.asarray(self.objects, dtype=np.float32)
        if self.chunks is not None:
            self.chunks = np.asarray(self.chunks, dtype=np.float32)
        self.images = {str(k): np.asarray(v) for k, v in self.images.items()}
        n = self.length
        self.frame_index = {str(c): np.asarray(self.frame_index.get(c, np.arange(n)),
                                               dtype=np.int64)
                            for c in (*self.images, *self.frame_index)}
        self.frame_age = {c: np.asarray(self.frame_age.get(c, np.zeros(n)), dtype=np.float32)
                          for c in self.frame_index}
        self.validate()

    @property
    def length(self) -> int:
        return int(self.state.shape[0])

    @property
    def cameras(self) -> list[str]:
        """Camera names (also those whose frames live in a frame store)."""
        return sorted(self.frame_index)

    def step_frames(self, cam: str) -> np.ndarray:
        """uint8 (N, H, W, 3): the frame seen at every step (held frames repeated)."""
        return self.images[cam][self.frame_index[cam]]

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
        if not self.frame_index and self.objects is None:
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
            if img.dtype != np.uint8 or img.ndim != 4 or img.shape[0] < 1 or img.shape[3] != 3:
                raise EpisodeFormatError(f"images[{cam!r}] must be uint8 (M >= 1, H, W, 3), "
                                         f"got {img.dtype} {img.shape}")
        for cam, idx in self.frame_index.items():
            rows = self.images[cam].shape[0] if cam in self.images else None
            if idx.shape != (n,) or (n and idx.min() < 0) or \
                    (rows is not None and idx.max() >= rows):
                raise EpisodeFormatError(f"frame_index[{cam!r}] must be (N={n},) rows in "
                                         f"[0, {rows}), got shape {idx.shape}")
            if np.any(np.diff(idx) < 0):
                raise EpisodeFormatError(f"frame_index[{cam!r}] must not decrease (a step sees "
                                         "its latest frame)")
            age = self.frame_age[cam]
            if age.shape != (n,) or not np.all(np.isfinite(age)) or np.any(age < 0):
                raise EpisodeFormatError(f"frame_age[{cam!r}] must be (N={n},) finite seconds "
                                         f">= 0, got shape {age.shape}")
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
    if episode.frame_index and not episode.images:
        raise EpisodeFormatError(f"the frames of cameras {episode.cameras} are in a frame "
                                 "store; save the episode they were taken from")
    arrays |= {f"frame_index.{c}": episode.frame_index[c].astype(np.int32)
               for c in episode.images}
    arrays |= {f"frame_age.{c}": episode.frame_age[c] for c in episode.images}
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
    if version not in READABLE_EPISODE_VERSIONS:
        raise EpisodeFormatError(f"{p}: episode format_version {version} is not supported "
                                 f"(this build reads {list(READABLE_EPISODE_VERSIONS)})")

    def per_camera(prefix: str) -> dict[str, np.ndarray]:
        return {k.split(".", 1)[1]: v for k, v in data.items() if k.startswith(prefix)}

    meta = json.loads(str(data["meta"])) if "meta" in data else {}
    try:
        return Episode(per_camera("image."), data["state"], data["actions"],
                       str(data["prompt"]), float(data["dt"]), meta, data.get("objects"),
                       data.get("chunks"), per_camera("frame_index."),
                       per_camera("frame_age."))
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
