"""Records what the policy code under ``PYTHONPATH`` computes on fixed seeds, for
test_heads_legacy_outputs.py (run as a script, once with the code from before the head
registry and once with the current code).

Usage: ``python head_outputs_recorder.py <create_dir> <load_dir> <bundled_dir> <out.npz>``:
writes one untrained tiny checkpoint per built-in head into ``create_dir``, then loads the
checkpoints in ``load_dir`` and the bundled one and records, per checkpoint, the sampled
chunks (plain, batched, with a guided and a hard real-time-chunking prefix, or the refusal
of a prefix), and for the tiny ones the training loss terms and every gradient on a fixed
batch. Only the public API that both versions share is used.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

from policy_server.checkpoint import create_untrained_checkpoint, load_checkpoint
from policy_server.local_policy import LocalPolicy
from policy_server.models.config import ModelConfig
from policy_server.models.losses import TrainingModel
from vla_contracts.action_prefix import ActionPrefix, PrefixError
from vla_contracts.chunk_spec import ChunkSpec

HEADS = ("flow", "reg", "ch", "dh")
SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=10.0)


def tiny(variant: str) -> ModelConfig:
    return ModelConfig(variant=variant, cameras=("scene",), image_size=(16, 16), d_model=32,
                       cnn_channels=(8, 16), image_tokens=1, expert_layers=1, heads=2,
                       ff_mult=2, aux_hidden=64, bins=64, text_encoder="hashed",
                       vocab_size=64, max_prompt_tokens=4, lambda_hermite=2.0)


def observations(policy: LocalPolicy, n: int, seed: int) -> list[dict]:
    """``n`` observations with seeded content (images, state, objects) around the policy's
    own dummy observation."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        obs = policy.dummy_observation()
        if "images" in obs:
            obs["images"] = {c: rng.integers(0, 256, im.shape, dtype=np.uint8)
                             for c, im in obs["images"].items()}
        obs["state"] = (obs["state"] + rng.normal(0, 0.05, obs["state"].shape)).astype(np.float32)
        if "objects" in obs:
            obs["objects"] = (obs["objects"] + rng.normal(0, 0.05, obs["objects"].shape)
                              ).astype(np.float32)
            obs["prompt"] = "open the pot, put the block in, close the pot"
        else:
            obs["prompt"] = "reach target 0"
        out.append(obs)
    return out


def record_sampling(name: str, path: Path, out: dict[str, np.ndarray]) -> None:
    policy = LocalPolicy.from_checkpoint(path, warmup=False, seed=5)
    obs = observations(policy, 3, seed=1)
    out[f"{name}/plain0"] = policy.infer(obs[0])["actions"]
    out[f"{name}/plain1"] = policy.infer(obs[0])["actions"]  # the generator moved on
    batch = policy.infer_batch(obs)
    for i, item in enumerate(batch):
        out[f"{name}/batch{i}"] = item["actions"]
    prefix = out[f"{name}/plain0"][2:8]
    for mode in ("guided", "hard"):
        policy.reset()
        try:
            out[f"{name}/{mode}"] = policy.infer(obs[1], ActionPrefix(prefix, 2, mode))["actions"]
        except PrefixError as exc:
            out[f"{name}/{mode}_refused"] = np.array(str(exc))


def record_loss(name: str, path: Path, out: dict[str, np.ndarray]) -> None:
    ck = load_checkpoint(path)
    torch.manual_seed(11)
    model = TrainingModel(ck.spec, ck.model)
    model.net = ck.net.train()  # the checkpoint's weights (and DH's quantisation range)
    g = torch.Generator().manual_seed(3)
    batch = {"images": {"scene": torch.rand(4, 3, 16, 16, generator=g) * 2 - 1},
             "state": torch.randn(4, 8, generator=g),
             "tokens": torch.randint(0, 64, (4, 4), generator=g),
             "actions": torch.randn(4, SPEC.T, SPEC.D, generator=g).clamp(-1, 1)}
    torch.manual_seed(12)
    loss, terms = model.loss(batch)
    loss.backward()
    for k, v in terms.items():
        out[f"{name}/loss_{k}"] = np.array(v)
    for k, p in model.named_parameters():
        if p.grad is not None:
            out[f"{name}/grad_{k}"] = p.grad.detach().numpy().copy()


def main(create_dir: str, load_dir: str, bundled: str, out_file: str) -> None:
    torch.set_num_threads(1)
    for i, head in enumerate(HEADS):
        create_untrained_checkpoint(Path(create_dir) / head, SPEC, tiny(head), seed=20 + i)
    out: dict[str, np.ndarray] = {}
    for head in HEADS:
        record_sampling(head, Path(load_dir) / head, out)
        record_loss(head, Path(load_dir) / head, out)
    record_sampling("bundled", Path(bundled), out)
    np.savez(out_file, **out)


if __name__ == "__main__":
    main(*sys.argv[1:5])
