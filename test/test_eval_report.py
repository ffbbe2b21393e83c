"""hermite-vla eval, report side: Wilson interval against reference values, cumulative stage
rates, the per-checkpoint summary, seed parsing, eval.json / eval.md, and the CLI (--json
prints one JSON object on stdout; refused options exit 2 naming what was wrong)."""
from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hermite_vla_ros.evaluation.report import SCHEMA_VERSION, build_report, markdown, write_report
from hermite_vla_ros.evaluation.seeds import EVAL_SEED_START, default_seeds, parse_seeds
from hermite_vla_ros.evaluation.summary import EpisodeResult, stage_rates, summarize
from hermite_vla_ros.evaluation.wilson import wilson_interval

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize("k, n, low, high", [
    # Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (Wilson score), 4 decimals
    (81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
    # the usual textbook cases: 0/10, 10/10, 9/10
    (0, 10, 0.0, 0.2775), (10, 10, 0.7225, 1.0), (9, 10, 0.5958, 0.9821),
])
def test_wilson_against_reference(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=5e-5) and hi == pytest.approx(high, abs=5e-5)
    if k in (0, n):  # exact at the ends, never outside [0, 1]
        assert (lo == 0.0) if k == 0 else (hi == 1.0)


@pytest.mark.parametrize("k, n, what", [(0, 0, "n >= 1"), (11, 10, "successes"), (-1, 5, "successes")])
def test_wilson_refuses_bad_counts(k, n, what):
    with pytest.raises(ValueError, match=what):
        wilson_interval(k, n)


def _ep(seed, stages, success=False, jerk=None, **kw):
    return EpisodeResult(seed=seed, success=success, stages=stages, n_stages=3,
                         length_s=10.0 + stages, chunks=5, jerk_rms_cmd=jerk,
                         jerk_rms_meas=None if jerk is None else jerk / 2, **kw)


def test_stage_rates_are_cumulative():
    res = [_ep(1, 0), _ep(2, 1), _ep(3, 2), _ep(4, 3, True), _ep(5, 3, True)]
    rates = stage_rates(res)
    # a stage-2 failure counts for S1 and S2, a success for all three
    assert rates == {"S1": 0.8, "S2": 0.6, "SR": 0.4}
    assert rates["S1"] >= rates["S2"] >= rates["SR"]
    with pytest.raises(ValueError, match="at least one"):
        stage_rates([])


def test_summary_success_interval_and_jerk_by_outcome():
    res = [_ep(1, 3, True, 10.0), _ep(2, 3, True, 20.0), _ep(3, 1, False, 100.0),
           _ep(4, 0, False, None)]
    s = summarize(res)
    assert (s["successes"], s["episodes"], s["success_rate"]) == (2, 4, 0.5)
    assert s["success_ci95"] == list(wilson_interval(2, 4))
    assert s["jerk_by_outcome"]["success"]["cmd"]["median"] == 15.0
    assert s["jerk_by_outcome"]["success"]["meas"]["median"] == 7.5
    assert s["jerk_by_outcome"]["failure"]["cmd"] == {"median": 100.0, "q25": 100.0,
                                                      "q75": 100.0, "mean": 100.0, "n": 1}
    assert s["metrics"]["jerk_rms_cmd"]["n"] == 3  # the unmeasurable episode is left out
    assert s["length_s"]["median"] == 12.0


def test_seeds_parse_and_default():
    assert parse_seeds("10000-10002,7") == [10000, 10001, 10002, 7]
    assert default_seeds(3) == [EVAL_SEED_START, EVAL_SEED_START + 1, EVAL_SEED_START + 2]
    for bad in ("5-3", "x", "1,,2", "-4"):
        with pytest.raises(ValueError, match="is not a seed"):
            parse_seeds(bad)
    with pytest.raises(ValueError, match=r"more than once: \[2\]"):
        parse_seeds("1-3,2")


def test_report_files(tmp_path):
    a = [_ep(10000, 3, True, 12.0, rho=1.1, sparc=-3.0), _ep(10001, 1, False, 40.0)]
    b = [_ep(10000, 0, False, None), _ep(10001, 0, False, None)]  # nothing measurable
    meta = {"protocol": "sync", "config": "config/franka_sim.yaml", "seeds": [10000, 10001],
            "duration_s": 30.0, "blend": "none", "commit": "abc"}
    report = build_report(meta, [("ckpt_a", a), ("ckpt_b", b)])
    js, md = write_report(report, tmp_path / "out")
    data = json.loads(js.read_text(), parse_constant=lambda c: pytest.fail(f"non-JSON {c}"))
    assert data["schema_version"] == SCHEMA_VERSION and data["protocol"] == "sync"
    assert [c["checkpoint"] for c in data["checkpoints"]] == ["ckpt_a", "ckpt_b"]
    ca, cb = data["checkpoints"]
    assert set(ca["summary"]) == {"episodes", "successes", "success_rate", "success_ci95",
                                  "stage_rates", "per_task", "length_s", "metrics",
                                  "jerk_by_outcome"}
    assert ca["summary"]["per_task"] == {}  # the episodes name no task
    assert set(ca["summary"]["metrics"]) == {"jerk_rms_cmd", "jerk_rms_meas", "sparc", "rho"}
    assert [e["seed"] for e in ca["episodes"]] == [10000, 10001]
    assert cb["summary"]["metrics"]["jerk_rms_cmd"]["median"] is None  # NaN -> null
    text = md.read_text()
    assert text == markdown(data)
    rows = [line for line in text.splitlines() if line.startswith("| `")]
    assert len(rows) == 2 and rows[0].startswith("| `ckpt_a` | 2 | 1/2 = 50 % [")
    assert all(r.count("|") == 13 for r in rows)  # 12 columns
    assert "| 10001 | n/a | failure | 1/3 |" in text and "n/a" in text


def test_success_rate_and_wilson_interval_per_task(tmp_path):
    tasks = ["open_pot", "block_on_lid", "block_in_pot"]
    wins = {"open_pot": 3, "block_on_lid": 1, "block_in_pot": 0}  # of 4 each
    res = []
    for i in range(12):
        t = tasks[(i + 1) % 3]  # the first episode's task is not the first task
        ok = sum(r.task == t for r in res) < wins[t]
        res.append(_ep(10000 + i, 2 if ok else 1, ok, task=t))
    s = summarize(res)
    assert list(s["per_task"]) == tasks  # in the stand-in's order
    for t, k in wins.items():
        v = s["per_task"][t]
        assert (v["successes"], v["episodes"], v["success_rate"]) == (k, 4, k / 4)
        assert v["success_ci95"] == list(wilson_interval(k, 4))
        assert v["stage_rates"]["S1"] == 1.0
    assert (s["successes"], s["episodes"]) == (4, 12)
    assert s["success_ci95"] == list(wilson_interval(4, 12))
    meta = {"protocol": "sync", "config": "c.yaml", "seeds": [r.seed for r in res],
            "duration_s": 30.0, "blend": "none"}
    text = markdown(json.loads(json.dumps(build_report(meta, [("ck", res)]))))
    lo, hi = wilson_interval(3, 4)
    assert (f'| `ck` | open_pot | "open the pot" | 4 | 3/4 = 75 % [{100 * lo:.0f} %, '
            f'{100 * hi:.0f} %] |') in text
    assert '| `ck` | block_in_pot | "open the pot, put the block in, close the pot" | 4 | 0/4 = 0 %' in text
    assert "| 10000 | block_on_lid | success |" in text


def _cli(*args, timeout=300):
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    return subprocess.run([sys.executable, "-m", "hermite_vla_ros.cli.main", "eval", *args],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)


def test_cli_json_stdout_is_one_json_object(tmp_path):
    p = _cli("--checkpoint", "expert", "--episodes", "1", "--duration", "2", "--json",
             "--out", str(tmp_path / "ev"))
    assert p.returncode == 0, p.stderr
    assert len(p.stdout.strip().splitlines()) == 1, p.stdout
    data = json.loads(p.stdout)
    assert data["seeds"] == [EVAL_SEED_START] and data["blend"] == "none"
    assert data["checkpoints"][0]["summary"]["episodes"] == 1
    assert data == json.loads((tmp_path / "ev" / "eval.json").read_text())
    assert (tmp_path / "ev" / "eval.md").exists()
    # the same --out again: refused at once, before any episode (the first report is kept)
    again = _cli("--checkpoint", "expert", "--episodes", "1", "--duration", "2",
                 "--out", str(tmp_path / "ev"), timeout=60)
    assert again.returncode == 2 and "already holds this evaluation's output" in again.stderr
    assert data == json.loads((tmp_path / "ev" / "eval.json").read_text())


@pytest.mark.parametrize("args, message", [
    (["--protocol", "sync", "--blend", "ruckig"], "--blend 'ruckig' is refused"),
    (["--protocol", "stack", "--checkpoint", "expert"], "only under --protocol sync"),
    (["--protocol", "stack", "--blend", "smooth"], "must be one of"),
    (["--seeds", "3-1"], "inclusive range"),
    (["--seeds", "1-3", "--episodes", "5"], "gives 3"),
])
def test_cli_refuses_bad_options(args, message, tmp_path):
    p = _cli(*args, "--out", str(tmp_path / "ev"), timeout=60)
    assert p.returncode == 2, (p.stdout, p.stderr)
    assert message in p.stderr and p.stderr.startswith("hermite-vla eval: error:")
    assert not (tmp_path / "ev").exists()
