"""The final limiter: the last step every executor command passes (numpy only, no ROS).

Whatever produced a command (a chunk, any seam strategy, a transition, a stop, a hold, a
move), :func:`guard` turns it into one that satisfies, per axis, on the command stream's own
backward differences at the step ``h`` (what a robot tracking the commands sees,
:mod:`hermite_vla_ros.executor.limits`):

- ``|v| <= vmax``, ``|a| <= amax``, ``|j| <= jmax`` for translation (x, y, z in m/s, m/s^2,
  m/s^3) and rotation (angular velocity ``w = rotvec(q_k q_{k-1}^-1) / h`` and its
  differences, rad/s, rad/s^2, rad/s^3), for every ``h > 0`` (control rate, jitter);
- positions inside the workspace box, reached at rest (it brakes before the edge).

Guarantee (the property tests in ``test/test_executor_properties.py`` check it at every tick):
starting from rest, every command satisfies the limits to within floating-point round-off
(relative ``1e-9`` shrink inside, checked to ``1e-6`` relative + ``1e-9`` absolute); the box
holds by braking for a constant ``h``; should a change of ``h`` leave no braking within the
limits, the position is clipped (``hard_clip``, reported as an error) -- never seen in the
tests.

How: per axis the command's next acceleration ``a' = a + h j`` is clamped to the interval
allowed by the jerk, acceleration and velocity limits *and* the viability condition
``|v' + a'|a'| / (2 jmax)| <= vmax`` (the velocity can still be brought to a constant with
``|j| <= jmax`` without crossing ``vmax``). That set is invariant for every step size: the
braking jerk keeps it, so the interval is never empty. Near a box wall ``a'`` is further
limited to values from which the braking policy (jerk ``-jmax`` down to ``-amax``) stops
before the wall (a short forward simulation at the same ``h``). A command inside all intervals
passes unchanged (bit-exact); otherwise the clamped motion replaces it. All of it runs in
plain floats (:func:`_decide_f`, :func:`_limit_f`; the box braking in
:mod:`hermite_vla_ros.executor.box_brake_f`) with the operations of the numpy formulation
(:func:`_guard_np`, used for non-finite input), so both give the same bits.
"""
from __future__ import annotations

import math

import numpy as np

from hermite_vla_ros.executor.box_brake_f import brake_for_box_f, mn, mx, near_dofs, reach_coef
from hermite_vla_ros.executor.box_brake_f import largest_viable_np as _largest_viable
from hermite_vla_ros.executor.box_brake_f import viability_bounds as _viability_bounds
from hermite_vla_ros.executor.fastrot import (from_rel_rotvec, from_rotvecs_f, qmul_f, rel_rotvec,
                                              rel_rotvecs_f)
from hermite_vla_ros.executor.limiter_types import (  # noqa: F401 (_CACHE: read by the tests)
    BOX_MARGIN_M, SHRINK, GuardReport, Limits, _CACHE, _per_limits)

def guard_f(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
            acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray, h: float,
            lim: Limits, last_floats: tuple | None = None, want_rows: tuple | None = None
            ) -> tuple:
    """:func:`guard`, given plain-float copies of the last command (``MotionState.floats``)
    and of the wish (``PoseSample.rows``) where there are, and returning a sixth element: the
    emitted command as (position rows, quat rows, velocity (6n), acceleration (6n)) floats
    when it passed unchanged, else None."""
    got, r = _floats_decided(position, quat, velocity, acceleration, want_position, want_quat,
                             h, lim, last_floats, want_rows)
    if r is not None and not (r[4] or r[5]):
        return _passed(want_position, want_quat, got, r)
    _PENDING.append((position, quat, velocity, acceleration, want_position, want_quat, h,
                     lim, got, r))  # what guard's float path would compute again
    try:
        return guard(position, quat, velocity, acceleration, want_position, want_quat, h,
                     lim) + (None,)  # (looked up at call time: the mutation tests replace it)
    finally:
        _PENDING.clear()


