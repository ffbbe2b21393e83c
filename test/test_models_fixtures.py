"""Tiny configurations and synthetic episodes shared by the models / training tests."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from vla_contracts.chunk_spec import ChunkSpec
from policy_server.data.episodes import Episode
from policy_server.models.config import ModelConfig, TrainConfig

SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=10.0)


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Tiny models run fastest on one thread when the 2 cores are shared (import this
    fixture into a test module to apply it there); restores the previous setting."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def tiny_model(variant: str = "reg", **kw) -> ModelConfig:
    """A model small enough to train in seconds on one core."""
    train = kw.pop("train", TrainConfig(steps=60, batch_size=16, lr=2e-3, min_lr=1e-4,
                                        warmup_steps=10, val_fraction=0.0, val_every=0,
                                        ckpt_every=0, log_every=5))
    base = dict(variant=variant, cameras=("scene",), image_size=(16, 16), d_model=32,
                cnn_channels=(8, 16), image_tokens=1, expert_layers=1, heads=2, ff_mult=2,
                aux_hidden=64, bins=64, text_encoder="hashed", vocab_size=64,
                max_prompt_tokens=4, train=train)
    base.update(kw)
    return ModelConfig(**base)


def synthetic_episodes(n: int = 2, steps: int = 12, size: int = 16, seed: int = 0,
                       cameras=("scene",), n_arms: int = 1) -> list[Episode]:
    """Smooth per-step deltas, a gripper closing half-way, images that encode the step."""
    rng = np.random.default_rng(seed)
    out = []
    for e in range(n):
        t = np.arange(steps, dtype=np.float64)
        acts, state = [], []
        for a in range(n_arms):
            phase = rng.uniform(0, 2 * np.pi)
            d = np.zeros((steps, 7))
            d[:, 0] = 0.01 * np.sin(t / 3 + phase)
            d[:, 1] = 0.006 * np.cos(t / 4 + phase)
            d[:, 2] = 0.002 * (e + 1)
            d[:, 5] = 0.01 * np.sin(t / 5)
            d[:, 6] = (t >= steps // 2).astype(float)
            d[-1, :6] = 0.0
            s = np.zeros((steps, 8))
            s[:, :3] = np.cumsum(d[:, :3], 0)
            s[:, 6] = 1.0
            s[:, 7] = d[:, 6]
            acts.append(d)
            state.append(s)
        imgs = {}
        for c, cam in enumerate(cameras):
            img = np.zeros((steps, size, size, 3), np.uint8)
            img[..., 0] = (t[:, None, None] * 255 / steps).astype(np.uint8)
            img[..., 1] = 40 * e + 20 * c
            imgs[cam] = img
        out.append(Episode(imgs, np.concatenate(state, 1), np.concatenate(acts, 1),
                           f"reach target {e}", SPEC.dt))
    return out


def test_synthetic_episodes_match_the_spec():
    eps = synthetic_episodes(n=2, steps=8)
    assert eps[0].actions.shape == (8, SPEC.D) and eps[0].state.shape == (8, 8)
    assert eps[0].dt == SPEC.dt
    assert not np.array_equal(eps[0].actions, eps[1].actions)
