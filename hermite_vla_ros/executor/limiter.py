"""The final limiter: the last step every executor command passes (plain floats, no ROS).

Whatever produced a command (a chunk, any seam strategy, a transition, a stop, a hold, a
move), :func:`guard` turns it into one whose divided differences on the command stamps keep,
per axis, ``|v| <= vmax``, ``|a| <= amax`` and ``|j| <= jmax`` (translation x, y, z in m/s,
m/s^2, m/s^3; rotation: the angular velocity ``w = rotvec(q_k q_{k-1}^-1) / h`` and its
divided differences, rad/s ...), with positions inside the workspace box, **on any tick
times**: jitter, early and late ticks (up to a segment restart, see ``core.py``), any rate.
The check it is held to is ``test/motion_checks.py``; ``test/test_executor_properties.py``
and ``test/test_executor_real_clock.py`` test it.

With the last two steps ``p`` (to the last command) and ``q`` (before it) and the new step
``h`` (s), the new command's divided differences are, per axis,
``v' = (x' - x) / h``, ``a' = (v' - v) / H2`` and ``j' = (a' - a) / H3`` with
``H2 = (h + p) / 2`` and ``H3 = (h + p + q) / 3``: linear in ``a'``. Per axis the limiter
clamps the wish's ``a'`` into the interval that

1. keeps this command's ``|v'|``, ``|a'|`` and ``|j'|`` within the limits, and
2. leaves a *viable* state: the quadratic through the last three commands has at the new
   command the slope ``s = v' + h a' / 2`` and the curvature ``a'``; the jerk-limited braking
   to rest from ``(x', s, a')`` (:mod:`hermite_vla_ros.executor.braking`) keeps
   ``|v| <= vmax`` (closed form: ``s + a'|a'| / (2 jmax) <= vmax`` and its mirror) and, for
   translation, stays inside the box (an exact extent, only within braking reach of a wall;
   a command already outside is never let farther out).

A wish inside the interval passes unchanged (bit-exact). When the interval is empty on an
axis, that axis follows the braking trajectory from the last command's state (the
*certificate*) until a wish-following command is viable again. Why this holds on every later
tick, whatever the tick times: the certificate is that quadratic up to the last command,
continued by the braking trajectory: one C2 trajectory with ``|v| <= vmax``, ``|a| <= amax``
and ``|j| <= jmax`` from the third-last command on, inside the box; by the mean-value theorem
for divided differences every sampling of it keeps the limits. Condition 2 is exactly the
existence of such a certificate, so the interval of item 1 restricted by it, or the
certificate itself, always exists.

Limits are used :data:`SHRINK` tighter inside (floating-point round-off); the box walls
:data:`BOX_MARGIN_M` inside. Non-finite wishes follow the certificate.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from hermite_vla_ros.executor.braking import brake_phases, extent, reach, reach_bound, sample
from hermite_vla_ros.executor.limiter_types import (BOX_MARGIN_M, SHRINK, GuardReport, Limits,
                                                    _per_limits)
from vla_contracts.rotations import from_rotvecs_f, qmul_f, rel_rotvecs_f

__all__ = ["Guarded", "guard", "BOX_SEARCH_ITERATIONS"]

BOX_SEARCH_ITERATIONS = 30
"""At most this many regula-falsi steps for the ``a'`` whose braking just stays inside the
box (usually a few: it stops within :data:`WALL_TOL_M` of the wall)."""

WALL_TOL_M = 1e-7
"""The box search stops once the braking ends this close inside the wall (m)."""

PASSED, CLAMPED, BRAKED, CERTIFICATE = 0, 1, 2, 3
"""Per-axis outcome: the wish unchanged; ``a'`` clamped into the interval; clamped further for
the box; the certificate followed."""


class Guarded(NamedTuple):
    """The emitted command: position (n, 3) m, quat (n, 4) xyzw, its divided-difference
    velocity and acceleration (n, 6), the report, the same as plain floats (position rows,
    quat rows, velocity (6n), acceleration (6n)), the steps ``(h, p)`` (s) for the next
    call, and the per-axis certificates (flat index -> ``(t0, x0, s0, a0, phases)``) still
    followed (None: none)."""

    position: np.ndarray
    quat: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    report: GuardReport
    floats: tuple
    steps: tuple[float, float]
    brake: dict | None


def _consts(lim: Limits) -> tuple:
    """Per flat DOF ``(vm, am, jm)`` shrunk, the walls (3,) each and the braking reach per
    translation axis (cached per limits object)."""
    def build(l: Limits, _n: int) -> tuple:
        vm, am, jm = ((x * SHRINK).tolist() for x in (l.vmax, l.amax, l.jmax))
        walls_lo = (l.box_lo + BOX_MARGIN_M).tolist()
        walls_hi = (l.box_hi - BOX_MARGIN_M).tolist()
        reach_ = [reach(v, a, j) for v, a, j in zip(vm, am, jm)]
        return vm, am, jm, walls_lo, walls_hi, reach_, l.box_lo.tolist(), l.box_hi.tolist()
    return _per_limits("guard", lim, 0, build)


def guard(last: object, want_position: np.ndarray, want_quat: np.ndarray, t: float,
          lim: Limits, want_rows: tuple | None = None) -> Guarded:
    """The command to emit at ``t`` (s, > ``last.t``) for the wish ``want_position`` (n, 3)
    / ``want_quat`` (n, 4) (``want_rows``: the same as plain-float rows, optional).

    ``last`` is the last emitted command (:class:`~hermite_vla_ros.executor.blend.MotionState`:
    ``t``, position, quat, divided-difference velocity and acceleration, ``steps``,
    ``brake``, optional ``floats``).
    """
    vm, am, jm, wlo, whi, rch, box_lo, box_hi = _consts(lim)
    if last.floats is not None:
        p0, q0, v0, a0 = last.floats
    else:
        p0, q0 = last.position.tolist(), [tuple(r) for r in last.quat.tolist()]
        v0, a0 = last.velocity.reshape(-1).tolist(), last.acceleration.reshape(-1).tolist()
    if want_rows is not None:
        p1, q1 = want_rows
    else:
        p1, q1 = want_position.tolist(), [tuple(r) for r in want_quat.tolist()]
    h = t - last.t
    p, q = last.steps
    p_ = h if p is None else p
    q_ = p_ if q is None else q
    H2, H3 = 0.5 * (h + p_), (h + p_ + q_) / 3.0
    K = H2 + 0.5 * h  # slope of the quadratic at the new command: s = v + K a'
    certs = last.brake
    new_certs: dict = {}
    report = GuardReport()
    rot_w = rel_rotvecs_f(list(zip(q1, q0)))
    pos_out, quat_out, v_out, a_out = [], [], [], []
    dev = 0.0
    t_last = last.t
    for k, (x_row, w_row, r_w) in enumerate(zip(p0, p1, rot_w)):
        row, rot, passed_rot = [], [], True
        for i in range(6):
            f = 6 * k + i
            tr = i < 3
            x = x_row[i] if tr else 0.0
            d_w = (w_row[i] - x) if tr else r_w[i - 3]
            cert = certs.get(f) if certs else None
            d, code = _axis(x, d_w, v0[f], a0[f], h, H2, H3, K, vm[f], am[f], jm[f],
                            (wlo[i], whi[i], rch[f]) if tr else None)
            if code == CERTIFICATE:
                if cert is None:  # the braking from the last command's quadratic
                    s0 = v0[f] + 0.5 * (0.0 if p is None else p) * a0[f]
                    cert = (t_last, x, s0, a0[f], brake_phases(s0, a0[f], am[f], jm[f]))
                t0, x0, s0, c0, ph = cert
                now_x = sample(x0, s0, c0, ph, t - t0)[0]
                d = now_x - x if tr else now_x - sample(x0, s0, c0, ph, t_last - t0)[0]
                new_certs[f] = cert
            report.clamped |= code == CLAMPED
            report.braked |= code == BRAKED
            report.braking |= code == CERTIFICATE
            if tr:
                row.append(w_row[i] if code == PASSED else x + d)
            else:
                passed_rot &= code == PASSED
                rot.append(d)
        if passed_rot:
            qk, r_emit = q1[k], r_w
        else:
            qk = qmul_f(from_rotvecs_f([tuple(rot)])[0], q0[k])
            r_emit = rel_rotvecs_f([(qk, q0[k])])[0]
            dev = max(dev, max(abs(c) for c in rel_rotvecs_f([(qk, q1[k])])[0]))
        for i in range(3):  # the box (never farther out than it was): round-off only
            x = x_row[i]
            c = min(max(row[i], box_lo[i] if x >= box_lo[i] else x), box_hi[i] if x <= box_hi[i]
                    else x)
            if abs(c - row[i]) > 1e-12:
                report.hard_clip = True
            row[i] = c
        dev = max(dev, max(abs(c - y) for c, y in zip(row, w_row)))
        vk = [(c - x_) / h for c, x_ in zip(row, x_row)] + [w / h for w in r_emit]
        v_out += vk
        a_out += [(vn - vo) / H2 for vn, vo in zip(vk, v0[6 * k:6 * k + 6])]
        pos_out.append(row)
        quat_out.append(qk)
    report.deviation = dev
    n = len(pos_out)
    return Guarded(np.array(pos_out), np.array(quat_out), np.array(v_out).reshape(n, 6),
                   np.array(a_out).reshape(n, 6), report, (pos_out, quat_out, v_out, a_out),
                   (h, p_), new_certs or None)


def _axis(x: float, d_w: float, v: float, a: float, h: float, H2: float, H3: float, K: float,
          vm: float, am: float, jm: float, box: tuple | None) -> tuple[float, int]:
    """One axis: the emitted step ``d`` (m or rad) from ``x`` and its outcome code (module
    docstring; ``box``: (lower wall, upper wall, braking reach) for translation)."""
    v_w = d_w / h
    a_w = (v_w - v) / H2
    if not math.isfinite(a_w):
        return 0.0, CERTIFICATE
    lo = max(a - jm * H3, -am, (-vm - v) / H2)
    hi = min(a + jm * H3, am, (vm - v) / H2)
    c = a_w if lo <= a_w <= hi else (lo if a_w < lo else hi)
    s = v + K * c  # the braking's velocity peak within vmax: most ticks decide it here
    if not (s + max(c, 0.0) ** 2 / (2.0 * jm) <= vm and s - min(c, 0.0) ** 2 / (2.0 * jm) >= -vm):
        room_hi, room_lo = vm - v, vm + v  # the a' bounds of that condition (closed form)
        hi_via = 2.0 * room_hi / (K + math.sqrt(K * K + 2.0 * room_hi / jm)) if room_hi >= 0.0 \
            else room_hi / K
        lo_via = -2.0 * room_lo / (K + math.sqrt(K * K + 2.0 * room_lo / jm)) if room_lo >= 0.0 \
            else -room_lo / K
        lo, hi = max(lo, lo_via), min(hi, hi_via)
        if not lo <= hi:
            return 0.0, CERTIFICATE
        c = a_w if lo <= a_w <= hi else (lo if a_w < lo else hi)
    if c == a_w:
        d, code = d_w, PASSED
    else:
        d, code = h * (v + H2 * c), CLAMPED
    if box is None:
        return d, code
    wall_lo, wall_hi, rch = box
    x1 = x + d
    if wall_hi - x1 >= rch and x1 - wall_lo >= rch:
        return d, code  # farther from both walls than any viable braking reaches
    top, bottom = max(wall_hi, x), min(wall_lo, x)  # never farther out than it is
    v1 = (x1 - x) / h
    a1 = (v1 - v) / H2
    up, down = reach_bound(v1 + 0.5 * h * a1, a1, am, jm)
    if x1 + up <= top and x1 - down >= bottom:
        return d, code  # this braking cannot reach either wall
    c_wish = c

    def span(c_: float) -> tuple[float, float]:
        """(lowest, highest) position of the braking after the command with ``a' = c_``."""
        x_ = x1 if c_ == c_wish else x + h * (v + H2 * c_)
        v_ = (x_ - x) / h
        a_ = (v_ - v) / H2
        s_ = v_ + 0.5 * h * a_
        lo_x, hi_x, _, _ = extent(x_, s_, a_, brake_phases(s_, a_, am, jm))
        return lo_x, hi_x

    lo_x, hi_x = span(c)
    if hi_x > top:
        c = _boundary(lambda c_: span(c_)[1] - top, lo, c, hi_x - top)
    elif lo_x < bottom:
        c = _boundary(lambda c_: bottom - span(c_)[0], hi, c, bottom - lo_x)
    else:
        return d, code
    if c is None:
        return 0.0, CERTIFICATE
    lo_x, hi_x = span(c)
    if not (bottom <= lo_x and hi_x <= top):
        return 0.0, CERTIFICATE
    return h * (v + H2 * c), BRAKED


