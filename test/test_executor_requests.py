"""Chunk requests and the latency estimate (fake clock)."""
from __future__ import annotations

import numpy as np
import pytest

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.executor.history import PoseHistory
from hermite_vla_ros.executor.latency import LatencyEstimator
from hermite_vla_ros.bench.synthetic import HOME, FlatPolicy
from vla_contracts.chunk_spec import ChunkSpec

SPEC = ChunkSpec(T=50, W=20, rate_hz=30.0)
DT = SPEC.dt


def test_latency_estimate_forgets_warmup_spikes():
    est = LatencyEstimator(initial_s=0.1, window=5, quantile=0.5, warmup=1)
    est.add(2.5)  # first inference: ignored as warm-up
    assert est.estimate == 0.1
    for x in (0.9, 0.12, 0.11, 0.13):  # a second spike is outvoted by the median ...
        est.add(x)
    assert est.estimate == pytest.approx(0.125)
    for x in (0.12, 0.1, 0.11, 0.12, 0.1):  # ... and leaves the window
        est.add(x)
    assert est.estimate == pytest.approx(0.11) and est.count == 5
    est.add(float("nan"))
    est.add(-1.0)
    assert est.count == 5


def test_request_lead_follows_latency_estimate():
    cfg = ExecutorConfig(blend="ruckig", latency_initial_s=0.2, request_margin_s=0.0,
                         latency_warmup_samples=0)  # no seam lead (centred's: test_executor_centred)
    ex = ChunkExecutor(SPEC, cfg)
    ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    assert ex.tick(DT).request_chunk  # nothing runs: ask at once
    assert not any(ex.tick(i * DT).request_chunk for i in range(2, 8))  # outstanding
    chunk = FlatPolicy().chunk(0, DT, SPEC)
    assert ex.submit(chunk, DT, DT + 0.2).accepted  # measured latency: 0.2 s
    start = 8
    reqs = [i for i in range(start, start + 40) if ex.tick(i * DT).request_chunk]
    # the chunk started at tick 8; W = 20 steps -> handover at tick 28; lead 0.2 s = 6 steps
    assert reqs == [22]
    # no answer: asked again after request_timeout_s while the chunk still runs
    ex2 = ChunkExecutor(SPEC, ExecutorConfig(blend="ruckig", request_timeout_s=0.5,
                                             latency_warmup_samples=0))
    ex2.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    ex2.start(0.0)
    ex2.tick(DT)
    ex2.submit(chunk, DT, DT + 0.1)
    reqs = [i for i in range(2, 60) if ex2.tick(i * DT).request_chunk]
    assert reqs == [19, 34, 49]  # lead 0.12 s before tick 22, then every 0.5 s (15 ticks)


def test_anchor_history_interpolates_commanded_poses():
    hist = PoseHistory(horizon_s=1.0)
    q = np.array([[0.0, 0.0, 0.0, 1.0]])
    for k in range(100):
        hist.add(k * 0.01, np.array([[k * 0.001, 0.0, 0.0]]), q)
    p, _ = hist.at(0.555)
    assert p[0, 0] == pytest.approx(0.0555)
    assert hist.oldest >= 0.98 - 1.0 - 0.011  # pruned to the horizon
    p, _ = hist.at(5.0)
    assert p[0, 0] == pytest.approx(0.099)
