"""Chunk cutting, training statistics and batching.

A training sample starts at any step i of an episode: the observation at step i and the
chunk ``actions[i : i + T]``. Past the episode's end the chunk is padded the way the paper's
pipeline does it: the last absolute pose is repeated, i.e. zero EE deltas and the gripper held
at its last value. Every sample starts at a real step, so there are no zero-padded prefixes.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from policy_server.bases import make_basis
from vla_contracts.chunk_spec import STATE_GRIPPER_OFFSET, STATE_PER_ARM, ChunkSpec
from policy_server.data.episodes import Episode, EpisodeFormatError
from policy_server.models.config import ModelConfig
from policy_server.models.inputs import images_to_tensor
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


def check_episodes(episodes: Sequence[Episode], spec: ChunkSpec, cfg: ModelConfig) -> None:
    """Raise :class:`EpisodeFormatError` if episodes do not fit the chunk / model config."""
    if not episodes:
        raise EpisodeFormatError("no episodes to train on")
    for i, ep in enumerate(episodes):
        missing = [c for c in cfg.cameras if c not in ep.images]
        if missing:
            raise EpisodeFormatError(f"episode {i} lacks cameras {missing}; model.cameras = "
                                     f"{list(cfg.cameras)}, episode has {sorted(ep.images)}")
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
    states = np.concatenate([ep.state for ep in episodes])
    grip = {c: (0.0, 1.0) for c in spec.gripper_index}
    action_norm = QuantileNormalizer.fit(actions, fixed=grip)
    grip_state = {STATE_PER_ARM * a + STATE_GRIPPER_OFFSET: (0.0, 1.0)
                  for a in range(len(spec.arms))}
    state_norm = QuantileNormalizer.fit(states, fixed=grip_state)
    starts = [(e, i) for e, ep in enumerate(episodes) for i in range(ep.length)]
    rng = np.random.default_rng(seed)
    if len(starts) > max_chunks:
        starts = [starts[j] for j in rng.choice(len(starts), max_chunks, replace=False)]
    chunks = np.stack([cut_chunk(episodes[e].actions, i, spec.T, spec.gripper_index)
                       for e, i in starts])
    normed = action_norm.normalize(chunks.astype(np.float64))[..., list(spec.smooth_index)]
    theta = make_basis(cfg.basis, spec.T, spec.K).encode(normed)
    lo, hi = theta.min(0), theta.max(0)
    pad = np.maximum(1e-3, 1e-3 * (hi - lo))
    return Stats(action_norm, state_norm, lo - pad, hi + pad)


class ChunkDataset:
    """All (observation, chunk) samples of some episodes, held in memory as tensors.

    Images are resized once to ``cfg.image_size`` and kept as uint8; :meth:`batch` returns
    float model inputs with normalised state and actions.
    """

    def __init__(self, episodes: Sequence[Episode], spec: ChunkSpec, cfg: ModelConfig,
                 stats: Stats) -> None:
        check_episodes(episodes, spec, cfg)
        self.spec, self.cfg, self.stats = spec, cfg, stats
        imgs: dict[str, list[torch.Tensor]] = {c: [] for c in cfg.cameras}
        states, chunks, tokens = [], [], []
        for ep in episodes:
            for cam in cfg.cameras:
                x = images_to_tensor(ep.images[cam], cfg.image_size)
                imgs[cam].append(((x + 1.0) * 127.5).round().clamp(0, 255).to(torch.uint8))
            states.append(stats.state.normalize(ep.state.astype(np.float64)))
            cut = np.stack([cut_chunk(ep.actions, i, spec.T, spec.gripper_index)
                            for i in range(ep.length)])
            chunks.append(stats.action.normalize(cut.astype(np.float64)))
            feats = prompt_features(ep.prompt, cfg.text_encoder, cfg.vocab_size,
                                    cfg.max_prompt_tokens)
            tokens += [feats] * ep.length
        self.images = {c: torch.cat(v) for c, v in imgs.items()}
        self.state = torch.as_tensor(np.concatenate(states), dtype=torch.float32)
        self.actions = torch.as_tensor(np.concatenate(chunks), dtype=torch.float32)
        self.tokens = torch.as_tensor(np.stack(tokens))

    def __len__(self) -> int:
        return int(self.state.shape[0])

    def batch(self, index: np.ndarray | Sequence[int],
              device: torch.device | str = "cpu") -> dict:
        """Model inputs for the samples ``index``."""
        idx = torch.as_tensor(np.asarray(index), dtype=torch.long)
        images = {c: (v[idx].to(device, torch.float32) / 127.5 - 1.0)
                  for c, v in self.images.items()}
        return {"images": images, "state": self.state[idx].to(device),
                "tokens": self.tokens[idx].to(device), "actions": self.actions[idx].to(device)}
