"""In-process :class:`~policy_server.policy.Policy` backed by a checkpoint (any registered head).

Inference runs under ``torch.inference_mode``; the flow sampler's noise comes from a private
``torch.Generator`` seeded at construction and on :meth:`LocalPolicy.reset`, so the same
seed and observations give the same chunks.
"""
from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

from policy_server.checkpoint import load_checkpoint
from policy_server.data.objects import OBJECT_POSE_DIM
from vla_contracts.chunk_spec import ChunkSpec
from policy_server.models.config import ModelConfig
from policy_server.models.inputs import ObservationBatcher, observation_spec
from policy_server.models.nets import PolicyNet
from policy_server.models.heads.registry import rtc_head_names
from policy_server.models.rtc import PrefixGuidance
from policy_server.models.text import ready_features
from policy_server.normalization import Stats
from vla_contracts.action_prefix import (PREFIX_KEY, RTC_MODES, ActionPrefix, PrefixError,
                                         check_head, soft_weights)

DEVICES = ("cpu", "cuda")


def resolve_device(device: str | torch.device) -> torch.device:
    """Validate a device name.

    Raises:
        ValueError: not cpu / cuda[:n], or CUDA requested but unavailable.
    """
    try:
        dev = torch.device(device)
    except RuntimeError:
        dev = None
    if dev is None or dev.type not in DEVICES:
        raise ValueError(f"device {str(device)!r} not supported; use one of {list(DEVICES)}")
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' requested but torch sees no CUDA device; use 'cpu'")
    return dev


