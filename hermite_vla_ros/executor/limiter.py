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
passes unchanged (bit-exact); otherwise the clamped motion replaces it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hermite_vla_ros.executor.fastrot import from_rel_rotvec, rel_rotvec, rel_rotvecs_f

SHRINK = 1.0 - 1e-9
"""The limits used inside are this much tighter (absorbs floating-point round-off)."""

BOX_MARGIN_M = 1e-9
"""Braking aims this far inside the workspace box (m)."""

_GRID = 9  # candidates per refinement round of the box search
_ROUNDS = 3
_MAX_SIM_STEPS = 100_000


@dataclass(frozen=True)
class Limits:
    """Per-DOF limits, flat ``(6n,)`` each (per arm x y z roll pitch yaw), and the box.

    Attributes:
        vmax, amax, jmax: velocity, acceleration, jerk limits (m/s.., rad/s..).
        box_lo, box_hi: workspace corners (3,) m, applied to every arm's position.
    """

    vmax: np.ndarray
    amax: np.ndarray
    jmax: np.ndarray
    box_lo: np.ndarray
    box_hi: np.ndarray

    def stopping_reach(self, h: float, speed: np.ndarray | None = None) -> np.ndarray:
        """Upper bound on the distance (m, per DOF) the next step plus the braking policy
        travel from a viable state moving at ``speed`` (m/s, default the limit) at step ``h``
        (s): the box check is skipped farther from a wall. Velocity after the step is at most
        ``u = min(speed + a h, vmax)``; braking adds at most ``a^2 / j`` to it while the
        acceleration turns, over ``2 a / j + 2 h``, then decelerates at ``a``."""
        v, a, j = self.vmax, self.amax, self.jmax
        u = v if speed is None else np.minimum(np.abs(speed) + a * h, v)
        w = u + a * a / j
        return u * h + w * (2 * a / j + 2 * h) + w * w / (2 * a) + 1e-6


@dataclass
class GuardReport:
    """What :func:`guard` changed: ``clamped`` (jerk/acceleration/velocity interval bit),
    ``braked`` (the box braking bit), ``hard_clip`` (position clipped: last resort) and
    ``deviation`` (largest |commanded - desired| position m / rotation rad)."""

    clamped: bool = False
    braked: bool = False
    hard_clip: bool = False
    deviation: float = 0.0

    @property
    def changed(self) -> bool:
        return self.clamped or self.braked or self.hard_clip


