"""``ChunkExecutor.after_tick``: the work moved off the command's path (deferred chunk
integration, the strategy's prepare and look-ahead plan) changes no command, and it does
take the seam's plan off the seam tick.

Each scenario runs twice on the same scripted inputs, with and without ``after_tick`` after
every tick: irregular tick times, requests answered after a random latency, extra chunks that
replace a waiting one (also right after a look-ahead was planned from the last command),
measured poses for ``blend_from: measured``, and a stop. Every command must be identical.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.executor.seams import registry
from hermite_vla_ros.executor.seams import hermite as hermite_seam
from hermite_vla_ros.executor.seams import landing as landing_seam
from hermite_vla_ros.bench.synthetic import HOME, FlatPolicy, run_stream
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import Pose

SPEC = ChunkSpec(T=50, W=20, rate_hz=30.0)


def _script(seed: int, rate_hz: float, seconds: float):
    """Tick times (jittered), the ticks at which an extra chunk arrives, and latencies."""
    rng = np.random.default_rng(seed)
    h = 1.0 / rate_hz
    n = int(seconds * rate_hz)
    times = np.cumsum(h * (1 + rng.uniform(-0.3, 0.3, n)))
    extra = set(rng.choice(n, size=max(1, n // 400), replace=False).tolist())
    return times.tolist(), extra, rng.uniform(0.05, 0.15, 4096).tolist()


def _run(cfg: ExecutorConfig, seed: int, seconds: float, after: bool, stop_at: float,
         extra: set[int] | None = None):
    """Returns (commands, stats, the ticks at which an extra chunk came). ``extra`` None: the
    script's ticks plus, with ``after``, every other tick that follows a look-ahead plan (a
    chunk replacing the one it was planned for); else exactly those ticks."""
    times, scripted, lat = _script(seed, cfg.control_rate(SPEC.rate_hz), seconds)
    chosen = set(scripted) if extra is None else set(extra)
    ahead_seen = 0
    policy = FlatPolicy(seed=seed)
    ex = ChunkExecutor(SPEC, cfg)
    ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    inflight: list[tuple[float, float, int]] = []
    k, out = 0, []
    for i, now in enumerate(times):
        for item in sorted(x for x in inflight if x[0] <= now):
            inflight.remove(item)
            ex.submit(policy.chunk(item[2], item[1], SPEC), item[1], now)
        if extra is None and after and ex._handover.ahead_of is ex._last and ex._handover.pending is not None:
            ahead_seen += 1  # a plan was made from the last command for the waiting chunk
            if ahead_seen % 2:
                chosen.add(i)
        if i in chosen and out:  # a newer chunk replaces the waiting one (or takes over)
            ex.submit(policy.chunk(1000 + i, times[i - 1], SPEC), times[i - 1], now)
        if stop_at <= now < stop_at + 1e-3 and ex.started:
            ex.stop(now)
        meas = {"arm": Pose(HOME.position + 0.002 * np.sin(now), HOME.quat_xyzw)}
        cmd = ex.tick(now, meas)
        if after:
            ex.after_tick()
        if cmd.request_chunk:
            inflight.append((now + lat[k % len(lat)], now, k))
            k += 1
        t = cmd.targets["arm"]
        out.append((cmd.state, cmd.is_seam, t.pose.position.tolist(), t.pose.quat_xyzw.tolist(),
                    t.gripper))
    return out, ex.stats, chosen


@pytest.mark.parametrize("blend", registry.names())
@pytest.mark.parametrize("rate_hz,blend_from", [(1000.0, "commanded"), (250.0, "measured"),
                                                (0.0, "commanded")])
def test_after_tick_changes_no_command(blend, rate_hz, blend_from):
    cfg = ExecutorConfig(blend=blend, control_rate_hz=rate_hz, blend_from=blend_from)
    seconds = 3.0 if rate_hz == 1000.0 else 6.0
    for seed in (1, 2):
        a, sa, extra = _run(cfg, seed, seconds, after=True, stop_at=seconds - 0.4)
        b, sb, _ = _run(cfg, seed, seconds, after=False, stop_at=seconds - 0.4, extra=extra)
        assert sa.seams >= 3 and sa.seams == sb.seams, (sa.seams, sb.seams)
        assert len(a) == len(b)
        for i, (x, y) in enumerate(zip(a, b)):
            assert x == y, f"{blend} seed {seed}: tick {i} differs with after_tick: {x} vs {y}"


class _PlanSpy:
    """Counts the seam plans (``cls`` constructed) made inside ``ChunkExecutor.tick``."""

    def __init__(self, monkeypatch, cls) -> None:
        self.in_tick = False
        self.in_tick_plans = 0
        self.plans = 0
        orig_tick, orig_init = ChunkExecutor.tick, cls.__init__
        spy = self

        def tick(ex, *a, **k):
            spy.in_tick = True
            try:
                return orig_tick(ex, *a, **k)
            finally:
                spy.in_tick = False

        def init(blend, *a, **k):
            spy.plans += 1
            spy.in_tick_plans += spy.in_tick
            orig_init(blend, *a, **k)

        monkeypatch.setattr(ChunkExecutor, "tick", tick)
        monkeypatch.setattr(cls, "__init__", init)


@pytest.mark.parametrize("blend,plan", [("ruckig", landing_seam.LandingBlend),
                                        ("centred", landing_seam.LandingBlend),
                                        ("hermite", hermite_seam.HermiteBlend)])
def test_seam_plans_leave_the_seam_tick(monkeypatch, blend, plan):
    """With after_tick (what run_stream and the node do), only the start from rest plans on a
    tick; without it every seam does (so the spy sees plans where they happen)."""
    cfg = ExecutorConfig(blend=blend, control_rate_hz=1000.0)
    spy = _PlanSpy(monkeypatch, plan)
    r = run_stream(SPEC, cfg, 4.0, policy=FlatPolicy(seed=3))
    planned_on_ticks = spy.in_tick_plans
    assert r.executor.stats.seams >= 5 and spy.plans >= 1
    assert planned_on_ticks <= 1, f"{planned_on_ticks} seam plans on ticks with after_tick"
    if blend != "centred":  # every running seam of these plans: without after_tick, on ticks
        spy.in_tick_plans = 0
        _run(dataclasses.replace(cfg), 3, 4.0, after=False, stop_at=99.0)
        assert spy.in_tick_plans >= 5
