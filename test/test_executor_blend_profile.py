"""Ruckig seam profiles (executor/blend.py, seam_error.py, seams/ruckig.py): the closed-form least peak
acceleration, one plan per seam that lands in time, and the profiles' measured trade-off on
the synthetic jumping-seam stream (real executor core, real Ruckig)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hermite_vla_ros.analysis.sweep import _stream_window
from hermite_vla_ros.executor.seam_error import RAMP_SHARE, SYNC_MARGIN, min_acceleration_limits
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.bench.synthetic import FlatPolicy, run_stream, seam_ratio
from vla_contracts.chunk_spec import ChunkSpec


def _min_time(x: float, v: float, A: float) -> float:
    """Bang-bang minimum time of a double integrator from (x, v) to rest at 0 with |a| <= A."""
    s = np.sign(x + v * abs(v) / (2 * A)) or 1.0
    return (s * v + 2 * np.sqrt(max(s * x * A + v * v / 2, 0.0))) / A


def test_min_acceleration_is_the_bang_bang_minimum():
    rng = np.random.default_rng(0)
    x, v = rng.normal(size=500), rng.normal(size=500)
    T = 0.4
    acc, jerk = map(np.array, min_acceleration_limits(
        x.tolist(), v.tolist(), [0.0] * 500, T, [1e4] * 500, [1e6] * 500))
    A = acc * (1 - 2 * RAMP_SHARE) / SYNC_MARGIN
    times = np.array([_min_time(xi, vi, Ai) for xi, vi, Ai in zip(x, v, A)])
    assert np.allclose(times, T, rtol=1e-6)  # exactly in time: no smaller A would do
    assert np.allclose(jerk, acc / (RAMP_SHARE * T))
    # limits: never above amax, never below the start's acceleration error
    acc2 = np.array(min_acceleration_limits(x.tolist(), v.tolist(), [3.0] * 500, T, [2.0] * 500,
                                            [1e9] * 500)[0])
    assert np.all(acc2 >= 3.0) and np.all(acc2 <= 3.0 * (1 + 1e-6))


def _run(profile: str, steps: int, rate: float = 0.0, seconds: float = 12.0):
    spec = ChunkSpec(T=50, W=20, rate_hz=30.0)
    cfg = dataclasses.replace(ExecutorConfig(), blend="ruckig", blend_profile=profile,
                              blend_steps=steps, control_rate_hz=rate)
    return run_stream(spec, cfg, seconds, policy=FlatPolicy(seed=3))


def test_profiles_trade_off_on_the_jumping_stream():
    none = dataclasses.replace(ExecutorConfig(), blend="none")
    base = run_stream(ChunkSpec(T=50, W=20, rate_hz=30.0), none, 12.0, policy=FlatPolicy(seed=3))
    k = 6
    w_none = _stream_window(base, k)["windowed_rho"]
    out = {}
    for profile in ("landing", "min_acceleration", "min_jerk"):
        r = _run(profile, k)
        dev = np.linalg.norm(r.positions - r.unblended, axis=-1)[r.running]
        out[profile] = (seam_ratio(r.positions, r.seams, r.running)[0],
                        _stream_window(r, k)["windowed_rho"], float(np.sqrt(np.mean(dev ** 2))),
                        r.executor.stats)
    for profile, (rho, win, dev, st) in out.items():
        assert rho < 2.0 and win < 0.6 * w_none, (profile, rho, win, w_none)
        assert st.ruckig_errors == 0 and st.watchdog_stops == 0
    # least peak acceleration: a lower windowed seam than least jerk at no more deviation
    assert out["landing"][1] < out["min_jerk"][1]
    assert out["min_acceleration"][1] < out["min_jerk"][1]
    assert out["landing"][2] <= out["min_jerk"][2] * 1.05


@pytest.mark.parametrize("profile", ["landing", "min_acceleration"])
def test_one_plan_per_seam_lands_in_time_at_1khz(profile, monkeypatch):
    """At 1 kHz each seam is planned once on its tick (one or two Ruckig calls), none trips
    the limiter, and every transition ends before the next seam."""
    import hermite_vla_ros.executor.blend as B

    calls = []
    real = B.plan_ruckig
    monkeypatch.setattr(B, "plan_ruckig", lambda *a: calls.append(1) or real(*a))
    r = _run(profile, 5, rate=1000.0, seconds=3.0)
    st = r.executor.stats
    assert st.seams >= 3 and st.ruckig_errors == 0
    assert not any(st.limit_hits[k] for k in ("velocity", "acceleration", "jerk", "final"))
    # one Ruckig call per seam (two where the landing plan ran late), no bisection
    assert len(calls) <= 2 * st.seams + st.replans + sum(st.limit_hits.values())
    seam_ticks = np.nonzero(r.seams)[0]
    assert np.all(np.diff(seam_ticks) > 5 * 1000 / 30)  # transitions end before the next seam
