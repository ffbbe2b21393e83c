"""The seam's error arithmetic (the one implementation; plain floats, no per-sample numpy
calls): the start's error against a path, a path displaced by an error, the closed-form
``min_acceleration`` limits, and one Ruckig instance per thread (:func:`planner`).

A numpy call on a (6,) array costs far more than float arithmetic, most of all in a tick
whose caches are cold (a seam tick, which runs code the other ticks do not; figures:
docs/bench/executor_core.md), so these work on flat ``6n`` float
lists (per arm ``x y z`` m then rotation vector rad, and their derivatives); their results
equal the numpy formulations they replaced bit for bit (test/test_executor_fastpath.py).
"""
from __future__ import annotations

import math
import threading

import numpy as np
import ruckig

from hermite_vla_ros.executor.motion import MotionState, Path, floats
from hermite_vla_ros.executor.path import PoseSample, gripper_of, samples_f
from vla_contracts.rotations import from_rotvecs_f, qmul_f, rel_rotvecs_f

_CONST: dict[int, tuple[np.ndarray, list[float]]] = {}


def const_floats(x: np.ndarray) -> list[float]:
    """:func:`floats` of an array used as a constant (the executor's limit arrays, never
    changed in place), cached per array object."""
    hit = _CONST.get(id(x))
    if hit is not None and hit[0] is x:
        return hit[1]
    out = floats(x)
    if isinstance(x, np.ndarray):
        if len(_CONST) > 64:
            _CONST.clear()
        _CONST[id(x)] = (x, out)
    return out


WIDEN = 1 + 1e-9


def fill_input(inp: ruckig.InputParameter, x0: list[float], v0: list[float], a0: list[float],
               vmax: list[float], amax: list[float], jmax: list[float]) -> None:
    """Start state and limits (flat float lists, 6n): the velocity and acceleration limits
    are raised to the start's own ``|v0|``, ``|a0|`` (times ``1 + 1e-9``) where it exceeds
    them (Ruckig refuses a start outside its limits)."""
    inp.current_position = x0
    inp.current_velocity = v0
    inp.current_acceleration = a0
    inp.max_velocity = [max(m, abs(v) * WIDEN) for m, v in zip(vmax, v0)]
    inp.max_acceleration = [max(m, abs(a) * WIDEN) for m, a in zip(amax, a0)]
    inp.max_jerk = jmax


_LOCAL = threading.local()


def planner(n_dof: int) -> tuple[ruckig.Ruckig, ruckig.InputParameter]:
    """One Ruckig instance and input per thread and DOF count, reused by every seam (building
    them per seam is not free: docs/bench/executor_core.md): the target (zero, at rest) is set
    here once, every other field the seams use before each use
    (:class:`~hermite_vla_ros.executor.blend.RuckigBlend`; nothing else may change the
    target)."""
    cache = getattr(_LOCAL, "planners", None)
    if cache is None:
        cache = _LOCAL.planners = {}
    hit = cache.get(n_dof)
    if hit is None:
        inp = ruckig.InputParameter(n_dof)
        inp.target_position = [0.0] * n_dof  # every seam's target: zero error, at rest
        inp.target_velocity = [0.0] * n_dof
        inp.target_acceleration = [0.0] * n_dof
        hit = cache[n_dof] = (ruckig.Ruckig(n_dof), inp)
    return hit


