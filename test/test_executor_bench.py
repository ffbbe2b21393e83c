"""``hermite-vla bench-executor`` runs end to end and reports what the issue asks for (the
numbers it times are not asserted: speed is for the benchmark, not for tests)."""
from __future__ import annotations

import json

from hermite_vla_ros.cli.main import main


def test_bench_executor_json_report(capsys):
    assert main(["bench-executor", "--seconds", "4", "--rates", "0", "250", "--json",
                 "--strategies", "none", "ruckig"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["setup"]["load_average"]) == 3  # the timings' context on a shared machine
    rows = {(t["blend"], t["control_hz"]) for t in out["timing"]}
    assert rows == {("none", 30.0), ("none", 250.0), ("ruckig", 30.0), ("ruckig", 250.0)}
    for t in out["timing"]:
        assert t["tick_p50_us"] > 0 and t["tick_p99_us"] >= t["tick_p50_us"]
        assert t["ticks"] == round(4 * t["control_hz"]) and t["seams"] >= 5
    rho = {s["blend"]: s["rho"] for s in out["seams"]}
    assert rho["none"] > 3.0 and rho["ruckig"] <= 1.5


def test_bench_executor_rejects_bad_rate(capsys):
    assert main(["bench-executor", "--rates", "10", "--seconds", "1"]) == 2
    assert "below the chunk rate" in capsys.readouterr().out
