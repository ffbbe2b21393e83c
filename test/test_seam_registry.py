"""Seam strategies come from a registry: the core runs any registered strategy by name.

A seventh strategy is registered here, from the test, without touching the executor core.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.config_schema import ConfigError, build
from hermite_vla_ros.executor import core
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.seams import names as strategy_names
from hermite_vla_ros.executor.seams import registry
from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover, Transition
from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.bench.fake_clock import fake_clock
from hermite_vla_ros.bench.synthetic import HOME, FlatPolicy, FlatSource, run_stream
from vla_contracts.chunk_spec import ChunkSpec

SPEC = ChunkSpec(T=30, W=10, rate_hz=30.0)
BUILTIN = ("none", "ruckig", "hermite", "crossfade", "ensemble", "centred")


class Plain(SeamStrategy):
    """A copy of ``none``: follow the new chunk at once."""

    def take_over(self, seam: Takeover) -> Transition | None:
        return None


TAKEOVERS: list[int] = []  # chunk seq of every Counting take-over


class Counting(SeamStrategy):
    """Follows like ``none`` and records its take-overs (the core must ask at every handover)."""

    def take_over(self, seam: Takeover) -> Transition | None:
        TAKEOVERS.append(seam.new.seq)
        return None


@pytest.fixture
def sixth():
    registry.register("plain", Plain)
    registry.register("counting", Counting)
    TAKEOVERS.clear()
    yield
    registry.unregister("plain")
    registry.unregister("counting")


def test_registry_lists_the_six_builtin_strategies():
    assert registry.names() == BUILTIN
    for name in BUILTIN:
        assert isinstance(registry.create(name), SeamStrategy)


def test_the_names_table_matches_the_registry(sixth):
    """The configuration checks names against ``seams.names`` (which imports no strategy):
    it lists exactly the registry's strategies, each built-in one in its own module."""
    assert strategy_names.names() == tuple(registry.STRATEGIES) == BUILTIN + ("plain", "counting")
    assert {n: registry.STRATEGIES[n].__module__ for n in BUILTIN} == {
        n: f"hermite_vla_ros.executor.seams.{m}" for n, m in strategy_names.STRATEGY_MODULES.items()}
    assert ExecutorConfig(blend="plain").blend == "plain"


def test_each_executor_has_its_own_strategy_state():
    """Strategy state lives in each executor's own instance: an ensemble run is the same
    whether or not another ensemble executor ran a different stream before it."""
    def run(seed: int) -> np.ndarray:
        return run_stream(SPEC, ExecutorConfig(blend="ensemble"), 3.0,
                          FlatPolicy(seed=seed, sigma_bias=2e-3)).positions

    first = run(1)
    other = run(2)
    assert not np.allclose(first, other)  # the streams differ ...
    assert np.array_equal(run(1), first)  # ... and nothing of the other run leaked in


def test_unknown_strategy_error_lists_the_known_ones():
    allowed = r"\['none', 'ruckig', 'hermite', 'crossfade', 'ensemble', 'centred'\]"
    with pytest.raises(ConfigError, match=r"executor.blend = 'smooth': must be one of " + allowed):
        ExecutorConfig(blend="smooth")
    with pytest.raises(ConfigError, match=r"^executor.blend = 'smooth': must be one of " + allowed):
        build(ExecutorConfig, {"blend": "smooth"}, "executor")
    with pytest.raises(ValueError, match=r"unknown seam strategy 'smooth'; registered: " + allowed):
        registry.create("smooth")


def test_register_refuses_taken_names_and_non_strategies():
    with pytest.raises(ValueError, match="taken"):
        registry.register("ruckig", Plain)
    with pytest.raises(ValueError, match="SeamStrategy subclass"):
        registry.register("bad", object)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="no seam strategy"):
        registry.unregister("never_registered")
    assert registry.names() == BUILTIN