def _viability_bounds(v: np.ndarray, h: float, vmax: np.ndarray, jmax: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Interval of ``a'`` (per DOF) for which ``v' = v + h a'`` is viable: ``v' + a'|a'|/(2J)``
    within ``[-vmax, vmax]``."""
    up = np.maximum(vmax - v, 0.0)
    dn = np.maximum(vmax + v, 0.0)
    hi = jmax * (np.sqrt(h * h + 2.0 * up / jmax) - h)
    lo = -jmax * (np.sqrt(h * h + 2.0 * dn / jmax) - h)
    return lo, hi


def _peak(x: np.ndarray, v: np.ndarray, a: np.ndarray, h: float, lim: tuple) -> np.ndarray:
    """Largest position reached when braking (jerk ``-J`` down to ``-A``, kept viable) from
    the post-step state ``(x, v, a)`` (arrays of one shape) at step ``h``, until moving down."""
    vmax, amax, jmax = lim
    x, v, a = x.copy(), v.copy(), a.copy()
    peak = x.copy()
    live = (v > 0) | (a > 0)
    for _ in range(_MAX_SIM_STEPS):
        if not live.any():
            break
        lo_v, _ = _viability_bounds(v, h, vmax, jmax)
        a = np.where(live, np.maximum(a - jmax * h, np.maximum(-amax, lo_v)), a)
        v = np.where(live, v + h * a, v)
        x = np.where(live, x + h * v, x)
        peak = np.maximum(peak, x)
        live = live & ((v > 0) | (a > 0))
    return peak


def _largest_viable(x: np.ndarray, v: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                    wall: np.ndarray, h: float, lim: tuple) -> np.ndarray:
    """Largest ``a'`` in ``[lo, hi]`` (per DOF, arrays (m,)) whose braking peak stays <=
    ``wall``, to within ``(hi - lo) / (_GRID - 1)^_ROUNDS``; ``lo`` (the strongest braking
    available, viable for a constant ``h``) where no grid value is."""
    m = x.size
    lim_k = tuple(np.repeat(z, _GRID) for z in lim)
    walls = np.repeat(wall, _GRID)

    def ok(cand: np.ndarray) -> np.ndarray:  # cand (m, _GRID) -> bool (m, _GRID)
        vv = v[:, None] + h * cand
        xx = x[:, None] + h * vv
        return (_peak(xx.ravel(), vv.ravel(), cand.ravel(), h, lim_k) <= walls).reshape(m, _GRID)

    best = lo.copy()
    a_lo, a_hi = lo.copy(), hi.copy()
    rows = np.arange(m)
    for _ in range(_ROUNDS):
        grid = a_lo[:, None] + (a_hi - a_lo)[:, None] * np.linspace(0.0, 1.0, _GRID)
        grid[:, 0], grid[:, -1] = a_lo, a_hi  # the ends exactly (a viable wish passes unchanged)
        good = ok(grid)
        any_good = good.any(axis=1)
        k = np.where(any_good, _GRID - 1 - np.argmax(good[:, ::-1], axis=1), 0)
        best = np.where(any_good, np.maximum(best, grid[rows, k]), best)
        if good[:, -1].all():
            break
        nxt = np.minimum(k + 1, _GRID - 1)
        a_lo, a_hi = grid[rows, k], grid[rows, nxt]
    return best


def guard_f(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
            acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray, h: float,
            lim: Limits, last_floats: tuple | None = None, want_rows: tuple | None = None
            ) -> tuple:
    """:func:`guard`, given plain-float copies of the last command (``MotionState.floats``)
    and of the wish (``PoseSample.rows``) where there are, and returning a sixth element: the
    emitted command as (position rows, quat rows, velocity (6n), acceleration (6n)) floats
    when it passed unchanged, else None."""
    fast = _pass_f(position, quat, velocity, acceleration, want_position, want_quat, h, lim,
                   last_floats, want_rows)
    if fast is not None:
        return fast
    return guard(position, quat, velocity, acceleration, want_position, want_quat, h,
                 lim) + (None,)  # (looked up at call time: the mutation tests replace it)


def guard(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
          acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray, h: float,
          lim: Limits) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, GuardReport]:
    """The command to emit ``h`` seconds after the last one.

    The executor calls :func:`guard_f`, which decides the usual case (the wish inside every
    interval, far from the walls) in plain floats (the same operations per DOF, ~4 numpy calls
    instead of ~30) and hands any other to this function.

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
    return _guard_np(position, quat, velocity, acceleration, want_position, want_quat, h, lim)


_CACHE: dict[tuple[str, int, int], tuple] = {}


def _per_limits(kind: str, lim: Limits, n: int, build):
    """``build(lim, n)``, cached per (kind, limits object, number of arms): constants that do
    not depend on the step ``h`` (it varies from tick to tick on a real clock, so nothing
    is keyed by it)."""
    key = (kind, id(lim), n)
    hit = _CACHE.get(key)
    if hit is not None and hit[0] is lim:
        return hit[1]
    value = build(lim, n)
    if len(_CACHE) > 256:
        _CACHE.clear()
    _CACHE[key] = (lim, value)
    return value


def _kin_f(lim: Limits) -> tuple[list[float], list[float], list[float]]:
    """``lim.vmax``, ``amax``, ``jmax`` times :data:`SHRINK` as float lists (cached)."""
    return _per_limits("kin", lim, 0, lambda l, _: (
        (l.vmax * SHRINK).tolist(), (l.amax * SHRINK).tolist(), (l.jmax * SHRINK).tolist()))


def _pass_f(position: np.ndarray, quat: np.ndarray, velocity: np.ndarray,
            acceleration: np.ndarray, want_position: np.ndarray, want_quat: np.ndarray,
            h: float, lim: Limits, last_floats: tuple | None = None,
            want_rows: tuple | None = None) -> tuple | None:
    """:func:`guard_f`'s result when the wish passes unchanged (every ``a'`` inside its
    interval, the box's fast path), computed in plain floats; None otherwise."""
    n = position.shape[0]
    if h <= 0 or not (position.dtype == want_position.dtype == velocity.dtype == np.float64):
        return None
    if last_floats is not None:
        p0, q0, v0, a0 = last_floats
    else:
        p0, q0 = position.tolist(), quat.tolist()
        v0, a0 = velocity.reshape(-1).tolist(), acceleration.reshape(-1).tolist()
    p1, q1 = want_rows if want_rows is not None else (want_position.tolist(), want_quat.tolist())
    walls = _walls_f(lim, n, h)
    for (x, y, z), (hx, hy, hz, lx, ly, lz, rx, ry, rz) in zip(p0, walls):
        if not (hx - x >= rx and hy - y >= ry and hz - z >= rz
                and x - lx >= rx and y - ly >= ry and z - lz >= rz):
            return None  # near a wall: the box search decides
    vmax, amax, jmax = _kin_f(lim)
    rot = rel_rotvecs_f(list(zip(q1, q0)))
    v_want: list[float] = []
    for a, b, r in zip(p0, p1, rot):
        v_want += [(y - x_) / h for x_, y in zip(a, b)]
        v_want += [w / h for w in r]
    hh = h * h
    a_want = []
    for vw, v, a, vm, am, jm in zip(v_want, v0, a0, vmax, amax, jmax):
        aw = (vw - v) / h
        hi_v = jm * (math.sqrt(hh + 2.0 * max(vm - v, 0.0) / jm) - h)
        lo_v = -jm * (math.sqrt(hh + 2.0 * max(vm + v, 0.0) / jm) - h)
        lo = max(max(a - jm * h, -am), lo_v)
        hi = max(min(min(a + jm * h, am), hi_v), lo)
        if not lo <= aw <= hi:  # clamped (or nan): the numpy path decides
            return None
        a_want.append(aw)
    return (want_position, want_quat, np.array(v_want).reshape(n, 6),
            np.array(a_want).reshape(n, 6), GuardReport(), (p1, q1, v_want, a_want))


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
