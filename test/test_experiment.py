"""``hermite-vla experiment``: the reg lambda = 0 paired control (bit-identical to flow), the
Mann-Whitney table on synthetic numbers, a tiny end-to-end run (real demos, training, sync
evaluation, results.md) that resumes by skipping finished stages, and the train overrides it
relies on (--K, --ch-supervision, --no-ch-residual)."""
from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from scipy import stats as sps

from hermite_vla_ros.cli.main import main
from hermite_vla_ros.evaluation.summary import EpisodeResult
from hermite_vla_ros.experiment.plan import ExperimentSpec
from hermite_vla_ros.experiment.stats import variant_table
from policy_server.checkpoint import load_checkpoint
from policy_server.models.config import TrainConfig
from policy_server.training.trainer import Trainer
from test_models_fixtures import SPEC, one_torch_thread, synthetic_episodes, tiny_model  # noqa: F401


def _train(tmp_path, variant: str, **kw) -> dict[str, torch.Tensor]:
    cfg = tiny_model(variant, train=TrainConfig(steps=20, batch_size=8, lr=2e-3, min_lr=1e-4,
                                                warmup_steps=5, val_fraction=0.0, val_every=0,
                                                ckpt_every=0, log_every=5), **kw)
    Trainer(SPEC, cfg, synthetic_episodes(n=3, steps=14), tmp_path / variant / str(kw),
            progress=False, log=lambda _: None).run()
    ck = load_checkpoint(tmp_path / variant / str(kw) / "final")
    return {k: v.detach().clone() for k, v in ck.net.state_dict().items()}


def test_reg_with_lambda_zero_trains_bit_identical_to_flow(tmp_path):
    flow = _train(tmp_path, "flow")
    reg0 = _train(tmp_path, "reg", lambda_hermite=0.0)
    reg10 = _train(tmp_path, "reg", lambda_hermite=10.0)
    assert flow.keys() == reg0.keys()
    differing = [k for k in flow if not torch.equal(flow[k], reg0[k])]
    assert not differing, f"reg lambda=0 differs from flow in {differing}"
    # the control can fail: with its auxiliary loss on, reg's network moves elsewhere
    assert any(not torch.equal(flow[k], reg10[k]) for k in flow)


def _train_state_mode(demos, out, variant: str, lam: float) -> dict[str, torch.Tensor]:
    import dataclasses

    from hermite_vla_ros.config import load_config
    from policy_server.data.episodes import load_episodes

    cfg = load_config("config/franka_sim.yaml")
    train = dataclasses.replace(cfg.model.train, steps=3, batch_size=8, lr=1e-3, min_lr=1e-4,
                                warmup_steps=1, val_every=0, ckpt_every=0)
    model = dataclasses.replace(cfg.model, variant=variant, lambda_hermite=lam,
                                observation="state", d_model=64, expert_layers=2, train=train)
    t = Trainer(cfg.chunk, model, load_episodes(demos), out, progress=False,
                log=lambda _: None)
    t.run()
    return {k: v.detach().clone() for k, v in t.model.net.state_dict().items()}


def test_reg_with_lambda_zero_is_flow_bit_for_bit_with_the_gradient_clip(tiny_run, tmp_path):
    """The experiment's configuration (state observation, grad-norm clip on): a Reg auxiliary
    head that received zero gradients changed the clip's total norm in its last bits."""
    demos = tiny_run[0] / "run" / "demos"
    flow = _train_state_mode(demos, tmp_path / "flow", "flow", 0.0)
    reg0 = _train_state_mode(demos, tmp_path / "reg0", "reg", 0.0)
    differing = [k for k in flow if not torch.equal(flow[k], reg0[k])]
    assert not differing, f"reg lambda=0 differs from flow in {differing[:5]}"


def _episodes(jerks, rhos, successes, seed0=10000) -> list[EpisodeResult]:
    return [EpisodeResult(seed=seed0 + i, success=s, stages=3 if s else 1, n_stages=3,
                          length_s=20.0, chunks=30, jerk_rms_cmd=j, rho=r,
                          extra={"infer_ms_median": 2.0})
            for i, (j, r, s) in enumerate(zip(jerks, rhos, successes))]


