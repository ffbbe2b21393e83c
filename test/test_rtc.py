"""Real-time chunking in the flow sampler (policy_server/models/rtc.py via LocalPolicy) on tiny
trained checkpoints: hard inpainting reproduces the frozen steps exactly, guided inpainting
pulls the overlap towards the prefix, a batch mixing prefixed and plain requests leaves the
plain ones as they were, dh refuses; the prefix contract and the node's prefix planner."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from hermite_vla_ros.config_schema import ConfigError, build
from hermite_vla_ros.executor.latency import LatencyEstimator
from hermite_vla_ros.policy.config import PolicyNodeConfig
from hermite_vla_ros.policy.prefix import PrefixPlanner
from policy_server.local_policy import LocalPolicy
from policy_server.models.config import LEGACY_MODEL_VALUES
from policy_server.training.trainer import Trainer
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401
from vla_contracts.action_prefix import (PREFIX_KEY, ActionPrefix, PrefixError, soft_weights)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Tiny flow and ch checkpoints trained 60 steps on two synthetic episodes, with the plain
    encoder (average pooling, no instruction FiLM, no image shift): what is tested is the
    sampler's guidance, and 60 steps do not fit the fuller encoder as closely."""
    eps = synthetic_episodes(2, steps=12)
    out = {}
    for variant in ("flow", "ch"):
        cfg = tiny_model(variant, **LEGACY_MODEL_VALUES)
        cfg = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, random_shift_px=0))
        res = Trainer(SPEC, cfg, eps, tmp_path_factory.mktemp(variant), progress=False).run()
        out[variant] = LocalPolicy.from_checkpoint(res.final, warmup=False, seed=0)
    return out, eps


def _obs(ep, i):
    return {"images": {"scene": ep.images["scene"][i]}, "state": ep.state[i], "prompt": ep.prompt}


def _prefix_from_other_episode(policy, eps, i):
    """A plausible prefix that the observation does not imply: the chunk of the other
    episode's observation, its first 8 of 10 rows."""
    policy.reset()
    return policy.infer(_obs(eps[1], i))["actions"][:8]


@pytest.mark.parametrize("variant", ["flow", "ch"])
def test_hard_inpainting_equals_the_prefix_on_the_frozen_steps(trained, variant):
    policies, eps = trained
    pol = policies[variant]
    y = _prefix_from_other_episode(pol, eps, 2)
    pol.reset()
    out = pol.infer(_obs(eps[0], 2), ActionPrefix(y, 3, "hard"))
    a = out["actions"]
    np.testing.assert_array_equal(a[:3], y[:3])
    assert out["rtc"] == {"mode": "hard", "frozen_steps": 3, "length": 8}
    assert not np.allclose(a[3:8], y[3:8], atol=1e-6)  # only the frozen rows are copied
    # the same through the observation key (the wire form), as a server passes it
    pol.reset()
    b = pol.infer(dict(_obs(eps[0], 2), **{PREFIX_KEY: ActionPrefix(y, 3, "hard").to_wire()}))
    np.testing.assert_array_equal(b["actions"], a)


@pytest.mark.parametrize("variant", ["flow", "ch"])
def test_guided_inpainting_pulls_the_overlap_towards_the_prefix(trained, variant):
    policies, eps = trained
    pol = policies[variant]
    d_off, d_guided = [], []
    for i in (0, 2, 4):
        y = _prefix_from_other_episode(pol, eps, i)
        w = soft_weights(8, 3, 10)[:8, None]
        pol.reset()
        off = pol.infer(_obs(eps[0], i))["actions"][:8]
        pol.reset()
        guided = pol.infer(_obs(eps[0], i), ActionPrefix(y, 3, "guided"))["actions"][:8]
        scale = pol.stats.action.hi - pol.stats.action.lo  # compare in normalised units
        d_off.append(np.sqrt((w * ((off - y) / scale) ** 2).sum()))
        d_guided.append(np.sqrt((w * ((guided - y) / scale) ** 2).sum()))
    assert np.mean(d_off) > 1e-3, d_off  # the prefix really disagrees with the plain chunk
    assert np.mean(d_guided) < 0.7 * np.mean(d_off), (d_guided, d_off)


def test_a_batch_mixing_prefixed_and_plain_requests_keeps_the_plain_sample(trained):
    policies, eps = trained
    pol = policies["ch"]
    y = _prefix_from_other_episode(pol, eps, 1)
    plain = _obs(eps[0], 1)
    pol.reset()
    ref = pol.infer_batch([plain, plain])
    pol.reset()
    mixed = pol.infer_batch([plain, dict(plain, **{PREFIX_KEY: ActionPrefix(y, 2, "guided")})])
    np.testing.assert_allclose(mixed[0]["actions"], ref[0]["actions"], atol=1e-5)
    assert "rtc" not in mixed[0] and mixed[1]["rtc"]["mode"] == "guided"
    assert not np.allclose(mixed[1]["actions"], ref[1]["actions"], atol=1e-5)