_PENDING: list[tuple] = []
"""At most one entry: guard_f's float inputs and :func:`_decide_f` result for the
:func:`guard` call it makes (identified by its arguments' identity; cleared when that call
returns)."""


def guard(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
          acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray, h: float,
          lim: Limits) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, GuardReport]:
    """The command to emit ``h`` seconds after the last one.

    The executor calls :func:`guard_f`, which decides the usual case (the wish inside every
    interval and, near a wall, braking inside the box) in plain floats (the same operations
    per DOF, ~4 numpy calls instead of ~30) and hands any other to this function, which
    computes it in floats too (:func:`_limit_f`) unless a value is not finite (numpy).

    Args:
        position, quat: last emitted command (n, 3) m / (n, 4) xyzw.
        velocity, acceleration: its backward differences (n, 6) (linear, angular).
        want_position, want_quat: the command the executor would like to emit.
        h: step since the last command (s, > 0).
        lim: limits and box.

    Returns:
        (position, quat, velocity, acceleration, report): ``want_*`` themselves when they
        satisfy every interval, else the limited command; with the emitted command's backward
        differences (n, 6) (:func:`hermite_vla_ros.executor.limits.finite_differences`).
    """
    got = _limit_f(position, quat, velocity, acceleration, want_position, want_quat, h, lim)
    if got is not None:
        return got
    return _guard_np(position, quat, velocity, acceleration, want_position, want_quat, h, lim)


def _kin_f(lim: Limits) -> tuple[list[float], list[float], list[float]]:
    """``lim.vmax``, ``amax``, ``jmax`` times :data:`SHRINK` as float lists (cached)."""
    return _per_limits("kin", lim, 0, lambda l, _: (
        (l.vmax * SHRINK).tolist(), (l.amax * SHRINK).tolist(), (l.jmax * SHRINK).tolist()))


def _pass_f(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
            acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray,
            h: float, lim: Limits, last_floats: tuple | None = None,
            want_rows: tuple | None = None) -> tuple | None:
    """:func:`guard_f`'s result when the wish passes unchanged (every ``a'`` inside its
    interval and, near a wall, braking from it stays inside the box), else None."""
    got, r = _floats_decided(position, quat, velocity, acceleration, want_position, want_quat,
                             h, lim, last_floats, want_rows)
    return None if r is None or r[4] or r[5] else _passed(want_position, want_quat, got, r)


def _floats_decided(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
                    acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray,
                    h: float, lim: Limits, last_floats: tuple | None = None,
                    want_rows: tuple | None = None) -> tuple[tuple | None, tuple | None]:
    """(:func:`_floats_in`, :func:`_decide_f` on them): either None where floats do not
    decide."""
    got = _floats_in(position, quat, velocity, acceleration, want_position, want_quat, h,
                     last_floats, want_rows)
    return got, (_decide_f(*got, h, lim) if got is not None else None)


def _passed(want_position: np.ndarray, want_quat: np.ndarray, got: tuple, r: tuple) -> tuple:
    """guard_f's result for a wish that passes (``got``: :func:`_floats_in`, ``r``:
    :func:`_decide_f`)."""
    n, (p1, q1), (v_want, a_want) = len(got[0]), got[4:], r[:2]
    return (want_position, want_quat, np.array(v_want).reshape(n, 6),
            np.array(a_want).reshape(n, 6), GuardReport(), (p1, q1, v_want, a_want))


def _floats_in(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
               acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray,
               h: float, last_floats: tuple | None = None, want_rows: tuple | None = None
               ) -> tuple | None:
    """(p0, q0, v0, a0, p1, q1): the last command (rows, flat 6n) and the wish (rows) as
    plain floats; None where the float paths do not apply (``h <= 0``, not float64)."""
    if h <= 0 or not (position.dtype == want_position.dtype == velocity.dtype == np.float64):
        return None
    if last_floats is not None:
        p0, q0, v0, a0 = last_floats
    else:
        p0, q0 = position.tolist(), quat.tolist()
        v0, a0 = velocity.reshape(-1).tolist(), acceleration.reshape(-1).tolist()
    p1, q1 = want_rows if want_rows is not None else (want_position.tolist(), want_quat.tolist())
    return p0, q0, v0, a0, p1, q1