def start_error(start: MotionState, path: Path, h: float,
                  start_pose: tuple[np.ndarray, np.ndarray] | None = None
                  ) -> tuple[list[float], list[float], list[float], list[float]]:
    """Error of the start state w.r.t. ``path`` at ``start.t``, flat (6n,) float lists each:
    position (chart around the path's orientation), velocity, acceleration, and the velocity
    error against the path's backward difference (zero iff the path continues the commanded
    motion exactly).

    Velocities are estimated *at* ``start.t`` to second order from finite differences with
    step ``h``: the command's backward difference plus ``h/2`` times its acceleration, the
    path's forward difference minus ``h/2`` times its forward acceleration (or the command's
    exact continuous state when it came from a planned trajectory). So a path through the
    commanded motion has (to O(h^2)) zero error and the command's velocity and acceleration
    stay continuous through the seam. Four path samples with one sin/cos call, the five
    rotation vectors with one arctan2 call, no other numpy calls."""
    s = samples_f(path, [start.t + k * h for k in (-1, 0, 1, 2)])  # each path sample once
    (ref_p, ref_q, _) = s[1]
    n = len(ref_p)
    if start_pose is not None:
        p0r, q0r = (np.asarray(x, dtype=np.float64).tolist() for x in start_pose)
    elif start.floats is not None:
        p0r, q0r = start.floats[0], start.floats[1]
    else:
        p0r, q0r = start.position.tolist(), start.quat.tolist()
    pairs = list(zip(q0r, ref_q)) + list(zip(ref_q, ref_q))
    for a, b in zip(s[:-1], s[1:]):
        pairs += list(zip(b[1], a[1]))
    rv = rel_rotvecs_f(pairs)
    e0: list[float] = []
    for arm, (pp, pr) in enumerate(zip(p0r, ref_p)):
        e0 += [a - b for a, b in zip(pp, pr)]
        e0 += [a - b for a, b in zip(rv[arm], rv[n + arm])]
    v = []  # backward differences at t0, t0 + h, t0 + 2h
    for k, (a, b) in enumerate(zip(s[:-1], s[1:])):
        row: list[float] = []
        for arm, (pa, pb) in enumerate(zip(a[0], b[0])):
            row += [(y - x) / h for x, y in zip(pa, pb)]
            row += [x / h for x in rv[(2 + k) * n + arm]]
        v.append(row)
    v_back, v_fwd = v[0], v[1]
    a_fwd = [(y - x) / h for x, y in zip(v[1], v[2])]
    vel = start.velocity_f()
    cont = start.continuous_f()
    if cont is not None:
        v_cmd, a_cmd = cont
    else:  # the command's velocity at start.t over its own last step (any tick times)
        a_cmd = start.acceleration_f()
        v_cmd = start.slope_f()
    hh = 0.5 * h
    de0 = [c - (f - hh * a) for c, f, a in zip(v_cmd, v_fwd, a_fwd)]
    dde0 = [c - a for c, a in zip(a_cmd, a_fwd)]
    return e0, de0, dde0, [x - y for x, y in zip(vel, v_back)]


def on_path_errors(start: MotionState, path: Path, h: float) -> tuple[list[float], list[float]]:
    """The pose error ``e0`` and the backward-velocity error (the first and last outputs of
    :func:`start_error`, with its arithmetic: the same values) from two path samples
    instead of four: what :func:`~hermite_vla_ros.executor.blend.continues` needs."""
    s = samples_f(path, [start.t - h, start.t])
    (ref_p, ref_q, _) = s[1]
    n = len(ref_p)
    if start.floats is not None:
        p0r, q0r = start.floats[0], start.floats[1]
    else:
        p0r, q0r = start.position.tolist(), start.quat.tolist()
    rv = rel_rotvecs_f(list(zip(q0r, ref_q)) + list(zip(ref_q, ref_q)) + list(zip(ref_q, s[0][1])))
    e0: list[float] = []
    v_back: list[float] = []
    for arm, (pp, pr) in enumerate(zip(p0r, ref_p)):
        e0 += [a - b for a, b in zip(pp, pr)]
        e0 += [a - b for a, b in zip(rv[arm], rv[n + arm])]
        v_back += [(y - x) / h for x, y in zip(s[0][0][arm], pr)]
        v_back += [x / h for x in rv[2 * n + arm]]
    return e0, [x - y for x, y in zip(start.velocity_f(), v_back)]


def add_error(path: Path, t: float, e: list[float]) -> PoseSample:
    """``path(t)`` displaced by the flat chart error ``e`` (6n floats: position m, rotation
    vector rad)."""
    pos, quat, g = samples_f(path, [t])[0]
    rows = [e[i:i + 6] for i in range(0, len(e), 6)]
    qe = from_rotvecs_f([r[3:] for r in rows])
    p = [[a + b for a, b in zip(pa, r[:3])] for pa, r in zip(pos, rows)]
    q = [qmul_f(a, b) for a, b in zip(qe, quat)]
    return PoseSample(np.array(p), np.array(q), gripper_of(path, g), rows=(p, q))