def test_another_strategy_runs_without_touching_the_core(sixth):
    assert registry.names() == BUILTIN + ("plain", "counting")
    with pytest.raises(ConfigError, match=r"must be one of \[.*'centred', 'plain', 'counting'\]"):
        ExecutorConfig(blend="smooth")
    ref = run_stream(SPEC, ExecutorConfig(blend="none"), 6.0, latency_s=0.1)
    r = run_stream(SPEC, ExecutorConfig(blend="plain"), 6.0, latency_s=0.1)
    assert r.executor.diagnostics()["blend"] == "plain"
    assert r.seams.sum() >= 5 and r.executor.stats.watchdog_stops == 0
    np.testing.assert_array_equal(r.positions, ref.positions)  # behaves exactly like none
    np.testing.assert_array_equal(r.quats, ref.quats)

    c = run_stream(SPEC, ExecutorConfig(blend="counting"), 6.0, latency_s=0.1)
    assert len(TAKEOVERS) == c.executor.stats.chunks_executed == int(c.seams.sum())
    assert TAKEOVERS == sorted(TAKEOVERS)


def test_switch_to_a_registered_strategy_at_run_time(sixth):
    ex = ChunkExecutor(SPEC, ExecutorConfig(blend="ruckig"))
    ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
    ex.start(0.0)
    source = FlatSource(FlatPolicy(), SPEC, latency_s=0.1)
    seams_before = seams_after = 0
    for t in fake_clock(ex, (i * SPEC.dt for i in range(1, 300)), source):
        if ex.cfg.blend == "counting":
            seams_after += t.cmd.is_seam
        else:
            seams_before += t.cmd.is_seam
            if t.now > 100 * SPEC.dt - 1e-9:  # from the next tick on, counting takes over
                ex.reconfigure(blend="counting")
                assert not TAKEOVERS
    assert seams_before >= 5 and len(TAKEOVERS) == seams_after >= 5
    assert ex.state == "running" and ex.stats.watchdog_stops == 0
    with pytest.raises(ConfigError, match="must be one of"):
        ex.reconfigure(blend="smooth")


def test_the_core_does_not_branch_on_strategy_names():
    code = Path(core.__file__).read_text()
    body = code.split('"""', 2)[2]  # past the module docstring
    assert not re.search(r"blend\s*(==|!=)\s*[\"']|blend\s+in\s+[(\[]\s*[\"']", body)
    for name in BUILTIN[1:]:
        assert f'"{name}"' not in body


@pytest.mark.parametrize("to", ["none", "ruckig", "hermite"])
def test_switch_mid_crossfade_keeps_the_fade_until_the_next_handover(to):
    """A strategy switched at run time takes the *next* chunk over; until then the running
    crossfade is followed (the core's reference stays the old strategy)."""
    cfg = ExecutorConfig(blend="crossfade", blend_steps=10)

    def run(switch_at: float | None):
        ex = ChunkExecutor(SPEC, cfg)
        ex.reset({"arm": HOME}, {"arm": 0.0}, 0.0)
        ex.start(0.0)
        source = FlatSource(FlatPolicy(sigma_bias=3e-3), SPEC, latency_s=0.1)
        out, seams, fading = [], 0, None
        for t in fake_clock(ex, (i * SPEC.dt for i in range(1, 200)), source):
            seams += t.cmd.is_seam
            out.append((t.now, seams, t.cmd.targets["arm"].pose.position.copy()))
            if switch_at is not None and seams == 3 and fading is None:
                fading = t.now  # first tick of the third chunk: its fade has just begun
                ex.reconfigure(blend=to)
        return out, fading

    ref, _ = run(None)
    got, switched = run(True)
    assert switched is not None
    during = [(r, g) for r, g in zip(ref, got) if r[1] == 3 and r[0] > switched]
    assert len(during) >= 5  # the fade runs on for several ticks after the switch
    for (_, _, p_ref), (_, _, p_got) in during:
        np.testing.assert_array_equal(p_got, p_ref)
