"""The final limiter alone (executor/limiter.py: ``guard``), fed wild wishes on wild tick
times: every emitted command keeps the limits on its divided differences and stays in the box;
a wish within them passes bit-exact; with no viable wish-following command an axis follows its
braking certificate; a non-finite wish brakes; a command outside the box never goes farther
out."""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.limiter import guard
from hermite_vla_ros.executor.limiter_types import Limits
from vla_contracts.rotations import from_rel_rotvec

import motion_checks as mc
from property_examples import examples

VMAX = np.array([1.0] * 3 + [2.0] * 3)
AMAX = np.array([8.0] * 3 + [16.0] * 3)
JMAX = np.array([3000.0] * 3 + [6000.0] * 3)
LIM = Limits(VMAX, AMAX, JMAX, np.array([0.2, -0.5, 0.05]), np.array([0.8, 0.5, 0.7]))


def _rest(p=(0.5, 0.0, 0.4)) -> MotionState:
    return MotionState(0.0, np.array([p], float), np.array([[0.0, 0.0, 0.0, 1.0]]),
                       np.zeros((1, 6)), np.zeros((1, 6)), np.zeros(1))


def _step(last: MotionState, pos: np.ndarray, quat: np.ndarray, t: float
          ) -> tuple[MotionState, object]:
    g = guard(last, pos, quat, t, LIM)
    nxt = MotionState(t, g.position, g.quat, g.velocity, g.acceleration, last.gripper,
                      floats=g.floats, steps=g.steps, brake=g.brake)
    return nxt, g


class Stream:
    """The emitted commands from rest, checked as a whole by test/motion_checks.py."""

    def __init__(self, first: MotionState) -> None:
        self.t, self.p, self.q = [first.t], [first.position.copy()], [first.quat.copy()]

    def add(self, m: MotionState) -> None:
        self.t.append(m.t)
        self.p.append(m.position.copy())
        self.q.append(m.quat.copy())

    def violations(self, box: bool = True) -> list:
        lim = mc.Limits(VMAX, AMAX, JMAX, LIM.box_lo if box else LIM.box_lo - 1.0,
                        LIM.box_hi if box else LIM.box_hi + 1.0)
        return mc.check_commands(np.array(self.t), np.array(self.p), np.array(self.q), lim)


PERIODS = st.sampled_from([1e-3, 4e-3, 1 / 30, 0.1])
STEP_SHARE = st.one_of(st.floats(0.8, 1.2), st.floats(0.01, 0.5), st.floats(1.2, 2.0))
"""Steps as a share of the period: jittered, early, long (up to the late-tick factor)."""
WISH = st.tuples(*[st.floats(-0.05, 0.05)] * 3, *[st.floats(-0.2, 0.2)] * 3)
"""A wish's offset from the last command (m, rad): far beyond what one tick may move."""


@settings(max_examples=examples(300), deadline=None, derandomize=True, database=None,
          suppress_health_check=list(HealthCheck))
@given(PERIODS, st.lists(st.tuples(STEP_SHARE, WISH, st.integers(0, 5)), min_size=5,
                         max_size=80), st.sampled_from([(0.5, 0.0, 0.4), (0.79, 0.49, 0.06)]))
def test_every_command_keeps_the_limits_on_any_tick_times(period, ticks, start):
    """Wishes that jump, hold a direction for a few ticks (``repeat``) or reverse, from the
    middle of the box or next to a corner."""
    last, t, offset, left = _rest(start), 0.0, None, 0
    out = Stream(last)
    for share, wish, repeat in ticks:
        if left <= 0:
            offset, left = np.array(wish), repeat
        left -= 1
        t += share * period
        pos = last.position + offset[:3]
        quat = from_rel_rotvec(offset[None, 3:], last.quat)
        last, _ = _step(last, pos, quat, t)
        out.add(last)
    bad = out.violations()
    assert not bad, "; ".join(str(v) for v in bad[:5])


def test_a_wish_within_the_limits_passes_bit_exact():
    last, t = _rest(), 0.0
    for k in range(50):
        t += 1e-3 * (1.0 + 0.2 * np.sin(k))
        pos = np.array([[0.5 + 0.5 * (0.01 * t) ** 2 * 1e3, 0.0, 0.4]])  # gentle
        quat = from_rel_rotvec(np.array([[0.0, 0.0, 1e-4 * t]]), _rest().quat)
        nxt, g = _step(last, pos, quat, t)
        assert not g.report.changed
        assert nxt.position.tobytes() == pos.tobytes() and nxt.quat.tobytes() == quat.tobytes()
        last = nxt


def test_with_no_viable_command_an_axis_follows_its_braking_and_keeps_the_limits():
    """Drive x to the velocity limit at 1 kHz, then wish a jump: the interval is empty on some
    tick (the braking certificate is followed) and the limits hold on any later tick times."""
    last, t = _rest((0.3, 0.0, 0.4)), 0.0
    out = Stream(last)
    rng = np.random.default_rng(0)
    followed = 0
    for k in range(800):
        t += 1e-3 * rng.choice([1.0, 0.05, 1.9])
        wish = 0.05 if k < 500 else -0.05  # flat out, then reverse
        pos = last.position + np.array([[wish, 0.0, 0.0]])
        last, g = _step(last, pos, last.quat, t)
        out.add(last)
        followed += g.report.braking
    assert followed > 0 and not out.violations()


def test_a_non_finite_wish_brakes_to_rest():
    last, t = _rest(), 0.0
    out = Stream(last)
    for _ in range(100):
        t += 1e-3
        last, _ = _step(last, last.position + np.array([[0.01, 0.0, 0.0]]), last.quat, t)
        out.add(last)
    assert last.velocity[0, 0] > 0.05
    for _ in range(400):
        t += 1e-3
        last, g = _step(last, np.full((1, 3), np.nan), last.quat, t)
        out.add(last)
        assert g.report.braking and np.all(np.isfinite(last.position))
    assert abs(last.velocity[0, 0]) < 1e-9 and not out.violations()


def test_a_command_outside_the_box_never_goes_farther_out():
    """A measured pose 5 mm outside the top (contact): held there, pulled in when asked."""
    last, t = _rest((0.5, 0.0, 0.705)), 0.0
    out = Stream(last)
    for k in range(300):
        t += 1e-3
        wish = 0.01 if k < 100 else -0.01  # first farther out, then in
        nxt, _ = _step(last, last.position + np.array([[0.0, 0.0, wish]]), last.quat, t)
        assert nxt.position[0, 2] <= max(last.position[0, 2], LIM.box_hi[2])
        last = nxt
        out.add(last)
    assert last.position[0, 2] < 0.69 and not out.violations(box=False)
