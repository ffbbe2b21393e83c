"""A head plugs in with one class and one register call: configuration validation, the real
trainer, checkpoints and the served policy all find it through the registry."""
from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from hermite_vla_ros.config import ConfigError, from_mapping
from policy_server.local_policy import LocalPolicy
from policy_server.models.config import ModelConfig, TrainConfig
from policy_server.models.heads import registry
from policy_server.models.heads.base import PolicyNet
from policy_server.training.trainer import Trainer
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401
from vla_contracts.action_prefix import ActionPrefix, PrefixError


class MeanChunkHead(PolicyNet):
    """Toy head: one linear map from the mean context token to the whole chunk, trained by
    mean squared error on the normalised chunk; no flow, no real-time chunking."""

    def __init__(self, spec, cfg) -> None:
        super().__init__(spec, cfg)
        self.out = nn.Linear(cfg.d_model, spec.T * spec.D)

    def compute_loss(self, batch, flow_inputs, parts=None):
        mse = F.mse_loss(self.sample_actions(self.batch_context(batch)), batch["actions"])
        return mse, {"mse": mse}

    def sample_actions(self, ctx, generator=None, prefix=None):
        self._refuse_prefix(prefix)
        return self.out(ctx.mean(1)).view(-1, self.T, self.D)


@pytest.fixture
def toy():
    registry.register("mean_chunk", MeanChunkHead)
    yield "mean_chunk"
    registry.unregister("mean_chunk")


def test_an_unknown_head_is_refused_naming_the_registered_ones(toy):
    with pytest.raises(ValueError, match=r"model.variant = 'nope': must be one of "
                                         r"\['flow', 'reg', 'ch', 'dh', 'mean_chunk'\]"):
        ModelConfig(variant="nope")
    with pytest.raises(ConfigError, match=r"model.variant = 'nope'.*'dh', 'mean_chunk'\]"):
        from_mapping({"model": {"variant": "nope"}})
    assert from_mapping({"model": {"variant": toy}}).model.variant == toy


def test_register_refuses_a_taken_name_or_a_non_class(toy):
    with pytest.raises(ValueError, match=r"'ch' is empty or taken; registered: \['flow'"):
        registry.register("ch", MeanChunkHead)
    with pytest.raises(ValueError, match="must be a PolicyNet subclass"):
        registry.register("other", object())
    with pytest.raises(ValueError, match="must be a PolicyNet subclass"):
        registry.register("other", nn.Linear)
    with pytest.raises(ValueError, match="'module:Class'"):
        registry.register("other", "no_colon")
    assert "other" not in registry.head_names()


def test_a_registered_toy_head_trains_through_the_trainer_and_serves(toy, tmp_path):
    eps = synthetic_episodes(2, steps=12)
    train = TrainConfig(steps=40, batch_size=12, lr=3e-3, min_lr=3e-4, warmup_steps=5,
                        val_fraction=0.0, val_every=0, ckpt_every=0, log_every=5, seed=0)
    res = Trainer(SPEC, tiny_model(toy, train=train), eps, tmp_path, progress=False).run()
    mse = [h["train_mse"] for h in res.history if "train_mse" in h]
    assert len(mse) == 8 and np.mean(mse[-2:]) < 0.5 * mse[0], mse  # its own loss, learning
    policy = LocalPolicy.from_checkpoint(res.final, warmup=True)
    assert isinstance(policy.net, MeanChunkHead)
    assert policy.metadata["variant"] == toy and policy.metadata["rtc"]["modes"] == []
    ep = eps[0]
    obs = {"images": {"scene": ep.images["scene"][2]}, "state": ep.state[2],
           "prompt": ep.prompt}
    a = policy.infer(obs)["actions"]
    assert a.shape == (SPEC.T, SPEC.D) and np.isfinite(a).all()
    np.testing.assert_array_equal(policy.infer(obs)["actions"], a)  # no noise: deterministic
    target = ep.actions[2:2 + SPEC.T, :6]
    untrained = np.abs(target).mean()
    assert np.abs(a[:, :6] - target).mean() < untrained  # closer than predicting zero
    with pytest.raises(PrefixError, match=r"\['flow', 'reg', 'ch'\].*'mean_chunk'"):
        policy.infer(obs, ActionPrefix(a[:4], 2, "guided"))
    with torch.no_grad():
        ctx = policy.net.context(*policy._batcher([obs]))
        with pytest.raises(ValueError, match="does not support real-time chunking"):
            policy.net.sample_actions(ctx, None, prefix=object())


def test_the_node_checks_the_head_against_the_servers_own_rtc_list(toy):
    """policy_node knows no head names: it refuses rtc for a head the server's metadata does
    not list under ``rtc.heads``, and with no such list (an older server) sends no prefix."""
    import dataclasses

    from hermite_vla_ros.config import load_config
    from hermite_vla_ros.policy.prefix import make_planner

    cfg = load_config("franka_sim")
    cfg = dataclasses.replace(cfg, policy=dataclasses.replace(cfg.policy, rtc="guided"))
    served = {"variant": toy, "rtc": {"modes": [], "heads": list(registry.rtc_head_names())}}
    with pytest.raises(PrefixError, match=r"\['flow', 'reg', 'ch'\]; the policy's head "
                                          r"'mean_chunk'"):
        make_planner(cfg, served)
    planner, note = make_planner(cfg, {"variant": toy})
    assert planner is None and "does not advertise real-time chunking" in note
    ok = {"variant": "ch", "rtc": {"modes": ["guided", "hard"], "heads": ["ch"]}}
    assert make_planner(cfg, ok)[0] is not None