def _decide_f(p0: list, q0: list, v0: list, a0: list, p1: list, q1: list, h: float,
              lim: Limits) -> tuple | None:
    """:func:`_guard_np`'s intervals and box braking in plain floats (the same operations;
    ties of ``np.maximum`` / ``np.minimum`` as numpy breaks them): ``(v_want, a_want, rot,
    a_new, clamped, braked)`` (flat 6n lists; ``rot`` the wish's rotation vectors per arm), or
    None where a value is not finite (numpy decides)."""
    n = len(p0)
    walls = _walls_f(lim, n, h)
    near = None
    for (x, y, z), (hx, hy, hz, lx, ly, lz, rx, ry, rz) in zip(p0, walls):
        if not (hx - x >= rx and hy - y >= ry and hz - z >= rz
                and x - lx >= rx and y - ly >= ry and z - lz >= rz):
            near = near_dofs(p0, walls, v0, h, _reach_coef(lim, n))  # the exact reach
            if near is None:
                return None
            break
    kin = vmax, amax, jmax = _kin_f(lim)
    rot = rel_rotvecs_f(list(zip(q1, q0)))
    v_want: list[float] = []
    for a, b, r in zip(p0, p1, rot):
        v_want += [(y - x_) / h for x_, y in zip(a, b)]
        v_want += [w / h for w in r]
    hh = h * h
    a_want, los, his = [], [], []
    inside = True
    for vw, v, a, vm, am, jm in zip(v_want, v0, a0, vmax, amax, jmax):
        aw = (vw - v) / h
        hi_v = jm * (math.sqrt(hh + 2.0 * max(vm - v, 0.0) / jm) - h)
        lo_v = -jm * (math.sqrt(hh + 2.0 * max(vm + v, 0.0) / jm) - h)
        lo = a - jm * h
        lo = lo if lo > -am else -am
        lo = lo if lo > lo_v else lo_v
        hi = a + jm * h
        hi = hi if hi < am else am
        hi = hi if hi < hi_v else hi_v
        hi = hi if hi > lo else lo
        if not lo <= aw <= hi:  # clamped (or nan)
            inside = False
        a_want.append(aw)
        los.append(lo)
        his.append(hi)
    if not math.isfinite(h + sum(a_want) + sum(los) + sum(his)):
        return None
    a_new = a_want if inside else [mn(mx(w, lo), hi) for w, lo, hi in zip(a_want, los, his)]
    clamped = a_new != a_want
    out = brake_for_box_f(near, v0, a_new, los, his, h, kin) if near else a_new
    if out is None:
        return None
    return v_want, a_want, rot, out, clamped, out != a_new


