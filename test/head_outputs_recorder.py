"""Records what the policy code under ``PYTHONPATH`` computes on fixed seeds, for
test_heads_legacy_outputs.py (run as a script, once with the code from before the head
registry and once with the current code).

Usage: ``python head_outputs_recorder.py <create_dir> <load_dir> <bundled_dir> <out.npz>``:
writes two untrained tiny checkpoints per built-in head into ``create_dir`` (the models
tests' configuration and test/tiny_model.py's node-test one, two cameras), then loads the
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
import yaml

from policy_server.checkpoint import create_untrained_checkpoint, load_checkpoint
from policy_server.local_policy import LocalPolicy
from policy_server.models import config as model_config
from policy_server.models.config import ModelConfig
from policy_server.models.losses import TrainingModel
from vla_contracts.action_prefix import ActionPrefix, PrefixError
from vla_contracts.chunk_spec import ChunkSpec

HEADS = ("flow", "reg", "ch", "dh")
# Keys added since the reference code, at the values it was built with, so both versions
# write the same architecture (empty where this is the reference code itself).
LEGACY = dict(getattr(model_config, "LEGACY_MODEL_VALUES", {}))
SPEC = ChunkSpec(T=10, W=5, K=2, rate_hz=10.0)


def tiny(variant: str) -> ModelConfig:
    return ModelConfig(variant=variant, cameras=("scene",), image_size=(16, 16), d_model=32,
                       cnn_channels=(8, 16), image_tokens=1, expert_layers=1, heads=2,
                       ff_mult=2, aux_hidden=64, bins=64, text_encoder="hashed",
                       vocab_size=64, max_prompt_tokens=4, lambda_hermite=2.0, **LEGACY)


def tiny_node_model(variant: str) -> tuple[ChunkSpec, ModelConfig]:
    """The chunk and model of test/tiny_model.py's parameter file (beside this script)."""
    from tiny_model import tiny_params_yaml

    params = yaml.safe_load(tiny_params_yaml(variant))["/**"]["ros__parameters"]
    chunk = {k: tuple(v) if isinstance(v, list) else v for k, v in params["chunk"].items()}
    return ChunkSpec(**chunk), ModelConfig.from_dict({**LEGACY, **params["model"]})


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
            out[f"{name}/{mode}_refused"] = np.array(type(exc).__name__)  # not its wording


def record_loss(name: str, path: Path, out: dict[str, np.ndarray]) -> None:
    ck = load_checkpoint(path)
    torch.manual_seed(11)
    model = TrainingModel(ck.spec, ck.model)
    model.net = ck.net.train()  # the checkpoint's weights (and DH's quantisation range)
    m, spec = ck.model, ck.spec
    g = torch.Generator().manual_seed(3)
    batch = {"images": {c: torch.rand(4, 3, *m.image_size, generator=g) * 2 - 1
                        for c in m.cameras},
             "state": torch.randn(4, spec.state_dim, generator=g),
             "tokens": torch.randint(0, m.vocab_size, (4, m.max_prompt_tokens), generator=g),
             "actions": torch.randn(4, spec.T, spec.D, generator=g).clamp(-1, 1)}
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
        create_untrained_checkpoint(Path(create_dir) / f"node_{head}", *tiny_node_model(head),
                                    seed=30 + i)
    out: dict[str, np.ndarray] = {}
    for head in HEADS:
        for name in (head, f"node_{head}"):
            record_sampling(name, Path(load_dir) / name, out)
            record_loss(name, Path(load_dir) / name, out)
    record_sampling("bundled", Path(bundled), out)
    np.savez(out_file, **out)


if __name__ == "__main__":
    main(*sys.argv[1:5])
