"""``hermite-vla train`` end to end on recorded data, and ``hermite-vla bench-policy``."""
from __future__ import annotations

import json
import re

import numpy as np
import pytest

from hermite_vla_ros.cli.main import main
from policy_server.data.episodes import save_episode
from policy_server.local_policy import LocalPolicy
from test_dataset_bags import write_stack_bag
from test_models_fixtures import one_torch_thread, synthetic_episodes  # noqa: F401
from tiny_model import tiny_params_yaml


def _config(tmp_path, cams="scene"):
    p = tmp_path / "tiny.yaml"
    p.write_text(tiny_params_yaml("flow", 10.0, cameras=tuple(c.strip() for c in cams.split(",")),
                                  steps=6, every=3, warmup=2, driver_hz=10.0))
    return p


def test_train_on_episode_dir_then_resume_and_load(tmp_path, capsys):
    for ep in synthetic_episodes(3, steps=12):
        save_episode(tmp_path / "demos", ep)
    cfg = _config(tmp_path)
    rc = main(["train", "--config", str(cfg), "--data", str(tmp_path / "demos"),
               "--variant", "reg", "--out", str(tmp_path / "run"), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "3 episodes, 36 steps; variant=reg" in out
    assert "frames: 36 scene frames of 16x16" in out  # moved into the run's frame store
    cost = re.search(r"training cost: ([\d.]+) ms per step \(([\d.]+) ms CPU; median, batch "
                     r"(\d+), last 6 steps\), peak RSS (\d+) MiB", out)
    assert cost, out
    assert float(cost[1]) > 0 and float(cost[2]) > 0 and 50 < int(cost[4]) < 6000
    assert "val flow=" in out and "hermite=" in out  # flow and Hermite terms separately
    final = tmp_path / "run" / "final"
    assert (tmp_path / "run" / "checkpoints" / "step_000003").is_dir()
    p = LocalPolicy.from_checkpoint(final)
    assert p.metadata["variant"] == "reg"
    assert p.infer(p.dummy_observation())["actions"].shape == (10, 7)
    hist = [json.loads(line) for line in (tmp_path / "run" / "history.jsonl").open()]
    assert {"train_flow", "train_hermite", "step_ms", "peak_rss_mb"} <= set(hist[0])
    rc = main(["train", "--config", str(cfg), "--data", str(tmp_path / "demos"), "--variant",
               "reg", "--out", str(tmp_path / "more"), "--steps", "8", "--no-progress",
               "--resume", str(tmp_path / "run" / "checkpoints" / "step_000006")])
    assert rc == 0 and LocalPolicy.from_checkpoint(tmp_path / "more" / "final")
    assert "val" in capsys.readouterr().out
    rc = main(["train", "--config", str(cfg), "--data", str(tmp_path / "demos"), "--variant",
               "dh", "--out", str(tmp_path / "bad"), "--no-progress",
               "--resume", str(tmp_path / "run" / "checkpoints" / "step_000006")])
    assert rc == 2 and "differs" in capsys.readouterr().out


def test_train_on_a_recorded_bag(tmp_path, capsys):
    bag = write_stack_bag(tmp_path / "bag")
    rc = main(["train", "--config", str(_config(tmp_path)), "--data", str(bag),
               "--variant", "dh", "--out", str(tmp_path / "run"), "--no-progress"])
    out = capsys.readouterr().out
    assert rc == 0, out
    assert "2 episodes, 37 steps; variant=dh" in out
    p = LocalPolicy.from_checkpoint(tmp_path / "run" / "final")
    obs = p.dummy_observation()
    assert np.isfinite(p.infer(obs)["actions"]).all()


def test_train_reports_bad_data_clearly(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    rc = main(["train", "--config", str(_config(tmp_path)), "--data", str(tmp_path / "empty"),
               "--out", str(tmp_path / "run")])
    assert rc == 2 and "not an episode directory" in capsys.readouterr().out
    for ep in synthetic_episodes(1, steps=5):
        save_episode(tmp_path / "demos", ep)
    rc = main(["train", "--config", str(_config(tmp_path, "scene, wrist")), "--data",
               str(tmp_path / "demos"), "--out", str(tmp_path / "run")])
    assert rc == 2 and "lacks cameras ['wrist']" in capsys.readouterr().out


def test_bench_policy_prints_per_variant_latency(tmp_path, capsys):
    rc = main(["bench-policy", "--config", str(_config(tmp_path)), "--iters", "3",
               "--warmup", "1", "--device", "cpu", "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    rows = report["devices"]["cpu"]
    assert list(rows) == ["flow", "reg", "ch", "dh"]
    assert rows["flow"]["p50_vs_flow"] == 1.0
    assert rows["reg"]["params"] == rows["flow"]["params"]
    for r in rows.values():
        assert 0 < r["p50_ms"] <= r["p99_ms"]
    rc = main(["bench-policy", "--config", str(_config(tmp_path)), "--iters", "2",
               "--warmup", "0", "--device", "cpu", "--variants", "dh,flow"])
    text = capsys.readouterr().out
    assert rc == 0 and "p50 ms" in text and "dh" in text


@pytest.mark.parametrize("bad", ["tpu"])
def test_bench_policy_rejects_bad_device(tmp_path, capsys, bad):
    rc = main(["bench-policy", "--config", str(_config(tmp_path)), "--device", bad])
    assert rc == 2 and "use one of" in capsys.readouterr().out
