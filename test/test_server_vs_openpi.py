"""The server section's anchor, measured: ours beside a server of openpi's shape, both driven
by the official ``openpi-client`` from its own virtual environment (openpi-client pins
numpy < 2, so it never enters the project's).

The side-by-side run is brief here (its ratios on a shared machine mean nothing); it checks
that both servers answered every request and that the report carries the ratios. Skipped,
with the reason, when the reference environment is absent and cannot be made (offline).
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hermite_vla_ros.bench import openpi_reference as ref
from hermite_vla_ros.bench import report
from hermite_vla_ros.bench import server as bench_server

REQUESTS = 50


@pytest.fixture(scope="module")
def ref_python():
    try:
        return ref.reference_python(create=True, timeout_s=300)
    except ref.ReferenceUnavailable as exc:
        pytest.skip(f"openpi reference environment unavailable: {exc}")


@pytest.mark.slow
def test_side_by_side_answers_every_request_and_reports_the_ratios(ref_python, tmp_path):
    case = bench_server._bundled_case("franka_sim")
    if isinstance(case, str):
        pytest.skip(case)
    side = bench_server.vs_openpi({"bundled": case}, requests=REQUESTS, rounds=3)
    r = side["bundled"]["ours"]
    assert len(r["rounds"]) == 3
    for row in r["rounds"]:  # every request of both servers answered with actions
        assert row["answered"] == REQUESTS and row["ref_answered"] == REQUESTS
        assert 0 < row["ref_p50_ms"] <= row["ref_p99_ms"] and 0 < row["ours_p50_ms"]
    for q in ("p50", "p99"):
        assert r[f"{q}_ratio"] == pytest.approx(
            float(np.median([row[f"{q}_ratio"] for row in r["rounds"]])))
    figs = {f.name: f for f in bench_server._vs_openpi_figures(side, {"bundled": "bundled"})}
    p50 = figs["ours / openpi reference, bundled, p50"]
    assert p50.value == r["p50_ratio"] and p50.unit == "x" and p50.target == "<= 0.8x"
    assert p50.met == (r["p50_ratio"] <= 0.8)
    assert f"{r['ref_p50_ms']:.2f} ms" in p50.anchor  # the reference measured, not a constant
    assert figs["ours / openpi reference, bundled, p99"].met == (r["p99_ratio"] <= 1.0)
    written = report.write(tmp_path, list(figs.values()), {"server": {"vs_openpi": side}},
                           {"machine": {"cpu": "x", "cores": 2}, "load_at_end": (0, 0, 0)})
    assert written["server_vs_openpi.png"].stat().st_size > 1000
    assert "| server | ours / openpi reference, bundled, p50 |" in written["markdown"].read_text()


def test_ratios_are_ours_over_the_reference_per_round_then_the_median():
    rng = np.random.default_rng(0)
    rounds = []
    for scale in (2.0, 3.0, 5.0):
        base = rng.uniform(1.0, 2.0, 400)
        rounds.append({"ours": {"overhead_ms": list(base * scale), "answered": 400},
                       ref.REFERENCE: {"overhead_ms": list(base), "answered": 400}})
    r = ref.ratios(rounds, "ours")
    assert [round(row["p50_ratio"], 9) for row in r["rounds"]] == [2.0, 3.0, 5.0]
    assert r["p50_ratio"] == pytest.approx(3.0) and r["p99_ratio"] == pytest.approx(3.0)
    assert r["answered"] == r["ref_answered"] == 1200


def test_missing_reference_environment_is_skipped_with_its_reason(tmp_path, monkeypatch):
    monkeypatch.setenv("HERMITE_VLA_OPENPI_VENV", str(tmp_path / "nowhere"))
    with pytest.raises(ref.ReferenceUnavailable, match="no openpi reference environment"):
        ref.reference_python(create=False)
    figs = bench_server._vs_openpi_figures("no network (pip)", {"cameras": "301 KB"})
    assert [f.name for f in figs] == ["ours / openpi reference, 301 KB, p50",
                                      "ours / openpi reference, 301 KB, p99"]
    assert all(math.isnan(f.value) and f.met is None and "skipped: no network (pip)" in f.note
               for f in figs)
