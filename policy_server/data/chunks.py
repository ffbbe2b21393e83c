"""Chunk cutting, training statistics and batching.

A training sample starts at any step i of an episode: the observation at step i and the
chunk ``actions[i : i + T]`` (or, for noise-injected demonstrations that carry them, the
expert's own chunk ``chunks[i]`` queried in that state). Past the episode's end the chunk is
padded by repeating the last absolute pose, i.e. zero EE deltas and the gripper held at its
last value: this project's choice, the paper does not specify how chunks are padded. Every
sample starts at a real step, so there are no zero-padded prefixes. In the ``state``
observation mode the state vector is the proprioception followed by the episode's object
poses (:func:`policy_server.models.inputs.model_state`).
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from policy_server.bases import make_basis
from vla_contracts.chunk_spec import STATE_GRIPPER_OFFSET, STATE_PER_ARM, ChunkSpec
from policy_server.data.augment import draw_shifts, random_shift
from policy_server.data.episodes import Episode, EpisodeFormatError
from policy_server.data.frame_store import FrameStore, in_memory_store
from policy_server.models.config import ModelConfig
from policy_server.data.objects import OBJECT_POSE_DIM
from policy_server.models.inputs import model_state
from policy_server.models.text import prompt_features
from policy_server.normalization import QuantileNormalizer, Stats

DT_TOLERANCE = 1e-3  # relative


def cut_chunk(actions: np.ndarray, start: int, T: int,
              gripper_index: Sequence[int]) -> np.ndarray:
    """``actions[start : start + T]`` padded past the end with zero deltas + held gripper.

    Args:
        actions: (N, D) per-step actions of one episode.
        start: first step, ``0 <= start < N``.
        T: chunk length.
        gripper_index: columns holding absolute gripper targets.

    Returns:
        float32 (T, D).
    """
    n = actions.shape[0]
    if not 0 <= start < n:
        raise ValueError(f"chunk start {start} outside the episode's steps [0, {n})")
    chunk = np.zeros((T, actions.shape[1]), dtype=np.float32)
    real = actions[start: start + T]
    chunk[: len(real)] = real
    if len(real) < T:
        grip = list(gripper_index)
        chunk[len(real):, grip] = actions[-1, grip]
    return chunk


def sample_chunk(ep: Episode, start: int, spec: ChunkSpec) -> np.ndarray:
    """The training chunk of step ``start``: the expert's chunk recorded there, else
    :func:`cut_chunk` of the actions."""
    if ep.chunks is not None:
        return ep.chunks[start]
    return cut_chunk(ep.actions, start, spec.T, spec.gripper_index)


def check_episodes(episodes: Sequence[Episode], spec: ChunkSpec, cfg: ModelConfig) -> None:
    """Raise :class:`EpisodeFormatError` if episodes do not fit the chunk / model config."""
    if not episodes:
        raise EpisodeFormatError("no episodes to train on")
    for i, ep in enumerate(episodes):
        if cfg.observation == "state":
            m = OBJECT_POSE_DIM * len(cfg.objects)
            if ep.objects is None or ep.objects.shape[1] != m:
                got = None if ep.objects is None else ep.objects.shape[1]
                raise EpisodeFormatError(
                    f"episode {i}: the state observation mode needs the objects' poses "
                    f"({m} values for {list(cfg.objects)}), the episode has {got}; record "
                    "demonstrations with hermite-vla demos")
        if ep.chunks is not None and ep.chunks.shape[1:] != (spec.T, spec.D):
            raise EpisodeFormatError(f"episode {i} carries expert chunks of shape "
                                     f"{ep.chunks.shape[1:]}, chunk needs (T={spec.T}, "
                                     f"D={spec.D})")
        missing = [c for c in cfg.cameras if c not in ep.frame_index] \
            if cfg.observation == "images" else []
        if missing:
            raise EpisodeFormatError(f"episode {i} lacks cameras {missing}; model.cameras = "
                                     f"{list(cfg.cameras)}, episode has {ep.cameras}")
        if ep.actions.shape[1] != spec.D or ep.state.shape[1] != spec.state_dim:
            raise EpisodeFormatError(
                f"episode {i} has D={ep.actions.shape[1]}, state {ep.state.shape[1]}; chunk "
                f"arms {list(spec.arms)} need D={spec.D}, state {spec.state_dim}")
        if abs(ep.dt - spec.dt) > DT_TOLERANCE * spec.dt:
            raise EpisodeFormatError(
                f"episode {i} has dt={ep.dt:.6g} s but chunk.rate_hz={spec.rate_hz} needs "
                f"dt={spec.dt:.6g} s; record (or resample) demonstrations at the chunk rate")


def compute_stats(episodes: Sequence[Episode], spec: ChunkSpec, cfg: ModelConfig,
                  max_chunks: int = 20000, seed: int = 0) -> Stats:
    """Quantile stats of actions and state, and per-coordinate min/max of the basis
    coordinates of normalised training chunks (the DH quantisation range)."""
    actions = np.concatenate([ep.actions for ep in episodes])
    states = np.concatenate([model_state(ep.state, ep.objects, cfg) for ep in episodes])
    grip = {c: (0.0, 1.0) for c in spec.gripper_index}
    action_norm = QuantileNormalizer.fit(actions, fixed=grip)
    grip_state = {STATE_PER_ARM * a + STATE_GRIPPER_OFFSET: (0.0, 1.0)
                  for a in range(len(spec.arms))}
    state_norm = QuantileNormalizer.fit(states, fixed=grip_state)
    starts = [(e, i) for e, ep in enumerate(episodes) for i in range(ep.length)]
    rng = np.random.default_rng(seed)
    if len(starts) > max_chunks:
        starts = [starts[j] for j in rng.choice(len(starts), max_chunks, replace=False)]
    chunks = np.stack([sample_chunk(episodes[e], i, spec) for e, i in starts])
    normed = action_norm.normalize(chunks.astype(np.float64))[..., list(spec.smooth_index)]
    theta = make_basis(cfg.basis, spec.T, spec.K).encode(normed)
    lo, hi = theta.min(0), theta.max(0)
    pad = np.maximum(1e-3, 1e-3 * (hi - lo))
    return Stats(action_norm, state_norm, lo - pad, hi + pad)


class ChunkDataset:
    """All (observation, chunk) samples of some episodes.

    Frames stay uint8 in a :class:`FrameStore` (once per rendered frame, at
    ``cfg.image_size``), read per batch; each sample keeps the row of the latest frame at its
    step (``Episode.frame_index``), so a step sees the frame the policy would get at
    deployment. State, chunks and prompt features are held as tensors. :meth:`batch` returns
    float model inputs with normalised state and actions.

    Args:
        episodes: with images, or without (frames moved into ``frames`` by
            :func:`policy_server.data.frame_store.build_frame_store`).
        frames: the store the image-less episodes' ``frame_index`` rows refer to; default:
            the episodes' own frames are put into an in-memory store.
    """

    def __init__(self, episodes: Sequence[Episode], spec: ChunkSpec, cfg: ModelConfig,
                 stats: Stats, frames: FrameStore | None = None) -> None:
        check_episodes(episodes, spec, cfg)
        self.spec, self.cfg, self.stats = spec, cfg, stats
        cams = tuple(cfg.cameras) if cfg.observation == "images" else ()
        if cams and frames is None:
            frames, episodes = in_memory_store(episodes, cams, cfg.image_size)
        self.frames = frames
        states, chunks, tokens = [], [], []
        rows: dict[str, list[np.ndarray]] = {c: [] for c in cams}
        for ep in episodes:
            for cam in cams:
                rows[cam].append(ep.frame_index[cam])
            states.append(stats.state.normalize(model_state(ep.state, ep.objects, cfg)))
            cut = np.stack([sample_chunk(ep, i, spec) for i in range(ep.length)])
            chunks.append(stats.action.normalize(cut.astype(np.float64)).astype(np.float32))
            feats = prompt_features(ep.prompt, cfg.text_encoder, cfg.vocab_size,
                                    cfg.max_prompt_tokens)
            tokens += [feats] * ep.length
        self.frame_rows = {c: np.concatenate(v) for c, v in rows.items()}
        """camera -> int64 (n_samples,) store row of the frame each sample sees."""
        self.state = torch.as_tensor(np.concatenate(states), dtype=torch.float32)
        self.actions = torch.as_tensor(np.concatenate(chunks), dtype=torch.float32)
        self.tokens = torch.as_tensor(np.stack(tokens))

    def __len__(self) -> int:
        return int(self.state.shape[0])

    def batch(self, index: np.ndarray | Sequence[int], device: torch.device | str = "cpu",
              shift_px: int = 0, shifts: np.ndarray | None = None) -> dict:
        """Model inputs for the samples ``index``; with ``shift_px > 0`` the images are
        shifted by up to that many pixels (training augmentation,
        :func:`policy_server.data.augment.random_shift`) at the crop offsets ``shifts``
        (``(len(index), n_cameras, 2)``, in ``cfg.cameras`` order; default drawn here)."""
        index = np.asarray(index, dtype=np.int64)
        idx = torch.as_tensor(index)
        if shift_px and shifts is None:
            shifts = draw_shifts(len(index), len(self.frame_rows), shift_px)
        images = {}
        for k, (cam, rows) in enumerate(self.frame_rows.items()):
            assert self.frames is not None
            x = torch.from_numpy(self.frames.read(cam, rows[index])).permute(0, 3, 1, 2)
            x = x.to(device, torch.float32) / 127.5 - 1.0
            images[cam] = random_shift(x, shift_px, shifts[:, k]) if shift_px else x
        return {"images": images, "state": self.state[idx].to(device),
                "tokens": self.tokens[idx].to(device), "actions": self.actions[idx].to(device)}