class LocalPolicy:
    """One checkpoint, served in-process.

    Args:
        net: inference network (eval mode, on ``device``).
        spec: chunk layout.
        model: model configuration (variant, cameras, image size, ...).
        stats: normalisation statistics.
        device: torch device.
        seed: seed of the sampler's noise generator.
        compile: wrap the network's sampler in ``torch.compile``.
        checkpoint: where it came from (reported in metadata).
    """

    def __init__(self, net: PolicyNet, spec: ChunkSpec, model: ModelConfig, stats: Stats,
                 device: str | torch.device = "cpu", seed: int = 0, compile: bool = False,
                 checkpoint: str | Path | None = None) -> None:
        self.device = resolve_device(device)
        self.net = net.to(self.device).eval()
        self.spec, self.model, self.stats = spec, model, stats
        self.seed = int(seed)
        self._batcher = ObservationBatcher(spec, model, stats.state, self.device)
        self._sample = torch.compile(self.net.sample_actions) if compile \
            else self.net.sample_actions
        self._generator = torch.Generator(device="cpu")
        self._generator.manual_seed(self.seed)
        self._metadata = {
            "variant": model.variant,
            "basis": model.basis,
            "action_spec": {"T": spec.T, "D": spec.D, "channels": list(spec.joint_names),
                            "dt": spec.dt, "variant": model.variant},
            "observation_spec": observation_spec(spec, model),
            "observation_mode": model.observation,
            "chunk": {"T": spec.T, "W": spec.W, "K": spec.K, "rate_hz": spec.rate_hz,
                      "arms": list(spec.arms), "frame_id": spec.frame_id},
            "device": str(self.device),
            "checkpoint": str(checkpoint) if checkpoint is not None else None,
            "num_parameters": sum(p.numel() for p in self.net.parameters()),
            "rtc": {"modes": list(RTC_MODES) if self.net.supports_rtc else [],
                    "key": PREFIX_KEY, "heads": list(rtc_head_names())},  # for messages
        }

    @classmethod
    def from_checkpoint(cls, path: str | Path, device: str = "cpu", compile: bool = False,
                        warmup: bool = True, seed: int = 0) -> "LocalPolicy":
        """Load a checkpoint directory; optionally run one warm-up inference.

        Raises:
            CheckpointError: the checkpoint is missing, corrupt or mismatched.
            ValueError: bad device.
        """
        dev = resolve_device(device)
        ck = load_checkpoint(path, dev)
        policy = cls(ck.net, ck.spec, ck.model, ck.stats, dev, seed, compile, ck.path)
        if warmup:
            policy.warmup()
        return policy

    @property
    def metadata(self) -> dict[str, Any]:
        return self._metadata

    def dummy_observation(self) -> dict[str, Any]:
        """A valid observation (grey images or, in the ``state`` mode, objects at the origin;
        zero state) for warm-up and benchmarks."""
        h, w = self.model.image_size
        state = np.zeros(self.spec.state_dim, dtype=np.float32)
        state[6::8] = 1.0  # identity quaternions (w = 1)
        if self.model.observation == "state":
            objects = np.zeros(OBJECT_POSE_DIM * len(self.model.objects), dtype=np.float32)
            objects[6::OBJECT_POSE_DIM] = 1.0
            return {"state": state, "objects": objects, "prompt": "warm up"}
        return {"images": {c: np.full((h, w, 3), 127, np.uint8) for c in self.model.cameras},
                "state": state, "prompt": "warm up"}

    def warmup(self, n: int = 2) -> None:
        """Run ``n`` inferences (compiles / allocates) and, for a flow-based head, one with a
        guided prefix (the first vector-Jacobian product imports and allocates for seconds),
        then restore the noise generator."""
        for _ in range(n):
            out = self.infer(self.dummy_observation())
        if n and self.net.supports_rtc:
            self.infer(self.dummy_observation(), ActionPrefix(out["actions"][1:], 1, "guided"))
        self.reset()

    def prompt_ready(self, prompt: str) -> bool:
        """True when inference on ``prompt`` will not run the text encoder (its features are
        in the batcher's memo or the embedding cache)."""
        if self._batcher.memoised(prompt):
            return True
        features = ready_features(prompt, self.model.text_encoder, self.model.vocab_size,
                                  self.model.max_prompt_tokens)
        if features is None:
            return False
        self._batcher.remember(prompt, features)  # held for inference, whatever the cache does
        return True

    def prepare_prompt(self, prompt: str) -> None:
        """Compute ``prompt``'s features ahead of inference and hand them to the batcher's
        memo, where inference finds them whatever the embedding cache has evicted since
        (the server calls this on its prompt worker, so an unseen prompt never holds the
        inference thread)."""
        self._batcher.prompt(prompt)

    def reset(self) -> None:
        """Reseed the sampler's noise generator (no other per-episode state)."""
        self._generator.manual_seed(self.seed)

    def infer(self, observation: dict[str, Any],
              prefix: ActionPrefix | None = None) -> dict[str, Any]:
        """One chunk: ``{"actions": float32 (T, D), "policy_timing": {"infer_ms": ...}}``.

        Gripper channels are clipped to their valid range [0, 1].

        Args:
            observation: see :mod:`policy_server.policy`; may carry ``PREFIX_KEY``.
            prefix: the committed prefix of real-time chunking (overrides the key); the
                result then also has ``"rtc": {"mode", "frozen_steps", "length"}``.

        Raises:
            ObservationError: the observation does not match ``metadata["observation_spec"]``.
            PrefixError: a malformed prefix, one longer than T or of another width than D,
                or a prefix for the ``dh`` head (names the heads that support it).
        """
        if prefix is not None:
            observation = dict(observation, **{PREFIX_KEY: prefix})
        return self.infer_batch([observation])[0]

    def _prefixes(self, observations: list[dict[str, Any]]) -> list[ActionPrefix | None]:
        out: list[ActionPrefix | None] = []
        for obs in observations:
            raw = obs.get(PREFIX_KEY) if isinstance(obs, dict) else None
            if raw is None:
                out.append(None)
                continue
            p = ActionPrefix.from_wire(raw)
            if not self.net.supports_rtc:  # the network decides; the refusal names the heads
                check_head(self.model.variant, p.mode, [h for h in self._metadata["rtc"]["heads"]
                                                        if h != self.model.variant])
            if p.actions.shape[1] != self.spec.D or p.length > self.spec.T:
                raise PrefixError(f"{PREFIX_KEY}.actions has shape {list(p.actions.shape)}; "
                                  f"this policy needs (P <= T = {self.spec.T}, D = "
                                  f"{self.spec.D})")
            out.append(p)
        return out

    def _sample_prefixed(self, ctx: torch.Tensor,
                         prefixes: list[ActionPrefix | None]) -> torch.Tensor:
        B, T, D = len(prefixes), self.spec.T, self.spec.D
        target = np.zeros((B, T, D))
        weights = np.zeros((B, T))
        frozen = np.zeros((B, T), bool)
        guided = np.zeros(B, bool)
        beta = np.ones(B)
        for b, p in enumerate(prefixes):
            if p is None:
                continue
            target[b, :p.length] = self.stats.action.normalize(p.actions.astype(np.float64))
            guided[b] = p.mode == "guided"
            beta[b] = p.max_guidance
            if guided[b]:
                weights[b] = soft_weights(p.length, p.frozen_steps, T)
            else:
                frozen[b, :p.frozen_steps] = True
        dev, dt = ctx.device, ctx.dtype
        return self.net.sample_actions(ctx, self._generator, PrefixGuidance(
            torch.as_tensor(target, dtype=dt, device=dev),
            torch.as_tensor(weights, dtype=dt, device=dev),
            torch.as_tensor(frozen, device=dev), torch.as_tensor(guided, device=dev),
            torch.as_tensor(beta, dtype=dt, device=dev)))

    def infer_batch(self, observations: list[dict[str, Any]]) -> list[dict[str, Any]]:
        """Chunks for several observations in one forward pass (server micro-batching).

        Noise is drawn for the whole batch from the one generator, so a batch of one and a
        single :meth:`infer` give the same chunk for the same generator state.
        """
        if not observations:
            return []
        t0 = time.perf_counter()
        prefixes = self._prefixes(list(observations))
        prefixed = any(p is not None for p in prefixes)
        guided = any(p is not None and p.mode == "guided" for p in prefixes)
        with torch.no_grad() if guided else torch.inference_mode():
            images, state, tokens = self._batcher(list(observations))
            t1 = time.perf_counter()
            ctx = self.net.context(images, state, tokens)
            if prefixed:
                normed = self._sample_prefixed(ctx, prefixes)
            else:
                normed = self._sample(ctx, self._generator)
            actions = self.stats.action.denormalize(normed.double().cpu().numpy())
        actions = actions.astype(np.float32)
        grip = list(self.spec.gripper_index)
        actions[..., grip] = np.clip(actions[..., grip], 0.0, 1.0)
        for i, p in enumerate(prefixes):
            if p is not None and p.mode == "hard":  # exact in chunk units (no round trip)
                actions[i, :p.frozen_steps] = p.actions[:p.frozen_steps]
        t2 = time.perf_counter()
        timing = {"infer_ms": (t2 - t0) * 1e3, "preprocess_ms": (t1 - t0) * 1e3,
                  "model_ms": (t2 - t1) * 1e3, "batch_size": len(observations)}
        out = []
        for i, p in enumerate(prefixes):
            item: dict[str, Any] = {"actions": actions[i], "policy_timing": dict(timing)}
            if p is not None:
                item["rtc"] = {"mode": p.mode, "frozen_steps": p.frozen_steps,
                               "length": p.length}
            out.append(item)
        return out
