"""analyze / compare / replay / view on the shipped sample bags (bags/sample_*).

The bags are real stand-in runs recorded by scripts/record_sample_bags.sh (the full stack);
the tests skip, saying so, only while they have not been recorded.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from hermite_vla_ros.cli.main import main as cli

BAGS = Path(__file__).resolve().parent.parent / "bags"
NONE, RUCKIG = BAGS / "sample_none", BAGS / "sample_ruckig"
pytestmark = pytest.mark.skipif(
    not (NONE / "metadata.yaml").exists() or not (RUCKIG / "metadata.yaml").exists(),
    reason="bags/sample_none and bags/sample_ruckig are not recorded yet "
           "(bash scripts/record_sample_bags.sh)")


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out)


def test_shipped_bags_are_small_and_analysable(capsys):
    for bag in (NONE, RUCKIG):
        size = sum(f.stat().st_size for f in bag.rglob("*") if f.is_file())
        assert size < 8e6, f"{bag} is {size / 1e6:.1f} MB"
        assert cli(["analyze", str(bag), "--json"]) == 0
        m = _json(capsys)
        assert m["n_seams"] > 5 and m["n_steps"] > 100 and m["rho"] is not None
        assert m["measured"] is not None and m["n_episodes"] >= 1
        assert not m["truncated"]
    assert cli(["analyze", str(NONE), "--json"]) == 0
    assert _json(capsys)["strategy"] == "none"


def test_compare_shipped_bags(capsys):
    assert cli(["compare", str(NONE), str(RUCKIG), "--json"]) == 0
    r = _json(capsys)
    assert [b["strategy"] for b in r["bags"]] == ["none", "ruckig"]
    assert r["tests"][0]["seam_steps"]["n_a"] > 5


def test_replay_shipped_none_bag(capsys, tmp_path):
    from vla_contracts.bags.reader import read_bag
    from hermite_vla_ros.analysis.replay import replay
    from hermite_vla_ros.config import load_config

    cfg = str(BAGS / "sample_none.config.yaml")  # the executor settings the run used
    res = replay(NONE, "none", config=load_config(cfg).executor)
    rec = read_bag(NONE)
    # the same chunks through the same executor core give the same commands, bit for bit
    assert list(res.data.seam_stamp_ns) == list(rec.seam_stamp_ns)
    assert res.report["arrival_calibration"]["seams_match"]
    assert res.report["deviation"]["max_m"] == 0.0
    assert res.report["deviation"]["max_rot_rad"] < 1e-12
    same = replay(RUCKIG, "ruckig", config=load_config(str(BAGS / "sample_ruckig.config.yaml"))
                  .executor)
    assert same.report["deviation"]["max_m"] == 0.0
    assert cli(["replay", str(NONE), "--blend", "ruckig", "--config", cfg, "--json"]) == 0
    other = _json(capsys)
    assert other["rho"] < res.report["rho"]
    assert other["n_seams"] == res.report["n_seams"]


def test_view_shipped_bag(capsys, tmp_path):
    assert cli(["view", str(RUCKIG), "--out", str(tmp_path / "r.rrd")]) == 0
    assert (tmp_path / "r.rrd").stat().st_size > 10_000
