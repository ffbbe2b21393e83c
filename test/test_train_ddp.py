"""``hermite-vla train --nproc 2``: PyTorch DDP over gloo on 2 CPU processes matches the
single-process run at the same global batch (loss curve and weights within float tolerance),
rank 0 alone writes the history and checkpoints, and a DDP run resumed from its own
checkpoint ends bit for bit where the uninterrupted DDP run ends."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import load_file

from hermite_vla_ros.cli.main import main
from policy_server.data.episodes import save_episode
from policy_server.training.distributed import DistContext, shard
from test_models_fixtures import one_torch_thread, synthetic_episodes  # noqa: F401
from tiny_model import tiny_params_yaml

pytestmark = pytest.mark.timeout(300)


def _history(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / "history.jsonl").open()]


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return load_file(str(path / "model.safetensors"))


def test_ddp_two_processes_match_single_process_and_resume_bit_exact(tmp_path, capfd):
    for ep in synthetic_episodes(3, steps=12):
        save_episode(tmp_path / "demos", ep)
    cfg = tmp_path / "tiny.yaml"
    cfg.write_text(tiny_params_yaml("flow", 10.0, cameras=("scene",), steps=4, every=2,
                                    warmup=1, driver_hz=10.0))
    base = ["train", "--config", str(cfg), "--data", str(tmp_path / "demos"), "--variant",
            "reg", "--lambda", "0.5", "--no-progress"]
    assert main(base + ["--out", str(tmp_path / "single")]) == 0
    assert main(base + ["--out", str(tmp_path / "ddp"), "--nproc", "2"]) == 0
    out = capfd.readouterr().out
    assert out.count("3 episodes, 36 steps") == 2  # the single run and DDP rank 0 only
    single, ddp = _history(tmp_path / "single"), _history(tmp_path / "ddp")
    assert [sorted(h) for h in single] == [sorted(h) for h in ddp]  # no rank-1 duplicates
    train = [(a, b) for a, b in zip(single, ddp) if "train_total" in a]
    assert [a["step"] for a, _ in train] == [1, 2, 3, 4]
    for a, b in zip(single, ddp):
        for k in a:
            if k.startswith(("train_", "val_")):
                assert b[k] == pytest.approx(a[k], rel=1e-4, abs=1e-6), (a["step"], k)
    ws, wd = _weights(tmp_path / "single" / "final"), _weights(tmp_path / "ddp" / "final")
    assert ws.keys() == wd.keys()
    # weights: relative Frobenius distance over all parameters (AdamW normalises each
    # update, so a parameter whose gradient is ~0 can move by ~lr either way on rounding)
    diff = sum(float((ws[k] - wd[k]).double().norm() ** 2) for k in ws) ** 0.5
    norm = sum(float(ws[k].double().norm() ** 2) for k in ws) ** 0.5
    assert diff / norm < 1e-3, diff / norm
    # resume the DDP run from its step-2 checkpoint under DDP: bit for bit the same end
    half = tmp_path / "ddp" / "checkpoints" / "step_000002"
    assert main(base + ["--out", str(tmp_path / "resumed"), "--nproc", "2",
                        "--resume", str(half)]) == 0
    wr = _weights(tmp_path / "resumed" / "final")
    assert all(torch.equal(wd[k], wr[k]) for k in wd)
    late = [h["train_total"] for h in ddp if h["step"] > 2 and "train_total" in h]
    assert late == [h["train_total"] for h in _history(tmp_path / "resumed")
                    if "train_total" in h]


def test_shard_is_the_contiguous_block_and_needs_a_divisible_batch():
    index = np.arange(8)
    parts = [shard(index, DistContext(r, 2, r, "gloo")) for r in range(2)]
    assert np.array_equal(np.concatenate(parts), index) and len(parts[0]) == 4
    with pytest.raises(ValueError, match="not divisible by the 3 training processes"):
        shard(index, DistContext(0, 3, 0, "gloo"))
