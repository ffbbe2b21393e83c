"""Observation validation and conversion to model tensors (shared by training and inference).

Images: uint8 (H, W, 3) RGB -> float (3, h, w) in [-1, 1], bilinearly resized (antialiased) to
``ModelConfig.image_size`` when they differ. State: float32 ``8 * n_arms`` -> quantile-
normalised. Prompt: str -> hashed token ids.
"""
from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from vla_contracts.chunk_spec import ChunkSpec
from policy_server.models.config import ModelConfig
from policy_server.models.text import prompt_features
from policy_server.normalization import QuantileNormalizer
from vla_contracts.chunk_spec import STATE_PER_ARM


class ObservationError(ValueError):
    """An observation does not match the policy's ``observation_spec``."""


def observation_spec(spec: ChunkSpec, cfg: ModelConfig) -> dict[str, Any]:
    """Nested description of the observation, shaped like the observation itself."""
    h, w = cfg.image_size
    return {
        "images": {cam: {"shape": [h, w, 3], "dtype": "uint8"} for cam in cfg.cameras},
        "state": {"shape": [STATE_PER_ARM * len(spec.arms)], "dtype": "float32"},
        "prompt": {"shape": [], "dtype": "str"},
    }


def images_to_tensor(images: np.ndarray | torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """uint8 (N, H, W, 3) -> float32 (N, 3, h, w) in [-1, 1], resized to ``size`` if needed."""
    x = torch.as_tensor(np.asarray(images) if not isinstance(images, torch.Tensor) else images)
    x = x.permute(0, 3, 1, 2).to(torch.float32) / 127.5 - 1.0
    if tuple(x.shape[-2:]) != tuple(size):
        x = F.interpolate(x, size=tuple(size), mode="bilinear", antialias=True,
                          align_corners=False)
    return x


def check_observation(obs: Any, spec: ChunkSpec, cfg: ModelConfig) -> None:
    """Raise :class:`ObservationError` naming the first thing wrong with ``obs``."""
    if not isinstance(obs, dict):
        raise ObservationError(f"observation must be a dict with keys ['images', 'state', "
                               f"'prompt'], got {type(obs).__name__}")
    missing = [k for k in ("images", "state", "prompt") if k not in obs]
    if missing:
        raise ObservationError(f"observation lacks {missing}; required: ['images', 'state', "
                               f"'prompt'], got {sorted(obs)}")
    images = obs["images"]
    if not isinstance(images, dict):
        raise ObservationError("observation['images'] must map camera name -> uint8 HxWx3")
    absent = [c for c in cfg.cameras if c not in images]
    if absent:
        raise ObservationError(f"observation['images'] lacks cameras {absent}; the policy "
                               f"needs {list(cfg.cameras)}, got {sorted(images)}")
    for cam in cfg.cameras:
        img = np.asarray(images[cam])
        if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
            raise ObservationError(f"observation['images'][{cam!r}] must be uint8 (H, W, 3) "
                                   f"RGB, got {img.dtype} {img.shape}")
    n = STATE_PER_ARM * len(spec.arms)
    state = np.asarray(obs["state"])
    if state.shape != (n,) or not np.issubdtype(state.dtype, np.number):
        raise ObservationError(f"observation['state'] must be float32 of shape ({n},) (per arm "
                               f"pos xyz, quat xyzw, gripper), got {state.dtype} {state.shape}")
    if not np.all(np.isfinite(state)):
        raise ObservationError("observation['state'] contains NaN or inf")
    if not isinstance(obs["prompt"], str):
        raise ObservationError(f"observation['prompt'] must be a str, got "
                               f"{type(obs['prompt']).__name__}")


class ObservationBatcher:
    """Validates observations and stacks them into model inputs (token ids cached per prompt)."""

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig, state_norm: QuantileNormalizer,
                 device: torch.device) -> None:
        self.spec, self.cfg, self.state_norm, self.device = spec, cfg, state_norm, device
        self._prompts: dict[str, np.ndarray] = {}

    def prompt(self, prompt: str) -> np.ndarray:
        """Prompt features, computed once per distinct prompt (ids or sentence embedding)."""
        if prompt not in self._prompts:
            if len(self._prompts) > 4096:
                self._prompts.clear()
            self._prompts[prompt] = prompt_features(prompt, self.cfg.text_encoder,
                                                    self.cfg.vocab_size,
                                                    self.cfg.max_prompt_tokens)
        return self._prompts[prompt]

    def __call__(self, observations: list[dict[str, Any]]):
        """Return ``(images {cam: (B, 3, h, w)}, state (B, S), prompt features)`` on device
        (prompt features: (B, L) int64 ids or (B, 384) float32 embeddings)."""
        for obs in observations:
            check_observation(obs, self.spec, self.cfg)
        images = {}
        for cam in self.cfg.cameras:
            per = [images_to_tensor(np.asarray(o["images"][cam])[None], self.cfg.image_size)
                   for o in observations]
            images[cam] = torch.cat(per, 0).to(self.device)
        state = np.stack([np.asarray(o["state"], dtype=np.float64) for o in observations])
        state_t = torch.as_tensor(self.state_norm.normalize(state), dtype=torch.float32)
        tokens = torch.as_tensor(np.stack([self.prompt(o["prompt"]) for o in observations]))
        return images, state_t.to(self.device), tokens.to(self.device)