def _limit_f(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
             acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray,
             h: float, lim: Limits) -> tuple | None:
    """:func:`_guard_np`'s result in plain floats (the same operations), or None where numpy
    decides (a value not finite, a position exactly 0: ``np.clip``'s signed zeros)."""
    args = (position, quat, velocity, acceleration, want_position, want_quat, h, lim)
    if _PENDING and all(a is b for a, b in zip(_PENDING[0], args)):
        got, r = _PENDING[0][8:]  # guard_f's, for this very call
    else:
        got, r = _floats_decided(*args)
    if r is None:
        return None
    p0, q0, v0, _, p1, q1 = got
    n = len(p0)
    v_want, a_want, rot, a_new, clamped, braked = r
    if not (clamped or braked):
        return (want_position, want_quat, np.array(v_want).reshape(n, 6),
                np.array(a_want).reshape(n, 6), GuardReport())
    box_lo, box_hi = _per_limits("boxf", lim, 0, lambda l, _: (l.box_lo.tolist(),
                                                               l.box_hi.tolist()))
    pos, quats, v = [], [], []
    hard = False
    for k in range(n):
        vn = [b + h * c for b, c in zip(v0[6 * k:6 * k + 6], a_new[6 * k:6 * k + 6])]
        row = []
        for x_, u, lo, hi in zip(p0[k], vn, box_lo, box_hi):
            p = x_ + h * u
            if p == 0.0:
                return None
            c = p if p > lo else lo  # np.clip: min(max(p, lo), hi)
            c = c if c < hi else hi
            hard = hard or abs(c - p) > 1e-12
            row.append(c)
        if vn[3:] != v_want[6 * k + 3:6 * k + 6]:
            qk = qmul_f(from_rotvecs_f([tuple(h * u for u in vn[3:])])[0], q0[k])
            rk = rel_rotvecs_f([(qk, q0[k])])[0]
        else:
            qk, rk = q1[k], rot[k]
        pos.append(row)
        quats.append(qk)
        v += [(c - x_) / h for c, x_ in zip(row, p0[k])] + [w / h for w in rk]
    dev = max(max(abs(c - y) for row, want in zip(pos, p1) for c, y in zip(row, want)),
              max(abs(w) for r_ in rel_rotvecs_f(list(zip(quats, q1))) for w in r_))
    report = GuardReport(clamped=clamped, braked=braked, hard_clip=hard, deviation=dev)
    return (np.array(pos), np.array(quats), np.array(v).reshape(n, 6),
            np.array([(c - b) / h for c, b in zip(v, v0)]).reshape(n, 6), report)


def _walls_f(lim: Limits, n: int, h: float) -> list[tuple[float, ...]]:
    """Per arm the fast-path constants of :func:`_brake_for_box` as floats at the step ``h``
    (s): (upper walls, lower walls, reach) x (x, y, z). The reach is
    :meth:`Limits.stopping_reach` at the velocity limit, computed here with the same
    floating-point operations (so the same values); the rest is cached."""
    rows = []
    for walls, coef in _per_limits("walls", lim, n, _wall_rows):
        reach = tuple(u * h + w * (k1 + 2 * h) + k2 + 1e-6 for u, w, k1, k2 in coef)
        rows.append(walls + reach)
    return rows


def _wall_rows(lim: Limits, n: int) -> list[tuple[tuple[float, ...], tuple]]:
    """Per arm: (upper walls + lower walls (6 floats), per translation DOF the terms of
    :meth:`Limits.stopping_reach` at the velocity limit ``(v, w, 2 a / j, w^2 / (2 a))``)."""
    tr, wall_hi, wall_lo = _box_walls(lim, n)
    hi, lo = wall_hi.tolist(), wall_lo.tolist()
    v, a, j = lim.vmax[tr].tolist(), lim.amax[tr].tolist(), lim.jmax[tr].tolist()
    coef = []
    for u, aa, jj in zip(v, a, j):
        w = u + aa * aa / jj
        coef.append((u, w, 2 * aa / jj, w * w / (2 * aa)))
    return [(tuple(hi[3 * k:3 * k + 3] + lo[3 * k:3 * k + 3]), tuple(coef[3 * k:3 * k + 3]))
            for k in range(n)]


def _reach_coef(lim: Limits, n: int) -> list:
    """:func:`~hermite_vla_ros.executor.box_brake_f.reach_coef` of ``lim`` (cached)."""
    return _per_limits("reach", lim, n, lambda l, k: reach_coef(l.vmax, l.amax, l.jmax, k))