def test_dh_refuses_a_prefix_naming_the_heads_that_support_it(tmp_path):
    from policy_server.checkpoint import create_untrained_checkpoint

    path = create_untrained_checkpoint(tmp_path / "dh", SPEC, tiny_model("dh"), seed=0)
    pol = LocalPolicy.from_checkpoint(path, warmup=False)
    assert pol.metadata["rtc"]["modes"] == []
    obs = _obs(synthetic_episodes(1)[0], 0)
    with pytest.raises(PrefixError, match=r"flow-based head \['flow', 'reg', 'ch'\].*'dh'"):
        pol.infer(obs, ActionPrefix(np.zeros((4, 7), np.float32), 2, "hard"))
    assert pol.infer(obs)["actions"].shape == (10, 7)  # without a prefix it still serves


def test_the_network_not_its_head_name_decides_whether_a_prefix_is_taken(tmp_path):
    from policy_server.checkpoint import create_untrained_checkpoint, load_checkpoint

    path = create_untrained_checkpoint(tmp_path / "flow", SPEC, tiny_model("flow"), seed=0)
    ck = load_checkpoint(path, "cpu")
    ck.net.supports_rtc = False  # a network built under the name of a flow head, without RTC
    pol = LocalPolicy(ck.net, ck.spec, ck.model, ck.stats)
    assert pol.metadata["rtc"]["modes"] == []
    obs = _obs(synthetic_episodes(1)[0], 0)
    with pytest.raises(PrefixError, match=r"flow-based head \['reg', 'ch'\].*'flow'"):
        pol.infer(obs, ActionPrefix(np.zeros((4, 7), np.float32), 2, "hard"))


def test_a_prefix_of_the_wrong_width_or_length_is_refused(trained):
    policies, eps = trained
    pol = policies["flow"]
    with pytest.raises(PrefixError, match=r"P <= T = 10, D = 7"):
        pol.infer(_obs(eps[0], 0), ActionPrefix(np.zeros((4, 6), np.float32), 2))
    with pytest.raises(PrefixError, match=r"P <= T = 10"):
        pol.infer(_obs(eps[0], 0), ActionPrefix(np.zeros((11, 7), np.float32), 2))


def test_prefix_contract_errors_name_what_is_allowed():
    y = np.zeros((5, 7), np.float32)
    with pytest.raises(PrefixError, match=r"frozen_steps = 6: must be in \[0, P = 5\]"):
        ActionPrefix(y, 6)
    with pytest.raises(PrefixError, match=r"mode = 'soft': must be one of \['guided', 'hard'\]"):
        ActionPrefix(y, 2, "soft")
    with pytest.raises(PrefixError, match="max_guidance"):
        ActionPrefix(y, 2, "guided", 0.0)
    with pytest.raises(PrefixError, match="finite"):
        ActionPrefix(np.full((5, 7), np.nan, np.float32), 2)
    with pytest.raises(PrefixError, match=r"unknown keys \['extra'\]"):
        ActionPrefix.from_wire({"actions": y, "frozen_steps": 1, "extra": 1})
    w = soft_weights(8, 3, 10)
    assert list(w[:3]) == [1, 1, 1] and list(w[8:]) == [0, 0]
    assert np.all(np.diff(w[3:8]) < 0) and 0 < w[7] < w[3] < 1


def test_config_rtc_errors_list_the_valid_values():
    assert build(PolicyNodeConfig, {}, "policy").rtc == "off"
    assert build(PolicyNodeConfig, {"rtc": False}, "policy").rtc == "off"  # YAML bare `off`
    assert build(PolicyNodeConfig, {"rtc": "guided"}, "policy").rtc == "guided"
    for bad in ("soft", True, 3):
        with pytest.raises(ConfigError, match=r"policy.rtc = .*: must be one of "
                                              r"\['off', 'guided', 'hard'\]"):
            build(PolicyNodeConfig, {"rtc": bad}, "policy")
    with pytest.raises(ConfigError, match="rtc_max_guidance must be a finite number > 0"):
        build(PolicyNodeConfig, {"rtc": "guided", "rtc_max_guidance": -1.0}, "policy")


def test_planner_aligns_the_last_chunk_and_freezes_the_latency_steps():
    spec = SPEC  # T = 10, dt = 0.1 s
    planner = PrefixPlanner(spec, "guided", 5.0, 0.02, LatencyEstimator(0.1, 10, 0.5, 0))
    assert planner.plan(1.0, 1.0) is None  # nothing published yet
    chunk = np.arange(70, dtype=np.float32).reshape(10, 7)
    planner.published(chunk, obs_stamp=1.0, request_stamp=0.95, now=1.2)  # latency 0.25 s
    p = planner.plan(obs_stamp=1.3, request_stamp=1.32)
    np.testing.assert_array_equal(p.actions, chunk[3:])  # k = 3 steps later
    assert p.length == 7 and p.mode == "guided" and p.max_guidance == 5.0
    assert p.frozen_steps == math.ceil((1.32 + 0.25 + 0.02 - 1.3) / 0.1)  # 3
    assert planner.plan(obs_stamp=2.0, request_stamp=2.0) is None  # past the last chunk
    planner.clear()
    assert planner.plan(1.3, 1.32) is None
