"""Observation validation and conversion to model tensors (shared by training and inference).

Images: uint8 (H, W, 3) RGB -> float (3, h, w) in [-1, 1], bilinearly resized (antialiased) to
``ModelConfig.image_size`` when they differ. State: float32 ``8 * n_arms`` -> quantile-
normalised. Prompt: str -> hashed token ids.

``model.observation = "state"`` (privileged simulator state, stand-in only): no images; the
observation carries ``objects`` (float32 ``7 * len(model.objects)``, layout in
:mod:`policy_server.data.objects`) and the model's state vector is ``state`` followed by
``objects``, normalised together (:func:`model_state`).
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from vla_contracts.chunk_spec import ChunkSpec
from policy_server.data.objects import OBJECT_POSE_DIM
from policy_server.models.config import ModelConfig
from policy_server.models.text import prompt_features
from policy_server.normalization import QuantileNormalizer
from vla_contracts.chunk_spec import STATE_PER_ARM


class ObservationError(ValueError):
    """An observation does not match the policy's ``observation_spec``."""


def model_state_dim(spec: ChunkSpec, cfg: ModelConfig) -> int:
    """Width of the model's state vector: proprioception, plus the objects' poses in the
    ``state`` observation mode."""
    extra = OBJECT_POSE_DIM * len(cfg.objects) if cfg.observation == "state" else 0
    return STATE_PER_ARM * len(spec.arms) + extra


def model_state(state: np.ndarray, objects: np.ndarray | None, cfg: ModelConfig) -> np.ndarray:
    """The model's (unnormalised) state vector(s): ``state`` (..., 8 * n_arms), followed in
    the ``state`` mode by ``objects`` (..., 7 * n_objects)."""
    if cfg.observation != "state":
        return np.asarray(state, dtype=np.float64)
    if objects is None:
        raise ObservationError("the state observation mode needs the objects' poses "
                               f"(model.objects = {list(cfg.objects)})")
    return np.concatenate([np.asarray(state, np.float64), np.asarray(objects, np.float64)], -1)


def observation_spec(spec: ChunkSpec, cfg: ModelConfig) -> dict[str, Any]:
    """Nested description of the observation, shaped like the observation itself."""
    h, w = cfg.image_size
    out: dict[str, Any] = {}
    if cfg.observation == "images":
        out["images"] = {cam: {"shape": [h, w, 3], "dtype": "uint8"} for cam in cfg.cameras}
    out["state"] = {"shape": [STATE_PER_ARM * len(spec.arms)], "dtype": "float32"}
    if cfg.observation == "state":
        out["objects"] = {"shape": [OBJECT_POSE_DIM * len(cfg.objects)], "dtype": "float32",
                          "names": list(cfg.objects),
                          "privileged": "simulator object poses (not for real arms)"}
    out["prompt"] = {"shape": [], "dtype": "str"}
    return out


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
    keys = ["images", "state", "prompt"] if cfg.observation == "images" else \
        ["state", "objects", "prompt"]
    if not isinstance(obs, dict):
        raise ObservationError(f"observation must be a dict with keys {keys}, got "
                               f"{type(obs).__name__}")
    missing = [k for k in keys if k not in obs]
    if missing:
        raise ObservationError(f"observation lacks {missing}; required ({cfg.observation} "
                               f"observation mode): {keys}, got {sorted(obs)}")
    if cfg.observation == "state":
        m = OBJECT_POSE_DIM * len(cfg.objects)
        objects = np.asarray(obs["objects"])
        if objects.shape != (m,) or not np.issubdtype(objects.dtype, np.number):
            raise ObservationError(f"observation['objects'] must be float32 of shape ({m},) "
                                   f"(per object of {list(cfg.objects)}: pos xyz, quat xyzw), "
                                   f"got {objects.dtype} {objects.shape}")
        if not np.all(np.isfinite(objects)):
            raise ObservationError("observation['objects'] contains NaN or inf")
    images = obs.get("images", {}) if cfg.observation == "state" else obs["images"]
    if not isinstance(images, dict):
        raise ObservationError("observation['images'] must map camera name -> uint8 HxWx3")
    cams = cfg.cameras if cfg.observation == "images" else ()
    absent = [c for c in cams if c not in images]
    if absent:
        raise ObservationError(f"observation['images'] lacks cameras {absent}; the policy "
                               f"needs {list(cfg.cameras)}, got {sorted(images)}")
    for cam in cams:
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


PROMPT_MEMO_ENTRIES = 64
"""Prompts whose features a batcher keeps at hand (least recently used dropped first). The
bounded embedding cache (:mod:`policy_server.models.text_cache`) holds the rest, so this memo
only saves its lookups on the prompts a robot repeats (at most about 0.1 MB of embeddings)."""


class ObservationBatcher:
    """Validates observations and stacks them into model inputs (prompt features memoised for
    the :data:`PROMPT_MEMO_ENTRIES` most recent prompts). Thread-safe: a server may run
    inference on several threads and fill the memo from its prompt worker."""

    def __init__(self, spec: ChunkSpec, cfg: ModelConfig, state_norm: QuantileNormalizer,
                 device: torch.device) -> None:
        self.spec, self.cfg, self.state_norm, self.device = spec, cfg, state_norm, device
        self._prompts: OrderedDict[str, np.ndarray] = OrderedDict()
        self._memo_lock = threading.Lock()

    def memoised(self, prompt: str) -> bool:
        """True when ``prompt``'s features are in the memo (no lookup, no encoder run)."""
        with self._memo_lock:
            return prompt in self._prompts

    def prompt(self, prompt: str) -> np.ndarray:
        """Prompt features (ids or sentence embedding), from the memo or the text cache.

        The memo is read and updated under a lock; the features are computed outside it
        (the text encoder may take seconds, and other prompts must not wait for it)."""
        with self._memo_lock:
            features = self._prompts.get(prompt)
            if features is not None:
                self._prompts.move_to_end(prompt)
                return features
        features = prompt_features(prompt, self.cfg.text_encoder, self.cfg.vocab_size,
                                   self.cfg.max_prompt_tokens)
        self.remember(prompt, features)
        return features

    def remember(self, prompt: str, features: np.ndarray) -> None:
        """Put ``prompt``'s features in the memo as its most recent entry."""
        with self._memo_lock:
            self._prompts[prompt] = features
            self._prompts.move_to_end(prompt)
            while len(self._prompts) > PROMPT_MEMO_ENTRIES:
                self._prompts.popitem(last=False)

    def __call__(self, observations: list[dict[str, Any]]):
        """Return ``(images {cam: (B, 3, h, w)}, state (B, S), prompt features)`` on device
        (prompt features: (B, L) int64 ids or (B, 384) float32 embeddings)."""
        for obs in observations:
            check_observation(obs, self.spec, self.cfg)
        images = {}
        for cam in self.cfg.cameras if self.cfg.observation == "images" else ():
            per = [images_to_tensor(np.asarray(o["images"][cam])[None], self.cfg.image_size)
                   for o in observations]
            images[cam] = torch.cat(per, 0).to(self.device)
        state = np.stack([model_state(o["state"], o.get("objects"), self.cfg)
                          for o in observations])
        state_t = torch.as_tensor(self.state_norm.normalize(state), dtype=torch.float32)
        tokens = torch.as_tensor(np.stack([self.prompt(o["prompt"]) for o in observations]))
        return images, state_t.to(self.device), tokens.to(self.device)
