"""Divided-difference limit checks of one new command (plain floats, no ROS).

What an arm tracking the commands sees, on the command stamps: with the last two steps
``p``, ``q`` (``MotionState.steps``) and the new step ``h`` (s), per axis
``v = (x_k - x_{k-1}) / h``, ``a = 2 f[t_{k-2}, t_{k-1}, t_k] = (v - v_{k-1}) / H2`` and
``j = 6 f[t_{k-3}, ..., t_k] = (a - a_{k-1}) / H3`` with ``H2 = (h + p) / 2``,
``H3 = (h + p + q) / 3`` (rotation by the rotation vector of ``q_k * q_{k-1}^-1``): Newton's
divided differences, bounded by the continuous-time bounds for any sampling of a trajectory
that keeps them (``test/motion_checks.py`` checks whole streams the same way).
"""
from __future__ import annotations

from collections.abc import Sequence

from vla_contracts.rotations import rel_rotvecs_f

LIMIT_TOL = 1e-3
"""Relative slack on the checks (sampling round-off of trajectories planned at the limits)."""


def divided_differences_f(last: object, position: Sequence[Sequence[float]],
                          quat: Sequence[Sequence[float]], t: float
                          ) -> tuple[list[float], list[float], list[float]]:
    """Velocity, acceleration and jerk (flat 6n floats) of a new command (position rows m,
    xyzw rows) at ``t`` (s) after ``last`` (a ``MotionState``; ``t > last.t``)."""
    h = t - last.t
    p, q = last.steps
    p_ = h if p is None else p
    q_ = p_ if q is None else q
    H2, H3 = 0.5 * (h + p_), (h + p_ + q_) / 3.0
    if last.floats is not None:
        p0, q0 = last.floats[0], last.floats[1]
    else:
        p0, q0 = last.position.tolist(), [tuple(r) for r in last.quat.tolist()]
    v: list[float] = []
    for x1, x0, r in zip(position, p0, rel_rotvecs_f(list(zip(quat, q0)))):
        v += [(b - a) / h for a, b in zip(x0, x1)] + [w / h for w in r]
    a = [(vn - vo) / H2 for vn, vo in zip(v, last.velocity_f())]
    j = [(an - ao) / H3 for an, ao in zip(a, last.acceleration_f())]
    return v, a, j


def violations(v: Sequence[float], a: Sequence[float], j: Sequence[float],
               vmax: Sequence[float], amax: Sequence[float], jmax: Sequence[float]
               ) -> dict[str, bool]:
    """Which per-axis limits (flat 6n each) the differences exceed (or are NaN against)."""
    tol = 1 + LIMIT_TOL
    out = {}
    for name, xs, ms in (("velocity", v, vmax), ("acceleration", a, amax), ("jerk", j, jmax)):
        hit = False
        for x, m in zip(xs, ms):
            if not abs(x) <= m * tol:
                hit = True
                break
        out[name] = hit
    return out
