"""Property tests of the chunk executor: for generated chunk streams the limits, the box, the
grippers and the stop hold at every tick (issue 12: the executor's guarantee).

Streams (test/property_streams.py, :func:`streams`): every seam strategy, random W/T and chunk rates, control rates
0 (= chunk rate), 2x, 5x and 250 Hz, per-step deltas up to the validation bounds (random,
max-size, zig-zag, reversals between chunks, drift into a box face from a pose near it,
rotating chunks, all-zero chunks), arrival gaps and latencies (including chunks that stop
coming and stale ones), a run-time strategy switch and ``stop()`` at random times; the clock
fault tests add backward jumps (up to 3 s), forward jumps (up to 10 s) and repeated stamps.
Checks are test/motion_checks.py on the executor's motion clock ``TickCommand.motion_time``
(the tick stamp until that field exists).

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
from property_streams import (Stream, _report, _tail, clock_problems, limit_violations,
                              run_stream, stop_problems, streams)

SCALE = float(os.environ.get("HERMITE_PROPERTY_EXAMPLES_SCALE", "1"))
EXAMPLES_LIMITS, EXAMPLES_STOP, EXAMPLES_CLOCK = (max(1, int(n * SCALE)) for n in (2000, 300, 60))
"""Generated streams per strategy for each property (CI sizing: see the report in issue 12);
``HERMITE_PROPERTY_EXAMPLES_SCALE=10`` runs ten times as many for a long local run."""


def _settings(examples: int) -> settings:
    return settings(max_examples=examples, deadline=None, derandomize=True,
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


def test_a_pass_through_final_limiter_is_caught(monkeypatch):
    """The executor's final limiting step (``limiter.guard``, which every command passes)
    replaced by a pass-through: the limit property must find a violating stream."""
    import sys

    from hermite_vla_ros.executor import limiter

    from hermite_vla_ros.executor.limits import finite_differences
    from hermite_vla_ros.executor.blend import MotionState

    def pass_through(position, quat, velocity, acceleration, want_position, want_quat, h, lim):
        last = MotionState(0.0, position, quat, velocity, acceleration, np.zeros(len(position)))
        v, a, _ = finite_differences(last, want_position, want_quat, h)
        return want_position, want_quat, v, a, limiter.GuardReport()

    users = [m for name, m in list(sys.modules.items()) if name.startswith(
        "hermite_vla_ros.executor") and getattr(m, "guard", None) is limiter.guard]
    assert users, "no executor module binds limiter.guard: retarget this test at the seam"
    for m in users:  # the module that defines it and those that imported it by name
        monkeypatch.setattr(m, "guard", pass_through)
    s = find(streams("ruckig"), _nominal_violations,
             settings=FIND)
    assert _nominal_violations(s)