def _boundary(excess, good: float, bad: float, excess_bad: float) -> float | None:
    """The value nearest ``bad`` between ``good`` and ``bad`` where ``excess(c) <= 0`` (m past
    the wall, monotone along the segment; ``excess_bad`` its value at ``bad``), or None when
    it is positive at ``good`` too. Regula falsi with the Illinois step (a few evaluations:
    the excess is smooth in ``a'``), stopped within :data:`WALL_TOL_M` of the wall or after
    :data:`BOX_SEARCH_ITERATIONS`; the result always has ``excess <= 0``."""
    e_good = excess(good)
    if e_good > 0.0:
        return None
    e_bad, side = excess_bad, 0
    for _ in range(BOX_SEARCH_ITERATIONS):
        if e_good > -WALL_TOL_M or good == bad:
            break
        mid = good - e_good * (bad - good) / (e_bad - e_good)
        if not min(good, bad) < mid < max(good, bad):
            mid = 0.5 * (good + bad)
        e_mid = excess(mid)
        if e_mid <= 0.0:
            good, e_good = mid, e_mid
            if side == -1:
                e_bad *= 0.5  # Illinois: the stale end's weight halves
            side = -1
        else:
            bad, e_bad = mid, e_mid
            if side == 1:
                e_good *= 0.5
            side = 1
    return good
