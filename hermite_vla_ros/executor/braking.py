"""Jerk-limited braking to rest of one degree of freedom, in continuous time (plain floats).

The final limiter's certificate (:mod:`hermite_vla_ros.executor.limiter`): from a state
``(x, v, a)`` (m, m/s, m/s^2; or rad, rad/s, rad/s^2) with ``|a| <= A``, the time-optimal
trajectory to ``v = a = 0`` under ``|a| <= A`` and ``|j| <= J``: at most three phases of
constant jerk (to the braking acceleration, hold it, back to zero), the profile of Ruckig's
velocity interface with a target at rest (``test/test_braking.py`` checks the two against
each other). A state is *viable* when this trajectory keeps ``|v| <= V`` and stays inside the
workspace walls; sampled at any instants, its divided differences then keep every limit.

Written here rather than taken from Ruckig because the limiter evaluates it per degree of
freedom several times a tick at up to 1 kHz (a Ruckig call costs about ten times these
closed forms: docs/bench/executor_core.md) and needs the extremes within each phase.
"""
from __future__ import annotations

import math

Phases = tuple[tuple[float, float], ...]
"""``(jerk, duration)`` pairs (m/s^3, s), applied one after the other."""


def brake_phases(v: float, a: float, amax: float, jmax: float) -> Phases:
    """The time-optimal stop from velocity ``v`` and acceleration ``a`` (``|a| <= amax``)
    under ``|a| <= amax`` and ``|j| <= jmax``, as ``(jerk, duration)`` phases."""
    vz = v + a * abs(a) / (2.0 * jmax)  # the velocity once ``a`` is brought to zero at once
    if vz == 0.0:
        return ((-math.copysign(jmax, a), abs(a) / jmax),) if a != 0.0 else ()
    s = 1.0 if vz > 0.0 else -1.0  # mirrored so that the stop decelerates
    v1, a1 = s * v, s * a
    peak = math.sqrt(max(0.5 * a1 * a1 + jmax * v1, 0.0))
    if peak <= amax:
        return ((-s * jmax, max(a1 + peak, 0.0) / jmax), (s * jmax, peak / jmax))
    hold = (v1 + (a1 * a1 - 2.0 * amax * amax) / (2.0 * jmax)) / amax
    return ((-s * jmax, max(a1 + amax, 0.0) / jmax), (0.0, max(hold, 0.0)),
            (s * jmax, amax / jmax))


def advance(x: float, v: float, a: float, j: float, tau: float) -> tuple[float, float, float]:
    """State after ``tau`` seconds of constant jerk ``j``."""
    return (x + tau * (v + tau * (0.5 * a + tau * j / 6.0)), v + tau * (a + 0.5 * j * tau),
            a + j * tau)


def sample(x: float, v: float, a: float, phases: Phases, tau: float
           ) -> tuple[float, float, float]:
    """The braking trajectory from ``(x, v, a)`` at ``tau`` s after its start (at rest at its
    end position afterwards)."""
    for j, d in phases:
        if tau <= d:
            return advance(x, v, a, j, tau)
        x, v, a = advance(x, v, a, j, d)
        tau -= d
    return x, 0.0, 0.0


def extent(x: float, v: float, a: float, phases: Phases) -> tuple[float, float, float, float]:
    """``(x_min, x_max, v_min, v_max)`` over the braking trajectory from ``(x, v, a)``: the
    phase ends and, inside each phase, where velocity (for the position) or acceleration (for
    the velocity) crosses zero."""
    lo = hi = x
    vlo = vhi = v
    for j, d in phases:
        for tau in _roots(0.5 * j, a, v, d):  # v(tau) = 0: a position extreme
            px = advance(x, v, a, j, tau)[0]
            lo, hi = min(lo, px), max(hi, px)
        if j != 0.0 and 0.0 < -a / j < d:  # a(tau) = 0: a velocity extreme
            pv = advance(x, v, a, j, -a / j)[1]
            vlo, vhi = min(vlo, pv), max(vhi, pv)
        x, v, a = advance(x, v, a, j, d)
        lo, hi, vlo, vhi = min(lo, x), max(hi, x), min(vlo, v), max(vhi, v)
    return lo, hi, vlo, vhi


def _roots(c2: float, c1: float, c0: float, d: float) -> list[float]:
    """Roots of ``c2 t^2 + c1 t + c0`` strictly inside ``(0, d)``."""
    if c2 == 0.0:
        return [-c0 / c1] if c1 != 0.0 and 0.0 < -c0 / c1 < d else []
    disc = c1 * c1 - 4.0 * c2 * c0
    if disc < 0.0:
        return []
    r = math.sqrt(disc)
    q = -0.5 * (c1 + math.copysign(r, c1))  # numerically stable pair
    out = [q / c2] + ([c0 / q] if q != 0.0 else [])
    return [t for t in out if 0.0 < t < d]


def reach_bound(v: float, a: float, amax: float, jmax: float) -> tuple[float, float]:
    """Closed-form bounds (m) on how far the braking from ``(v, a)`` goes up and down: with
    ``U`` the largest speed it reaches that way (``v + a|a| / (2 jmax)``, clipped at 0), at
    most ``2 amax U / jmax`` while the acceleration turns, ``U^2 / (2 amax)`` while it
    decelerates and ``amax^3 / (2 jmax^2)`` in the last ramp (without a constant phase, ``3
    amax U / jmax``, which the same sum bounds). Cheaper than :func:`extent`, for ruling a
    wall out."""
    up = max(v + max(a, 0.0) ** 2 / (2.0 * jmax), 0.0)
    down = max(-v + max(-a, 0.0) ** 2 / (2.0 * jmax), 0.0)
    ramp = amax ** 3 / (2.0 * jmax * jmax)
    k, half = 2.0 * amax / jmax, 0.5 / amax
    return (up * k + up * up * half + ramp) * (1.0 + 1e-9) + 1e-12, \
        (down * k + down * down * half + ramp) * (1.0 + 1e-9) + 1e-12


def reach(vmax: float, amax: float, jmax: float) -> float:
    """An upper bound (m) on how far the braking from any state with ``|v| <= vmax`` and
    ``|a| <= amax`` travels: the extent from ``(v, a) = (vmax, amax)``, which bounds every
    other (the stop lengthens with the speed and the acceleration along it)."""
    lo, hi, _, _ = extent(0.0, vmax, amax, brake_phases(vmax, amax, amax, jmax))
    return max(hi, -lo) * (1.0 + 1e-9) + 1e-9
