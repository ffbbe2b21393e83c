"""Seam transitions and stops in a local 6-D chart per arm (numpy + ruckig, no ROS).

Chart: per arm ``x = (px, py, pz, rx, ry, rz)``: position (m) and the rotation vector ``r``
(rad) with ``q = exp(r) * q_ref`` around the orientation ``q_ref`` at the transition start;
chart velocity ``(linear m/s, angular rad/s)``. Rotations during a seam are small, so the
chart's velocity equals the base-frame angular velocity to second order.

Seam transitions are planned in *error space*: command = new path + e(t), e going from the
start's error (position, velocity, acceleration w.r.t. the new path) to zero.

- :class:`RuckigBlend`: Ruckig (community features only, never intermediate waypoints) drives
  the error to rest ``blend_steps`` later using ``minimum_duration``. Jerk is lowered per axis
  to the least value that still finishes in time (bisection on
  ``independent_min_durations``), so the seam is a smooth S-curve, not a full-jerk
  bang-bang; the configured limits can only make it longer.
- ``HermiteBlend`` (:mod:`hermite_vla_ros.executor.seams.hermite`) builds on the same error
  (:mod:`hermite_vla_ros.executor.seam_error`).
Stops and moves to a pose live in :mod:`hermite_vla_ros.executor.stops`.
Constructors raise :class:`BlendError` when Ruckig fails; callers then stop or hold.
"""
from __future__ import annotations

import numpy as np
import ruckig

from hermite_vla_ros.executor.motion import MotionState, Path, floats
from hermite_vla_ros.executor.path import PoseSample, velocity_f
from hermite_vla_ros.executor.seam_error import (WIDEN, add_error, const_floats, fill_input,
                                                 min_acceleration_limits, on_path_errors,
                                                 planner, start_error)
from vla_contracts.rotations import from_rotvecs_f, qmul_f, rel_rotvecs_f


PATH_SHARE = 0.9
"""Fraction of the acceleration/jerk limits a seam transition's error trajectory may use
(acceleration: minus the path's own acceleration at the start); the rest is left for the
path it lands on (command = path + error)."""


class BlendError(RuntimeError):
    """Ruckig returned an error or a negative result for a transition."""




