"""``replay --sweep`` and ``bench-executor --seams --sweep``: every strategy over blend_steps,
windowed seam vs deviation from the un-blended path, as JSON rows, a table and a PNG; and the
windowed metrics in ``analyze`` / ``compare`` / ``replay`` output."""
from __future__ import annotations

import json

import pytest

from hermite_vla_ros.analysis.sim_record import record_bag
from hermite_vla_ros.cli.main import main


@pytest.fixture(scope="module")
def none_bag(tmp_path_factory):
    return record_bag(tmp_path_factory.mktemp("sweep") / "none", "none", T=30, W=12,
                      duration_s=8.0, n_episodes=1, seed=4)


def test_replay_sweep_rows_and_plot(none_bag, tmp_path, capsys):
    png = tmp_path / "sweep.png"
    assert main(["replay", str(none_bag), "--sweep", "--strategies", "none", "ruckig",
                 "ensemble", "--steps", "2", "6", "--plot", str(png), "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["sweep"]
    assert [(r["blend"], r["blend_steps"]) for r in rows] == [
        ("none", None), ("ruckig", 2), ("ruckig", 6), ("ensemble", None)]
    by = {(r["blend"], r["blend_steps"]): r for r in rows}
    assert by[("none", None)]["deviation_rms_mm"] == pytest.approx(0.0, abs=1e-6)
    assert by[("none", None)]["windowed_vs_none"] == pytest.approx(1.0)
    short, long_ = by[("ruckig", 2)], by[("ruckig", 6)]
    assert short["k"] == 2 and long_["k"] == 6
    # the trade-off: a longer blend deviates more and steps less within its window
    assert long_["deviation_rms_mm"] > short["deviation_rms_mm"] > 0
    assert long_["windowed_vs_none"] < 1.0 and long_["rho"] < by[("none", None)]["rho"]
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    assert main(["replay", str(none_bag)]) == 2
    assert "--blend STRATEGY" in capsys.readouterr().out


def test_bench_executor_sweep(capsys):
    assert main(["bench-executor", "--seams", "--sweep", "--strategies", "none", "hermite",
                 "--steps", "2", "5", "--seconds", "4", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)["sweep"]
    assert [(r["blend"], r["blend_steps"]) for r in rows] == [
        ("none", None), ("hermite", 2), ("hermite", 5)]
    assert all(r["windowed_rho"] > 0 for r in rows)
    assert rows[2]["deviation_rms_mm"] > rows[1]["deviation_rms_mm"]
    assert main(["bench-executor", "--sweep", "--seconds", "1"]) == 2
    assert "--sweep needs --seams" in capsys.readouterr().out


def test_windowed_metrics_in_the_reports(none_bag, capsys):
    assert main(["analyze", str(none_bag), "--window", "4"]) == 0
    out = capsys.readouterr().out
    assert "windowed seams" in out and "k = 4 ticks" in out
    assert main(["compare", str(none_bag), str(none_bag), "--json"]) == 0
    rows = {r["key"]: r for r in json.loads(capsys.readouterr().out)["rows"]}
    assert rows["window.windowed_rho"]["ratios"][1] == pytest.approx(1.0)
    assert rows["window.k"]["values"] == [6, 6]  # the executor default, one tick per step
    assert main(["replay", str(none_bag), "--blend", "ruckig", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["window"]["windowed_rho"] < rep["recorded"]["window"]["windowed_rho"]
    assert rep["window"]["window_jerk_rms_si"] < rep["recorded"]["window"]["window_jerk_rms_si"]
