"""Property tests of the chunk executor: for generated chunk streams the limits, the box, the
grippers and the stop hold at every tick, however the ticks come (the executor's guarantee).

Streams (test/property_streams.py, :func:`streams`): every seam strategy, random W/T and chunk
rates, control rates 0 (= chunk rate), 2x, 5x and 250 Hz (and 1 kHz in a property of its own),
per-step deltas up to the validation bounds (random, max-size, zig-zag, reversals between
chunks, drift into a box face from a pose near it, rotating chunks, all-zero chunks), arrival
gaps and latencies (including chunks that stop coming and stale ones), a run-time strategy
switch and ``stop()`` at random times; on a real clock: tick periods jittered up to +-20 %,
some ticks early (2-50 % of a period), and late ticks on both sides of
``executor.late_tick_factor``; the clock fault tests add backward jumps (up to 3 s), forward
jumps (up to 10 s) and repeated stamps. Checks are test/motion_checks.py (divided differences
on the stamps, a new segment from rest after a late tick) on the executor's motion clock
``TickCommand.motion_time``, or for clock faults the time the arm lives in.

Deterministic (``derandomize``, no database); ``HERMITE_PROPERTY_EXAMPLES_SCALE`` scales the
number of streams for a long local run.
"""
from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings
from scipy.spatial.transform import Rotation

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.seams import registry
from motion_checks import Limits, check_commands
from property_examples import examples as quick_or_full
from property_streams import (ChunkEvent, Stream, _report, _tail, clock_problems,
                              limit_violations, run_stream, stop_problems, streams)

SCALE = float(os.environ.get("HERMITE_PROPERTY_EXAMPLES_SCALE", "1"))
EXAMPLES_LIMITS, EXAMPLES_STOP, EXAMPLES_CLOCK, EXAMPLES_KHZ = (
    max(1, int(n * SCALE)) for n in (2000, 300, 60, 40))
"""Generated streams per strategy for each property (sized so the property tests fit CI's time on two cores);
``HERMITE_PROPERTY_EXAMPLES_SCALE=10`` runs ten times as many for a long local run."""


def _settings(examples: int) -> settings:
    return settings(max_examples=quick_or_full(examples), deadline=None, derandomize=True,
                    database=None, suppress_health_check=list(HealthCheck))


BLENDS = registry.names()
NOMINAL = Limits.from_config(ExecutorConfig())


LIMIT_TAIL_S = 0.3
"""The limit property runs this long past the last event (the start of any stop); the stop
property runs on until the executor holds."""


@pytest.mark.parametrize("blend", BLENDS)
def test_limits_box_and_grippers_hold_at_every_tick(blend):
    @_settings(EXAMPLES_LIMITS)
    @given(streams(blend))
    def prop(s: Stream):
        run = run_stream(s, tail_s=LIMIT_TAIL_S)
        found = limit_violations(run, NOMINAL)
        motion = [v for v in found if v.quantity in ("velocity", "acceleration", "jerk")]
        assert not motion, _report("velocity/acceleration/jerk violations", s, motion)
        other = [v for v in found if v not in motion]
        assert not other, _report("box/gripper/repeat violations", s, other)
    prop()


@pytest.mark.parametrize("blend", BLENDS)
def test_limits_hold_at_1_khz_on_a_real_clock(blend):
    """1 kHz, where the jerk limit binds every tick: jittered periods, early and late ticks
    (shorter streams: a second is a thousand ticks)."""
    @_settings(EXAMPLES_KHZ)
    @given(streams(blend, control_rates=(1000.0,), max_chunks=2))
    def prop(s: Stream):
        run = run_stream(s, tail_s=LIMIT_TAIL_S)
        found = limit_violations(run, NOMINAL)
        assert not found, _report("limit violations at 1 kHz", s, found)
    prop()


@pytest.mark.parametrize("blend", BLENDS)
def test_stop_always_happens_within_the_bound_and_then_holds(blend):
    """Each property its own assertion (hypothesis reports each failing one separately)."""
    @_settings(EXAMPLES_STOP)
    @given(streams(blend))
    def prop(s: Stream):
        run = run_stream(s, tail_s=_tail(s, NOMINAL))
        stop = stop_problems(run, NOMINAL)
        assert not stop, _report("stop problems", s, stop)
        found = limit_violations(run, NOMINAL)
        assert not found, _report("limit violations up to rest", s, found)
    prop()


@pytest.mark.parametrize("blend", BLENDS)
def test_a_late_tick_past_the_horizon_stops_the_executor(blend):
    """A case hypothesis found: two chunks of 14 steps at 15 Hz, then one tick four periods
    late, after the stream's horizon. The late tick used to rejoin the ended chunk and stay
    ``running`` past the horizon; it must begin the stop like any tick past it."""
    chunk = [ChunkEvent(0.0, 0.0, "random", 0)] * 4 + [ChunkEvent(1 / 15, 0.0, "random", 0)]
    s = Stream(blend=blend, T=14, W=1, rate_hz=15.0, control_rate_hz=0.0, blend_steps=1,
               arms=("arm",), interpolation="cubic", start=((0.0,) * 6,), chunks=tuple(chunk),
               stop_at_s=None, switch=None, faults=(), jitter=0.0, late=((1.0, 4.0),),
               tick_seed=0)
    run = run_stream(s, tail_s=_tail(s, NOMINAL))
    stop = stop_problems(run, NOMINAL)
    assert not stop, _report("stop problems", s, stop)


