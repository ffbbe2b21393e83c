"""``hermite-vla serve`` error paths and a tiny ``hermite-vla bench-server`` run (JSON)."""
from __future__ import annotations

import json

import pytest

from hermite_vla_ros.cli.main import main

pytestmark = pytest.mark.timeout(120)


def test_serve_refuses_missing_checkpoint(tmp_path, capsys):
    assert main(["serve", "--checkpoint", str(tmp_path / "nope"), "--port", "0"]) == 2
    err = capsys.readouterr().err
    assert "cannot load checkpoint" in err and "nope" in err


def test_serve_refuses_bad_server_setting(tmp_path, capsys):
    assert main(["serve", "--checkpoint", str(tmp_path), "--max-batch", "0"]) == 2
    assert "max_batch must be >= 1" in capsys.readouterr().err


def test_bench_server_reports_latency_and_throughput(capsys):
    rc = main(["bench-server", "--image-size", "32", "--requests", "4", "--per-client", "2",
               "--clients", "1,2", "--rounds", "1", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["images"] == {"scene": [32, 32, 3], "wrist": [32, 32, 3]}
    lat = out["latency"]
    for key in ("bare", "round_trip"):
        assert lat[key]["n"] == 4 and 0 < lat[key]["p50_ms"] <= lat[key]["p99_ms"]
    assert lat["paired_overhead"]["n"] == 4 and lat["paired_overhead"]["p50_ms"] > 0
    assert lat["ratio_p50"] == pytest.approx(lat["round_trip"]["p50_ms"] / lat["bare"]["p50_ms"])
    runs = {(t["clients"], t["max_batch"]): t for t in out["throughput"]}
    assert sorted(runs) == [(1, 1), (1, 2), (2, 1), (2, 2)]
    for (clients, _), t in runs.items():
        assert t["requests"] == 2 * clients and t["throughput_rps"] > 0
        assert 1 <= t["mean_batch"] <= clients