def _guard_np(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
              acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray,
              h: float, lim: Limits) -> tuple:
    """:func:`guard` in numpy (every case)."""
    n = position.shape[0]
    vmax, amax, jmax = lim.vmax * SHRINK, lim.amax * SHRINK, lim.jmax * SHRINK
    v0, a0 = velocity.reshape(-1), acceleration.reshape(-1)
    v_want = np.concatenate([(want_position - position) / h, rel_rotvec(want_quat, quat) / h],
                            axis=-1)
    a_want = ((v_want - velocity) / h).reshape(-1)
    lo_v, hi_v = _viability_bounds(v0, h, vmax, jmax)
    lo = np.maximum(np.maximum(a0 - jmax * h, -amax), lo_v)
    hi = np.minimum(np.minimum(a0 + jmax * h, amax), hi_v)
    hi = np.maximum(hi, lo)  # round-off only: the interval holds the braking value
    a_new = np.minimum(np.maximum(a_want, lo), hi)  # np.clip without its wrapper
    report = GuardReport(clamped=bool((a_new != a_want).any()))
    a_new = _brake_for_box(position, v0, a_new, lo, hi, h, lim, (vmax, amax, jmax), report)
    if not report.changed:
        return want_position, want_quat, v_want, a_want.reshape(n, 6), report
    v_new = (v0 + h * a_new).reshape(n, 6)
    p = position + h * v_new[:, :3]
    changed_rot = np.any(v_new[:, 3:] != v_want[:, 3:], axis=-1, keepdims=True)
    q = np.where(changed_rot, from_rel_rotvec(h * v_new[:, 3:], quat), want_quat)
    clipped = np.clip(p, lim.box_lo, lim.box_hi)
    report.hard_clip = bool(np.any(np.abs(clipped - p) > 1e-12))
    report.deviation = float(max(np.abs(clipped - want_position).max(),
                                 np.abs(rel_rotvec(q, want_quat)).max()))
    v = np.concatenate([(clipped - position) / h, rel_rotvec(q, quat) / h], axis=-1)
    return clipped, q, v, (v - velocity) / h, report


def _box_walls(lim: Limits, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Translation mask of the flat (6n,) layout and the walls (3n,) the braking aims at,
    :data:`BOX_MARGIN_M` inside the box (cached)."""
    return _per_limits("box", lim, n, lambda l, k: (
        (np.arange(6 * k) % 6) < 3, np.tile(l.box_hi, k) - BOX_MARGIN_M,
        np.tile(l.box_lo, k) + BOX_MARGIN_M))


def _brake_for_box(position: np.ndarray, v0: np.ndarray, a_new: np.ndarray, lo: np.ndarray,
                   hi: np.ndarray, h: float, lim: Limits, kin: tuple,
                   report: GuardReport) -> np.ndarray:
    """Limit the translation DOFs' ``a_new`` (within ``[lo, hi]``) near a wall so that
    braking stops inside the box (the lower wall is the upper one seen from ``-x``)."""
    n = position.shape[0]
    tr, wall_hi, wall_lo = _box_walls(lim, n)
    # the reach at the velocity limit: an upper bound of the reach from any viable state
    reach_max = lim.stopping_reach(h)[tr]
    x = position.reshape(-1)
    if (wall_hi - x >= reach_max).all() and (x - wall_lo >= reach_max).all():
        return a_new  # farther from every wall than any viable state can reach (fast path)
    reach = lim.stopping_reach(h, v0)[tr]
    hi_side = np.flatnonzero(wall_hi - x < reach)
    lo_side = np.flatnonzero(x - wall_lo < reach)
    if hi_side.size == 0 and lo_side.size == 0:
        return a_new
    dof = np.flatnonzero(tr)
    out = a_new.copy()
    vmax, amax, jmax = kin
    if hi_side.size:
        i = dof[hi_side]
        out[i] = _largest_viable(x[hi_side], v0[i], lo[i], out[i], wall_hi[hi_side], h,
                                 (vmax[i], amax[i], jmax[i]))
    if lo_side.size:
        i = dof[lo_side]
        out[i] = -_largest_viable(-x[lo_side], -v0[i], -hi[i], -out[i], -wall_lo[lo_side], h,
                                  (vmax[i], amax[i], jmax[i]))
    report.braked = bool(np.any(out != a_new))
    return out