RAMP_SHARE = 0.15
"""``min_acceleration`` profile: each jerk ramp takes this share of the seam duration."""

SYNC_MARGIN = 1.0
"""``min_acceleration`` profile: factor on the closed-form limits (whose estimate of the jerk
ramps' cost ignores the start acceleration, so ~65 % of landing plans come out a little late
and take a second Ruckig call, the fallback). Measured on the sim_record bag (T=50 W=20,
none rho 9.4) at the defaults: 1.2 cuts the late plans to 7 % but raises the windowed seam
from 0.33x to 0.34x of plain concatenation's (rho 0.98 either way), so 1.0 is kept."""


def min_acceleration_limits(e0: list[float], v0: list[float], a0: list[float],
                            duration_s: float, amax: list[float], jmax: list[float]
                            ) -> tuple[list[float], list[float]]:
    """Per-DOF acceleration and jerk limits for a seam that brings the error ``(e0, v0)``
    (flat, m / m/s; rad / rad/s) to rest at zero in ``duration_s`` with the least peak
    acceleration (closed form, no search: one Ruckig call plans the seam).

    The bang-bang minimum of a double integrator: for ``sigma`` in {+1, -1} (which way the
    first phase accelerates), ``A = (y + sigma v0) / T`` with ``y = 2 sigma e0 / T +-
    sqrt(4 e0^2 / T^2 + 4 e0 v0 / T + 2 v0^2) >= 0`` (the minimum time ``(sigma v0 + y) / A``
    equal to ``T``), the smallest ``A > 0`` whose switching side ``sign(e0 + v0 |v0| / (2 A))``
    is ``sigma``. Jerk ramps of :data:`RAMP_SHARE` of ``T`` (``J = A / (RAMP_SHARE T)``)
    cost acceleration: ``A`` is raised by ``1 / (1 - 2 RAMP_SHARE)`` (times
    :data:`SYNC_MARGIN`); never below ``|a0|`` (the start's acceleration error) nor above
    ``amax``, jerk within ``jmax``. On the deviation / peak-acceleration trade-off this profile is
    near the bang-bang frontier (``max|e| * max|e''| >= v0^2 / 2`` for a pure velocity
    error), where lowering the jerk alone (``_soft_jerk``) gives triangular acceleration
    pulses with about twice the peak for the same duration.

    Flat float lists; per DOF the four ``(sigma, root)`` cases unrolled (``sigma = -1``
    negates exactly; ``sign(side) in {sigma, 0}`` is ``side >= 0`` resp. ``<= 0``, false for
    nan).
    """
    ramp_share, margin = RAMP_SHARE, SYNC_MARGIN
    T = max(float(duration_s), 1e-6)
    T2 = T ** 2
    factor = margin / (1.0 - 2.0 * ramp_share)
    rt = ramp_share * T
    acc_out, jerk_out = [], []
    inf = math.inf
    for x, v, a0_, am, jm in zip(e0, v0, a0, amax, jmax):
        disc = math.sqrt(max(4 * x * x / T2 + 4 * x * v / T + 2 * v * v, 0.0))
        p = 2.0 * x / T
        vv = v * abs(v)
        best = inf
        y = p + disc  # sigma +1, root +1
        A = (y + v) / T
        if A > 0 and y >= 0 and x + vv / (2 * A) >= 0:
            best = A
        y = p - disc  # sigma +1, root -1
        A = (y + v) / T
        if A > 0 and y >= 0 and A < best and x + vv / (2 * A) >= 0:
            best = A
        y = disc - p  # sigma -1, root +1 (-p + disc)
        A = (y - v) / T
        if A > 0 and y >= 0 and A < best and x + vv / (2 * A) <= 0:
            best = A
        y = -p - disc  # sigma -1, root -1
        A = (y - v) / T
        if A > 0 and y >= 0 and A < best and x + vv / (2 * A) <= 0:
            best = A
        best = (best if best != inf else 0.0) * factor
        floor = abs(a0_) * WIDEN
        acc = max(min(max(best, 1e-6 * am), am), floor)
        acc_out.append(acc)
        jerk_out.append(min(max(acc / rt, 1e-6 * jm), jm))
    return acc_out, jerk_out
