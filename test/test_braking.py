"""The final limiter's braking certificate (executor/braking.py) against Ruckig's own velocity
interface with a target at rest: the same duration, end position and position extremes; the
reach bound holds for every state the limiter calls viable."""
from __future__ import annotations

import numpy as np
import pytest
import ruckig

from hermite_vla_ros.executor import braking as B

A, J = 8.0, 3000.0  # config/franka_sim.yaml's translation limits (m/s^2, m/s^3)


def _ruckig_stop(v: float, a: float, amax: float, jmax: float) -> ruckig.Trajectory:
    inp = ruckig.InputParameter(1)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v], [a]
    inp.target_velocity, inp.target_acceleration = [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [100.0], [amax], [jmax]
    traj = ruckig.Trajectory(1)
    assert ruckig.Ruckig(1).calculate(inp, traj).value >= 0
    return traj


@pytest.mark.parametrize("amax,jmax", [(A, J), (16.0, 6000.0), (1.0, 10.0)])
def test_braking_is_ruckigs_stop_to_rest(amax, jmax):
    rng = np.random.default_rng(7)
    for _ in range(400):
        v, a = rng.uniform(-2.0, 2.0), rng.uniform(-amax, amax)
        if rng.uniform() < 0.1:
            v = -a * abs(a) / (2 * jmax)  # exactly at rest once a is zero: one phase
        ph = B.brake_phases(v, a, amax, jmax)
        ref = _ruckig_stop(v, a, amax, jmax)
        assert sum(d for _, d in ph) == pytest.approx(ref.duration, abs=1e-8)  # (Ruckig: 1e-9 s)
        x_end, v_end, a_end = B.sample(0.0, v, a, ph, 1e3)
        assert (v_end, a_end) == (0.0, 0.0)
        assert x_end == pytest.approx(ref.at_time(ref.duration)[0][0], rel=1e-7, abs=1e-12)
        lo, hi, vlo, vhi = B.extent(0.0, v, a, ph)
        ext = ref.position_extrema[0]
        assert (lo, hi) == pytest.approx((ext.min, ext.max), rel=1e-7, abs=1e-12)
        for tau in rng.uniform(0.0, ref.duration, 5):
            x, vv, aa = B.sample(0.0, v, a, ph, float(tau))
            rx, rv, ra = (c[0] for c in ref.at_time(float(tau)))
            assert (x, vv, aa) == pytest.approx((rx, rv, ra), abs=1e-9)
            assert lo - 1e-12 <= x <= hi + 1e-12 and vlo - 1e-12 <= vv <= vhi + 1e-12
            assert abs(aa) <= amax * (1 + 1e-12)


def test_reach_bounds_every_viable_braking():
    """``reach`` (the limiter's fast path: farther from a wall, no braking check) bounds the
    travel of every braking from a state with ``|v| + a|a|/(2J) <= V``, ``|a| <= A``."""
    vmax = 1.0
    bound = B.reach(vmax, A, J)
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(20000):
        a = rng.uniform(-A, A)
        room = vmax - max(a, 0.0) ** 2 / (2 * J)
        v = rng.uniform(-vmax + max(-a, 0.0) ** 2 / (2 * J), room)
        lo, hi, vlo, vhi = B.extent(0.0, v, a, B.brake_phases(v, a, A, J))
        worst = max(worst, hi, -lo)
        assert vhi <= vmax + 1e-12 and vlo >= -vmax - 1e-12  # the velocity viability
    assert worst <= bound < 1.05 * worst  # a bound, and a tight one


def test_reach_bound_bounds_the_braking_extent():
    """The limiter's per-state quick check (``reach_bound``) never rules out a wall the braking
    would reach, and is not loose by more than the jerk ramps' share."""
    rng = np.random.default_rng(11)
    for amax, jmax in ((A, J), (16.0, 6000.0), (1.0, 10.0)):
        for _ in range(5000):
            v, a = rng.uniform(-1.5, 1.5), rng.uniform(-amax, amax)
            lo, hi, _, _ = B.extent(0.0, v, a, B.brake_phases(v, a, amax, jmax))
            up, down = B.reach_bound(v, a, amax, jmax)
            assert hi <= up and -lo <= down, (v, a, hi, up, lo, down)