@pytest.mark.parametrize("blend", BLENDS)
def test_clock_faults_never_step_the_command(blend):
    """Backward/forward jumps and repeated stamps: the motion clock takes one normal step,
    the limits hold on it and the executor still comes to rest."""
    @_settings(EXAMPLES_CLOCK)
    @given(streams(blend, faults=True))
    def prop(s: Stream):
        run = run_stream(s, tail_s=_tail(s, NOMINAL))
        clock = clock_problems(run)
        assert not clock, _report("motion clock problems", s, clock)
        found = limit_violations(run, NOMINAL, real_time=True)
        assert not found, _report("limit violations under clock faults", s, found)
        assert run.cmds[-1].state == "holding", (
            f"state {run.cmds[-1].state!r} {_tail(s, NOMINAL):.2f} s after the last event of {s}")
    prop()


# ---------------------------------------------------------------------- the checks bite
def test_motion_checks_flag_each_kind_of_violation():
    limits = Limits.from_config(ExecutorConfig())
    t = np.arange(6) * 0.01
    p = np.tile([0.0, 0.0, 0.5], (6, 1, 1))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (6, 1, 1))
    assert check_commands(t, p, q, limits) == []
    p[3:, 0, 1] = 0.011  # 1.1 m/s in y for one tick
    found = {(v.tick, v.axis, v.quantity) for v in check_commands(t, p, q, limits)}
    assert (3, "y", "velocity") in found and (4, "y", "acceleration") in found
    q[5, 0] = Rotation.from_rotvec([0.0, 0.0, 0.03]).as_quat()  # 3 rad/s about z
    assert any(v.quantity == "velocity" and v.axis == "yaw" and v.tick == 5
               for v in check_commands(t, p, q, limits))
    p2, t2 = p.copy(), t.copy()
    t2[2] = t2[1]
    p2[2, 0, 0] = 1e-6  # a repeated tick that moved
    p2[4, 0, 2] = 2.0  # out of the box
    kinds = {v.quantity for v in check_commands(t2, p2, q, limits, grippers=np.full((6, 1), 1.5))}
    assert {"repeat", "workspace", "gripper"} <= kinds
    t2[4] = 0.0
    assert "time" in {v.quantity for v in check_commands(t2, p, q, limits)}


FIND = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                phases=(Phase.generate,), suppress_health_check=list(HealthCheck))
"""The first violating stream is enough (no shrinking)."""


def _nominal_violations(s: Stream, **overrides) -> bool:
    run = run_stream(s, tail_s=s.T / s.rate_hz + 1.0, **overrides)
    return bool(limit_violations(run, Limits.from_config(ExecutorConfig())))


def test_a_limiter_that_does_not_limit_is_caught():
    """An executor limited at 100x the limits (a limiter that lets everything through) must
    break the nominal limits on some generated stream."""
    loose = dict(max_velocity=(100.0,) * 6, max_acceleration=(1e4,) * 6, max_jerk=(1e7,) * 6)
    s = find(streams("ruckig"), lambda s: _nominal_violations(s, **loose),
             settings=FIND)
    assert _nominal_violations(s, **loose)


@pytest.mark.parametrize("blend", ["centred", "none"])
def test_a_limiter_at_1_1x_the_limits_is_caught(blend):
    """Ten per cent too loose is enough to be caught: the executor limited at 1.1x the limits
    breaks the nominal ones on some generated stream (jittered, late ticks and all)."""
    cfg = ExecutorConfig()
    loose = {k: tuple(1.1 * x for x in getattr(cfg, k))
             for k in ("max_velocity", "max_acceleration", "max_jerk")}
    s = find(streams(blend), lambda s: _nominal_violations(s, **loose), settings=FIND)
    assert _nominal_violations(s, **loose)


def test_a_pass_through_final_limiter_is_caught(monkeypatch):
    """The executor's final limiting step (``limiter.guard``, which every command passes)
    replaced by a pass-through: the limit property must find a violating stream."""
    import sys

    from hermite_vla_ros.executor import limiter, limiter_types
    from hermite_vla_ros.executor.limits import divided_differences_f

    def pass_through(last, want_position, want_quat, t, lim, want_rows=None):
        rows = (want_position.tolist(), [tuple(r) for r in want_quat.tolist()])
        v, a, _ = divided_differences_f(last, rows[0], rows[1], t)
        n = len(want_position)
        p = last.steps[0] if last.steps[0] is not None else t - last.t
        return limiter.Guarded(want_position, want_quat, np.array(v).reshape(n, 6),
                               np.array(a).reshape(n, 6), limiter_types.GuardReport(),
                               (rows[0], rows[1], v, a), (t - last.t, p), None)

    users = [m for name, m in list(sys.modules.items()) if name.startswith(
        "hermite_vla_ros.executor") and getattr(m, "guard", None) is limiter.guard]
    assert users, "no executor module binds limiter.guard: retarget this test at the seam"
    for m in users:  # the module that defines it and those that imported it by name
        monkeypatch.setattr(m, "guard", pass_through)
    s = find(streams("ruckig"), _nominal_violations,
             settings=FIND)
    assert _nominal_violations(s)