def to_chart(position: np.ndarray, quat: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Pose (n, 3) / (n, 4) -> flat chart vector (6n,) around ``q_ref``."""
    rv = rel_rotvecs_f(list(zip(np.asarray(quat, dtype=np.float64).tolist(),
                                np.asarray(q_ref, dtype=np.float64).tolist())))
    return np.concatenate([position, np.array(rv).reshape(-1, 3)], axis=-1).reshape(-1)


def from_chart(x: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Flat chart vector (6n,) -> position (n, 3), quat (n, 4)."""
    x = np.asarray(x, dtype=np.float64).reshape(-1, 6)
    qs = from_rotvecs_f(x[:, 3:].tolist())
    return x[:, :3].copy(), np.array([qmul_f(a, b) for a, b in
                                      zip(qs, np.asarray(q_ref, dtype=np.float64).tolist())])


def ruckig_input(n_dof: int, x0, v0, a0, vmax, amax, jmax) -> ruckig.InputParameter:
    """A new Ruckig input from ``x0, v0, a0`` (6n,) with the limits widened to the start
    (stops and moves; the seams fill one reused input, :func:`fill_input`)."""
    inp = ruckig.InputParameter(n_dof)
    fill_input(inp, floats(x0), floats(v0), floats(a0), floats(vmax), floats(amax),
               floats(jmax))
    return inp


def plan_ruckig(otg: ruckig.Ruckig, inp: ruckig.InputParameter, what: str) -> ruckig.Trajectory:
    traj = ruckig.Trajectory(inp.degrees_of_freedom)
    try:
        result = otg.calculate(inp, traj)
    except (ruckig.RuckigError, ValueError) as exc:  # ValueError: result code unknown to the enum
        raise BlendError(f"ruckig failed to plan the {what}: {exc}") from None
    if result.value < 0:
        raise BlendError(f"ruckig failed to plan the {what}: {result}")
    return traj


def continues(start: MotionState, path: Path, h: float, tol: float = 1e-9) -> bool:
    """True when ``path`` passes through the last commanded pose with the same (finite-
    difference) velocity: the new chunk continues the motion exactly and needs no seam."""
    e0, dv = on_path_errors(start, path, h)
    return all(abs(x) < tol for x in e0) and all(abs(x) * h < tol for x in dv)


LATE_SHARE = 0.1
"""``min_acceleration`` profile: a plan up to this share longer than ``blend_steps`` is kept
(re-planning it would cost a second Ruckig call on the seam tick)."""


class RuckigBlend:
    """Jerk-limited transition from ``start`` onto ``path``, arriving ``duration_s`` later.

    Planned in error space: the command is ``path(t) + e(t)`` with ``e`` a Ruckig trajectory
    from the start's position/velocity/acceleration error to zero error, velocity and
    acceleration (a target at rest: every duration above the minimum is reachable), with
    ``minimum_duration = duration_s``; jerk lowered per axis to the least that finishes in
    time. Longer than ``duration_s`` only when the limits force it. Planned in plain floats
    with one reused Ruckig instance per thread (:mod:`~hermite_vla_ros.executor.seam_error`);
    sampled with one Ruckig ``at_time`` per tick (``sample`` and ``state`` at one time share
    it).

    Args:
        start: current commanded motion (``t`` = time of the last command).
        path: the new chunk's path (absolute time).
        duration_s: requested transition length (s).
        h: control period (s) of the finite differences in ``start``.
        vmax, amax, jmax: per-DOF limits (6n,); the error's velocity limit is what the
            path's velocity at the start leaves of ``vmax``, its acceleration limit what the
            path's acceleration leaves of ``PATH_SHARE * amax``, its jerk limit
            ``PATH_SHARE * jmax``.
        start_pose: start from this pose (e.g. measured) instead of the commanded one.
        soft: ``True`` / ``"min_jerk"``: lower the jerk per axis (the S-curve above, a
            bisection of ~10 Ruckig calls); ``"min_acceleration"``: the least peak
            acceleration that arrives in time, closed form (:func:`min_acceleration_limits`,
            one Ruckig call); False plans at the jerk limit in one Ruckig call (the limiter's
            re-plans, which happen often and are short).
    """

    within_limits = True
    """Planned within the velocity/acceleration/jerk limits: the limiter does not re-check it
    and the next transition starts from its exact :meth:`state`."""

    def __init__(self, start: MotionState, path: Path, duration_s: float, h: float,
                 vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray,
                 start_pose: tuple[np.ndarray, np.ndarray] | None = None,
                 soft: bool | str = True) -> None:
        self.t0 = start.t
        self.path = path
        self._at_cache: tuple[float, tuple] | None = None
        e0, de0, dde0, _ = start_error(start, path, h, start_pose)
        n_dof = len(e0)
        otg, inp = planner(n_dof)
        vmax, amax, jmax = const_floats(vmax), const_floats(amax), const_floats(jmax)
        v_path = velocity_f(path, start.t)
        v_room = [max(m - abs(v), 0.05 * m) for m, v in zip(vmax, v_path)]
        cont = start.continuous_f()
        a_start = start.acceleration_f() if cont is None else cont[1]
        a_path = [a - d for a, d in zip(a_start, dde0)]  # leave room for the path's own
        amax = [max(PATH_SHARE * m - abs(a), 0.1 * m) for m, a in zip(amax, a_path)]
        jmax = [PATH_SHARE * m for m in jmax]
        fill_input(inp, e0, de0, dde0, v_room, amax, jmax)  # (target: zero, set by planner)
        inp.minimum_duration = None
        want = float(duration_s)
        if soft == "min_acceleration":
            inp.minimum_duration = want
            self._plan_min_acceleration(otg, inp, e0, de0, dde0, want, amax, jmax)
            return
        if soft:
            jerk = self._soft_jerk(otg, inp, np.array(jmax), want).tolist()
        else:
            jerk = jmax
        inp.minimum_duration = want  # after the jerk search (it needs the time-optimal plans)
        while True:  # should a synchronised duration be blocked for some axis: raise its jerk
            inp.max_jerk = jerk
            self.traj = plan_ruckig(otg, inp, "seam transition")
            if self.traj.duration <= want + 1e-9 or all(j >= m for j, m in zip(jerk, jmax)):
                break
            jerk = [min(j * 4.0, m) for j, m in zip(jerk, jmax)]
        self.duration = self.traj.duration

    def _plan_min_acceleration(self, otg: ruckig.Ruckig, inp: ruckig.InputParameter,
                               e0: list[float], de0: list[float], dde0: list[float], want: float,
                               amax: list[float], jmax: list[float]) -> None:
        """One Ruckig call at the closed-form limits (:func:`min_acceleration_limits`); only
        a plan more than :data:`LATE_SHARE` longer than asked (the jerk ramps' estimate was
        short, e.g. for a large start acceleration) is re-planned with 1.5x the
        acceleration (and 2.25x the jerk), at most twice."""
        acc, jerk = min_acceleration_limits(e0, de0, dde0, want, amax, jmax)
        floor = [abs(a) * WIDEN for a in dde0]
        for _ in range(3):
            inp.max_acceleration = acc
            inp.max_jerk = jerk
            self.traj = plan_ruckig(otg, inp, "seam transition")
            if self.traj.duration <= want * (1 + LATE_SHARE) + 1e-9 or (
                    all(a >= max(m, f) for a, m, f in zip(acc, amax, floor))
                    and all(j >= m for j, m in zip(jerk, jmax))):
                break
            acc = [max(min(a * 1.5, m), f) for a, m, f in zip(acc, amax, floor)]
            jerk = [min(j * 2.25, m) for j, m in zip(jerk, jmax)]
        self.duration = self.traj.duration

    @staticmethod
    def _soft_jerk(otg: ruckig.Ruckig, inp: ruckig.InputParameter, jmax: np.ndarray,
                   want: float, iterations: int = 8) -> np.ndarray:
        """Per-DOF smallest jerk (bracketed within a factor ~1.06) whose time-optimal
        duration is still <= ``want``; DOFs that cannot make it keep ``jmax``."""
        def durations(jerk: np.ndarray) -> np.ndarray:
            inp.max_jerk = list(map(float, jerk))
            try:
                traj = plan_ruckig(otg, inp, "seam transition")
            except BlendError:  # e.g. too low a jerk for the current acceleration: too slow
                return np.full(jerk.shape, np.inf)
            return np.asarray(traj.independent_min_durations)

        lo = jmax * 1e-5
        hi = jmax.astype(np.float64).copy()
        d_lo = durations(lo)
        hi = np.where(d_lo <= want, lo, hi)  # already fast enough at the lowest jerk
        open_ = d_lo > want
        for _ in range(iterations):
            if not open_.any():
                break
            mid = np.where(open_, np.sqrt(lo * hi), hi)
            ok = durations(mid) <= want
            hi = np.where(open_ & ok, mid, hi)
            lo = np.where(open_ & ~ok, mid, lo)
        return hi

    def done(self, t: float) -> bool:
        return t - self.t0 >= self.duration - 1e-9

    def _at(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """The error trajectory's (position, velocity, acceleration) at ``t`` (s), clamped to
        the plan; the last one is kept (``sample`` and ``state`` ask at the same tick)."""
        tau = min(max(t - self.t0, 0.0), self.duration)
        hit = self._at_cache
        if hit is None or hit[0] != tau:
            hit = self._at_cache = (tau, self.traj.at_time(tau))
        return hit[1]

    def sample(self, t: float) -> PoseSample:
        return add_error(self.path, t, self._at(t)[0])

    def state_f(self, t: float) -> tuple[list[float], list[float]]:
        """Continuous velocity and acceleration (flat 6n floats) of the command at ``t``."""
        _, de, dde = self._at(t)
        return [a + b for a, b in zip(velocity_f(self.path, t), de)], list(dde)

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Continuous velocity and acceleration (n, 6) of the command at ``t``."""
        v, a = self.state_f(t)
        return np.array(v).reshape(-1, 6), np.array(a).reshape(-1, 6)
