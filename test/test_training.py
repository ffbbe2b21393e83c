"""Training: every head's loss decreases and overfits a tiny dataset; resume is exact."""
from __future__ import annotations

import numpy as np
import pytest
import torch

from policy_server.local_policy import LocalPolicy
from policy_server.models.config import TrainConfig
from policy_server.training.schedule import lr_at
from policy_server.training.trainer import Trainer, split_episodes
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401

OVERFIT = TrainConfig(steps=300, batch_size=12, lr=3e-3, min_lr=3e-4, warmup_steps=20,
                      val_fraction=0.0, val_every=0, ckpt_every=0, log_every=10, seed=0)


@pytest.mark.parametrize("variant", ["flow", "reg", "ch", "dh"])
def test_every_head_decreases_its_loss_and_overfits(tmp_path, variant):
    eps = synthetic_episodes(1, steps=12)
    cfg = tiny_model(variant, train=OVERFIT, d_model=48, aux_hidden=96)
    res = Trainer(SPEC, cfg, eps, tmp_path, progress=False).run()
    totals = [h["train_total"] for h in res.history if "train_total" in h]
    assert np.mean(totals[-3:]) < 0.25 * totals[0], totals
    if variant == "reg":
        herm = [h["train_hermite"] for h in res.history if "train_hermite" in h]
        assert herm[-1] < 0.25 * herm[0]
    policy = LocalPolicy.from_checkpoint(res.final, warmup=False)
    ep = eps[0]
    scale = np.abs(ep.actions[:, :6]).max()
    errs = []
    for i in (0, 4, 8):
        obs = {"images": {"scene": ep.images["scene"][i]}, "state": ep.state[i],
               "prompt": ep.prompt}
        target = np.zeros((10, 7), np.float32)
        target[: 12 - i] = ep.actions[i: i + 10]
        target[12 - i:, 6] = ep.actions[-1, 6]
        pred = policy.infer(obs)["actions"]
        errs.append(np.abs(pred[:, :6] - target[:, :6]).mean() / scale)
        assert np.abs(pred[:, 6] - target[:, 6]).mean() < 0.25
    assert np.mean(errs) < 0.2, errs


def test_resume_reproduces_the_uninterrupted_run(tmp_path):
    eps = synthetic_episodes(2, steps=12)
    tc = TrainConfig(steps=8, batch_size=6, lr=1e-3, min_lr=1e-4, warmup_steps=2,
                     val_fraction=0.5, val_every=4, ckpt_every=4, log_every=1, seed=3)
    cfg = tiny_model("reg", train=tc)
    full = Trainer(SPEC, cfg, eps, tmp_path / "full", progress=False).run()
    half = tmp_path / "full" / "checkpoints" / "step_000004"
    resumed = Trainer(SPEC, cfg, eps, tmp_path / "resumed", resume=half, progress=False).run()
    from safetensors.torch import load_file

    a = load_file(str(full.final / "model.safetensors"))
    b = load_file(str(resumed.final / "model.safetensors"))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    h_full = [h for h in full.history if h["step"] > 4 and "train_total" in h]
    h_res = [h for h in resumed.history if "train_total" in h]
    assert [h["train_total"] for h in h_full] == [h["train_total"] for h in h_res]
    vals = [h for h in full.history if "val_total" in h]
    assert [h["step"] for h in vals] == [4, 8]


def test_schedule_warms_up_then_decays_by_cosine():
    lrs = [lr_at(s, 100, 1e-3, 1e-4, 10) for s in range(100)]
    assert lrs[0] == pytest.approx(1e-4) and lrs[9] == pytest.approx(1e-3)
    assert lrs[10] == pytest.approx(1e-3) and lrs[-1] == pytest.approx(1e-4)
    assert all(x >= y for x, y in zip(lrs[10:], lrs[11:]))


def test_split_keeps_one_training_episode():
    eps = synthetic_episodes(3, steps=4)
    tr, va = split_episodes(eps, 0.3)
    assert len(tr) == 2 and len(va) == 1
    tr, va = split_episodes(eps[:1], 0.5)
    assert len(tr) == 1 and va == []


def test_train_config_rejects_bad_values():
    with pytest.raises(ValueError, match="min_lr <= lr"):
        TrainConfig(lr=1e-4, min_lr=1e-3)
    with pytest.raises(ValueError, match="steps must be >= 1"):
        TrainConfig(steps=0)
