"""Executor tick lateness at 30 / 250 / 1000 Hz with inference running, and seam-blend cost.

*Lateness*: the real executor core (:class:`~hermite_vla_ros.executor.core.ChunkExecutor`)
is ticked on the wall clock (``time.sleep`` to each deadline, the way a node's timer wakes)
while a :class:`~policy_server.local_policy.LocalPolicy` runs inference back to back on
another thread; the lateness of a tick is when its command is ready minus its deadline (us).
Above ``MAX_CONTROL_RATE_HZ`` (1000 Hz) only the timer's wake-up lateness is measured (a tick
of nothing), and the report says so. The real node's own timer at 1 kHz:
:mod:`hermite_vla_ros.bench.executor_node_timer`.

*Seam-blend cost*: per-tick compute of each strategy on a seam tick vs. ``none``, on the fake
clock (the loop of ``bench-executor``, :func:`hermite_vla_ros.bench.synthetic.run_stream`).
Anchor: Ruckig's update, about 10-20 us.
"""
from __future__ import annotations

import dataclasses
import tempfile
import threading
import time
from typing import Any

import numpy as np

from hermite_vla_ros.bench.common import Figure, stats

RUCKIG_ANCHOR = "Ruckig update: ~10-20 us"


class _InferenceLoad:
    """Back-to-back ``policy.infer`` on a daemon thread while the context is open."""

    def __init__(self, policy, obs) -> None:
        self.policy, self.obs, self.calls = policy, obs, 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="bench-infer")

    def _run(self) -> None:
        while not self._stop.is_set():
            self.policy.infer(self.obs)
            self.calls += 1

    def __enter__(self) -> "_InferenceLoad":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(30.0)


def _deadlines(rate_hz: float, seconds: float, wall: list[float]):
    """Tick times ``i / rate`` (s), each yielded once the wall clock reaches it (its wall
    deadline appended to ``wall``)."""
    h = 1.0 / rate_hz
    t0 = time.perf_counter() + h
    for i in range(max(1, int(round(seconds * rate_hz)))):
        deadline = t0 + i * h
        wait = deadline - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        wall.append(deadline)
        yield (i + 1) * h


def tick_lateness(spec, base_cfg, rate_hz: float, seconds: float) -> dict[str, Any]:
    """Lateness (us: command ready minus deadline) of real executor ticks at ``rate_hz``
    against the synthetic chunk stream, or of empty ticks above the executor's maximum."""
    from hermite_vla_ros.executor.config import MAX_CONTROL_RATE_HZ
    from hermite_vla_ros.executor.core import ChunkExecutor
    from hermite_vla_ros.bench.fake_clock import fake_clock
    from hermite_vla_ros.bench.synthetic import HOME, FlatPolicy, FlatSource

    wall: list[float] = []
    late: list[float] = []
    if rate_hz > MAX_CONTROL_RATE_HZ:
        for _ in _deadlines(rate_hz, seconds, wall):
            late.append(time.perf_counter() - wall[-1])
        return {"executor": False, **stats(np.asarray(late) * 1e6)}
    rate = 0.0 if abs(rate_hz - spec.rate_hz) < 1e-9 else rate_hz
    ex = ChunkExecutor(spec, dataclasses.replace(base_cfg, control_rate_hz=rate))
    ex.reset({a: HOME for a in spec.arms}, {a: 0.0 for a in spec.arms}, 0.0)
    ex.start(0.0)
    source = FlatSource(FlatPolicy(), spec, 0.1)
    for _ in fake_clock(ex, _deadlines(rate_hz, seconds, wall), source):
        late.append(time.perf_counter() - wall[-1])
    return {"executor": True, **stats(np.asarray(late) * 1e6)}


def seam_costs(spec, base_cfg, seconds: float) -> list[dict[str, Any]]:
    """Per strategy at the chunk rate: tick and seam-tick compute (us), fake clock."""
    from hermite_vla_ros.executor.seams import registry
    from hermite_vla_ros.bench.synthetic import FlatPolicy, run_stream

    flat = FlatPolicy()
    run_stream(spec, base_cfg, 1.0, policy=flat)  # warm-up (imports, caches)
    rows = []
    for blend in registry.names():
        r = run_stream(spec, dataclasses.replace(base_cfg, blend=blend), seconds, policy=flat)
        seam = r.tick_s[r.seams] * 1e6
        rows.append({"blend": blend, "tick_p50_us": float(np.median(r.tick_s) * 1e6),
                     "seam_tick_p50_us": float(np.median(seam)) if seam.size else float("nan"),
                     "seam_tick_p99_us": float(np.percentile(seam, 99)) if seam.size
                     else float("nan"), "seams": int(seam.size)})
    return rows


def measure(config: str = "franka_sim", seconds: float = 4.0, rates=(30.0, 250.0, 1000.0),
            seam_seconds: float = 20.0) -> tuple[dict[str, Any], list[Figure]]:
    """Tick lateness with inference running, and seam-blend cost; (raw, figures)."""
    from hermite_vla_ros.config import load_config
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.local_policy import LocalPolicy

    cfg = load_config(config)
    spec, base = cfg.chunk, cfg.executor
    raw: dict[str, Any] = {"lateness": {}, "seams": []}
    figs: list[Figure] = []
    with tempfile.TemporaryDirectory(prefix="hvr_bench_ex_") as tmp:
        policy = LocalPolicy.from_checkpoint(
            create_untrained_checkpoint(f"{tmp}/p", spec, cfg.model, seed=0), device="cpu")
        with _InferenceLoad(policy, policy.dummy_observation()) as load:
            for hz in rates:
                raw["lateness"][f"{hz:g}"] = r = tick_lateness(spec, base, hz, seconds)
                note = ("executor ticks" if r["executor"] else
                        "timer wake-up only: the executor refuses > 250 Hz")
                figs.append(Figure("executor", f"tick lateness p50 @ {hz:g} Hz", r["p50"], "us",
                                   note=f"{note}; inference running; n={r['n']}"))
                figs.append(Figure("executor", f"tick lateness p99 @ {hz:g} Hz", r["p99"], "us",
                                   f"period {1e6 / hz:.0f} us"))
            raw["inference_calls_meanwhile"] = load.calls
    raw["seams"] = rows = seam_costs(spec, base, seam_seconds)
    none = next((r for r in rows if r["blend"] == "none"), None)
    for r in rows:
        extra = r["seam_tick_p50_us"] - none["seam_tick_p50_us"] if none else float("nan")
        figs.append(Figure("executor", f"seam tick p50, {r['blend']}", r["seam_tick_p50_us"],
                           "us", RUCKIG_ANCHOR if r["blend"] == "ruckig" else "",
                           note=f"+{extra:.1f} us over none; p99 {r['seam_tick_p99_us']:.1f} us"))
    return raw, figs