def test_variant_table_tests_each_variant_against_flow_with_mann_whitney():
    rng = np.random.default_rng(0)
    flow_j, ch_j = rng.normal(50, 5, (2, 8)), rng.normal(30, 5, (2, 8))
    flow_r, ch_r = rng.normal(4, 0.5, (2, 8)), rng.normal(4, 0.5, (2, 8))
    table = variant_table({
        "flow": {0: _episodes(flow_j[0], flow_r[0], [True] * 8),
                 1: _episodes(flow_j[1], flow_r[1], [True] * 4 + [False] * 4)},
        "ch": {0: _episodes(ch_j[0], ch_r[0], [True] * 8),
               1: _episodes(ch_j[1], ch_r[1], [False] * 8)},
    })
    assert [r["variant"] for r in table] == ["flow", "ch"]
    assert "tests" not in table[0]
    assert table[0]["per_seed_success"] == {"0": 1.0, "1": 0.5}
    assert table[1]["summary"]["successes"] == 8 and table[1]["summary"]["episodes"] == 16
    want = sps.mannwhitneyu(ch_j.ravel(), flow_j.ravel(), alternative="two-sided")
    jt = table[1]["tests"]["jerk_rms_cmd"]
    assert jt["u"] == pytest.approx(want.statistic) and jt["p"] == pytest.approx(want.pvalue)
    assert jt["lower"] is True and jt["p"] < 1e-4 and jt["n_a"] == jt["n_b"] == 16
    want_r = sps.mannwhitneyu(ch_r.ravel(), flow_r.ravel(), alternative="two-sided")
    assert table[1]["tests"]["rho"]["p"] == pytest.approx(want_r.pvalue)


def test_variant_table_needs_the_reference():
    with pytest.raises(ValueError, match="reference variant 'flow' is missing"):
        variant_table({"ch": {0: _episodes([1.0], [1.0], [True])}})


def test_spec_refuses_a_design_without_flow_first():
    with pytest.raises(ValueError, match="start with 'flow'"):
        ExperimentSpec(variants=("ch", "flow"))
    assert main(["experiment", "--variants", "reg,ch", "--dry-run"]) == 2


TINY = ["--config", "config/franka_sim.yaml", "--demos", "2", "--demo-seed", "1000",
        "--no-human", "--variants", "flow,ch", "--seeds", "0", "--steps", "3",
        "--batch-size", "4", "--d-model", "16", "--expert-layers", "1", "--lambdas", "0",
        "--ks", "none", "--eval-seeds", "10000", "--duration", "2", "--stack-episodes", "0",
        "--parallel", "2", "--no-progress"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("experiment")
    argv = ["experiment", *TINY, "--out", str(root / "run"), "--results", str(root / "results")]
    assert main(argv) == 0
    return root, argv


def test_tiny_experiment_writes_the_table_sweeps_and_control(tiny_run):
    root, _ = tiny_run
    md = (root / "results.md").read_text()
    res = json.loads((root / "results.json").read_text())
    assert "## Four variants, `sync` protocol" in md and "| flow | 0 | 1 |" in md
    assert "| ch | 0 | 1 |" in md and "MW p jerk vs flow" in md
    assert [r["variant"] for r in res["protocols"]["sync"]["table"]] == ["flow", "ch"]
    assert set(res["protocols"]["sync"]["table"][1]["tests"]) == {"jerk_rms_cmd", "rho"}
    assert [r["lambda"] for r in res["sweeps"]["lambda"]] == [0.0]
    assert res["sweeps"]["K"] == [] and "K sweep: not run" in md
    ctl = res["lambda0_control"]
    assert ctl["weights"]["identical"] and ctl["episodes_identical"], ctl
    assert "bit-identical" in md and "**Reduced design**" in md
    assert res["command"].startswith("hermite-vla experiment --config config/franka_sim.yaml")
    assert len(res["stages"]) == 1 + 3 + 3  # demos, flow / ch / reg lambda=0 train, evals
    assert res["run"]["commit"] and res["run"]["wall_s"] > 0


def test_tiny_experiment_resumes_by_skipping_finished_stages(tiny_run):
    root, argv = tiny_run
    log = root / "run" / "logs" / "train_flow_s0.log"
    before = log.stat().st_mtime_ns
    assert main(argv) == 0
    res = json.loads((root / "results.json").read_text())
    assert all(s["skipped"] for s in res["stages"])
    assert log.stat().st_mtime_ns == before


def test_train_overrides_k_and_ch_supervision(tiny_run, tmp_path):
    root, _ = tiny_run
    out = tmp_path / "ch"
    rc = main(["train", "--config", "franka_sim", "--data", str(root / "run" / "demos"),
               "--variant", "ch", "--observation", "state", "--d-model", "16",
               "--expert-layers", "1", "--steps", "2", "--batch-size", "4", "--K", "3",
               "--ch-supervision", "theta_fd", "--no-ch-residual", "--val-every", "0",
               "--no-progress", "--out", str(out)])
    assert rc == 0
    ck = load_checkpoint(out / "final")
    assert ck.spec.K == 3 and ck.model.ch_supervision == "theta_fd"
    assert ck.model.ch_residual is False
    ck_ch = load_checkpoint(root / "run" / "train" / "ch_s0" / "final")
    assert ck_ch.spec.K == 2 and ck_ch.model.ch_residual is True  # the config's defaults
