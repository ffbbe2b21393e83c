"""analyze / compare / view / bench-analysis commands end to end on written bags."""
from __future__ import annotations

import json
import re
from collections import Counter

import pytest

from hermite_vla_ros.analysis.bag_synth import seam_stream, write_bag
from hermite_vla_ros.cli.main import main as cli


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    a = write_bag(d / "none", seam_stream(40, 10, 1e-4, 6.0, n_episodes=4, measured_lag=1,
                                          strategy="none"))
    b = write_bag(d / "ruckig.mcap", seam_stream(40, 10, 1e-4, 1.5, n_episodes=4,
                                                 measured_lag=1, strategy="ruckig"),
                  bare_mcap=True)
    return a, b


def _json(capsys) -> dict:
    return json.loads(capsys.readouterr().out)


def test_analyze_json_has_the_contract_keys(bags, capsys):
    assert cli(["analyze", str(bags[0]), "--json"]) == 0
    m = _json(capsys)
    for key in ("seam", "interior"):
        assert {"median", "iqr"} <= set(m[key])
    assert {"mean", "median", "rms"} <= set(m["jerk"])
    assert {"rho", "sparc", "n_seams", "n_steps"} <= set(m)
    assert m["rho"] == pytest.approx(6.0, rel=1e-6)
    assert m["n_steps"] == 400 and m["n_episodes"] == 4 and m["strategy"] == "none"
    assert m["measured"]["n_steps"] == 400 and "rho" in m["measured"]
    assert m["seams"][0]["strategy"] == "none" and m["seams"][0]["ratio_to_interior"] > 5
    assert len(m["episodes"]) == 4 and m["episodes"][0]["outcome"] == "success"
    assert m["jerk_si"]["rms"] == pytest.approx(m["jerk"]["rms"] * 30.0 ** 3, rel=1e-4)


def test_analyze_text_and_out_report(bags, capsys, tmp_path):
    out = tmp_path / "report"
    assert cli(["analyze", str(bags[1]), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "strategy ruckig" in text and "[measured]" in text
    html = (out / "index.html").read_text()
    for png in ("jerk.png", "psd.png", "jerk_rms_cdf.png", "path3d.png"):
        assert (out / png).stat().st_size > 5000
        assert f'src="{png}"' in html
    assert json.loads((out / "metrics.json").read_text())["rho"] == pytest.approx(1.5, rel=1e-6)


def test_compare_ratios_and_mann_whitney(bags, capsys, tmp_path):
    assert cli(["compare", str(bags[0]), str(bags[1]), "--json", "--out", str(tmp_path)]) == 0
    r = _json(capsys)
    rows = {row["key"]: row for row in r["rows"]}
    assert rows["rho"]["ratios"][1] == pytest.approx(1.5 / 6.0, rel=1e-6)
    assert rows["seam.median"]["ratios"][0] == 1.0
    t = r["tests"][0]
    assert t["seam_steps"]["p"] < 1e-6 and t["seam_steps"]["n_a"] == t["seam_steps"]["n_b"]
    assert t["episode_jerk_rms"]["n_a"] == 4 and t["episode_jerk_rms"]["p"] < 0.05
    assert r["measured_rows"] is not None
    assert (tmp_path / "jerk_rms_cdf.png").exists()
    assert cli(["compare", str(bags[0]), str(bags[1])]) == 0
    assert "Mann-Whitney" in capsys.readouterr().out


def test_view_writes_rrd_with_paths_chunks_seams_and_jerk(bags, capsys, tmp_path):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "none.rrd"
    assert cli(["view", str(bags[0]), "--out", str(rrd)]) == 0
    assert "40 chunks, 39 seams" in capsys.readouterr().out
    rows = Counter()
    for chunk in RrdReader(rrd).stream():
        rows[chunk.entity_path] += chunk.num_rows
    assert rows["/world/arm/commanded/now"] == 400
    assert rows["/world/arm/measured/now"] == 400
    assert rows["/world/arm/chunk"] == 40
    assert rows["/plots/arm/seam_step"] == 39 and rows["/log/seams"] == 39
    assert rows["/plots/arm/jerk"] == 397
    assert cli(["view", str(bags[0]), "--out", str(tmp_path / "x.txt")]) == 2


def test_errors_exit_2_with_a_message(tmp_path, capsys, bags):
    assert cli(["analyze", str(tmp_path / "missing")]) == 2
    assert "not found" in capsys.readouterr().out
    assert cli(["analyze", str(bags[0]), "--arm", "left"]) == 2
    assert "arms in this bag: ['arm']" in capsys.readouterr().out
    assert cli(["compare", str(bags[0])]) == 2
    assert "at least 2 bags" in capsys.readouterr().out


def test_bench_analysis_reports_realtime_factor(capsys):
    rc = cli(["bench-analysis", "--minutes", "0.25", "--repeats", "1", "--target", "1", "--json"])
    out = _json(capsys)
    assert rc == 0
    assert out["ticks"] == 450 and out["realtime_factor_median"] > 1
    assert re.match(r"^\d", str(out["analysis_s_median"]))


def test_bimanual_bag_per_arm_analysis_and_view(tmp_path, capsys):
    left = seam_stream(12, 10, 1e-4, 4.0, arm="left", measured_lag=1)
    right = seam_stream(12, 10, 2e-4, 2.0, arm="right", measured_lag=1)
    bag = write_bag(tmp_path / "bi", left, more_arms=(right,))
    assert cli(["analyze", str(bag), "--json"]) == 0
    m = _json(capsys)
    assert m["arm"] == "left" and m["arms"] == ["left", "right"]
    assert m["rho"] == pytest.approx(4.0, rel=1e-6)
    assert cli(["analyze", str(bag), "--arm", "right", "--json"]) == 0
    m = _json(capsys)
    assert m["arm"] == "right" and m["interior"]["median"] == pytest.approx(2e-4, rel=1e-6)
    # right's seams are the executor's (left's stream of this synthetic bag): same ticks
    assert m["rho"] == pytest.approx(2.0, rel=1e-6)
    assert cli(["view", str(bag), "--out", str(tmp_path / "bi.rrd")]) == 0
    text = capsys.readouterr().out
    assert text.startswith("left: 120 command ticks") and "right: 120 command ticks" in text
