"""The two limiter stages of :class:`~hermite_vla_ros.executor.core.ChunkExecutor` (a mixin;
numpy + ruckig, no ROS).

1. A command that is not from a planned transition and whose finite differences exceed the
   limits is replaced by a Ruckig transition onto the same reference (``limit_hits``
   velocity/acceleration/jerk).
2. Every command passes the final limiter (:func:`hermite_vla_ros.executor.limiter.guard`).
   When that had to move the command by more than ``REPLAN_TOL`` (other than by braking before
   the box, which is the plan there) while running, a transition onto the reference is planned
   from where the command really is.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hermite_vla_ros.executor.blend import BlendError, MotionState, RuckigBlend
from hermite_vla_ros.executor.limiter import guard_f
from hermite_vla_ros.executor.seam_floats import const_floats
from hermite_vla_ros.executor.fastrot import rel_rotvecs_f
from hermite_vla_ros.executor.limits import LIMIT_TOL, finite_differences, violations
from hermite_vla_ros.executor.path import FunctionPath, HoldPath, PoseSample
from hermite_vla_ros.executor.seams.base import SeamStrategy, Transition
from vla_contracts.poses import Pose

REPLAN_TOL = 1e-5
"""A command the final limiter moved farther than this (m or rad) re-plans (see above), at
most once per ``REPLAN_SPACING`` of the seam duration (0: at every such tick; measured on
noisy chunks, re-planning at every tick keeps the command closest to its reference)."""

REPLAN_SPACING = 0.0


def _exceeds_f(last: MotionState, s: PoseSample, h: float, box_lo: np.ndarray,
               box_hi: np.ndarray, vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray
               ) -> bool | None:
    """Whether the box-clipped command ``s`` exceeds a limit on its finite differences after
    ``last`` (:func:`~hermite_vla_ros.executor.limits.finite_differences` and
    :func:`~hermite_vla_ros.executor.limits.violations`, the same operations per DOF in plain
    floats); None where the float path does not apply (not float64, nan)."""
    pos = s.position
    if not (isinstance(pos, np.ndarray) and pos.dtype == np.float64 and h != 0.0):
        return None
    lo, hi = const_floats(box_lo), const_floats(box_hi)
    p1, q1 = s.rows if s.rows is not None else (pos.tolist(), np.asarray(
        s.quat, dtype=np.float64).tolist())
    p0, q0 = (last.floats[0], last.floats[1]) if last.floats is not None else (
        last.position.tolist(), last.quat.tolist())
    rot = rel_rotvecs_f(list(zip(q1, q0)))
    v: list[float] = []
    for p, q, r in zip(p1, p0, rot):
        v += [(min(max(x, a), b) - y) / h for x, y, a, b in zip(p, q, lo, hi)]
        v += [w / h for w in r]
    tol = 1 + LIMIT_TOL
    for vi, v0, a0, vm, am, jm in zip(v, last.velocity_f(), last.acceleration_f(),
                                      const_floats(vmax), const_floats(amax),
                                      const_floats(jmax)):
        ai = (vi - v0) / h
        ji = (ai - a0) / h
        if not (abs(vi) <= vm * tol and abs(ai) <= am * tol and abs(ji) <= jm * tol):
            return True  # (or nan: the numpy check decides)
    return False


class LimitStageMixin:
    """Limiter stages and re-planning (uses the core's ``_last``, limits, transition, state)."""

    def _limit(self, desired: PoseSample, now: float,
               measured: Mapping[str, Pose] | None) -> tuple[MotionState, bool]:
        """Both limiter stages (module docstring): the command emitted at ``now``."""
        last, h = self._last, now - self._last.t
        tr = self._transition if self._transition is not None else self._finished
        source = tr if tr is not None and tr.within_limits else None
        s = desired
        limited = False
        if self._state == "running" and source is None:
            limited = _exceeds_f(last, s, h, self._box_lo, self._box_hi, self._vmax,
                                 self._amax, self._jmax)
            if limited is None or limited:  # the numpy check (and the hits it counts)
                v, a, j = finite_differences(last, np.clip(s.position, self._box_lo,
                                                           self._box_hi), s.quat, h)
                hits = violations(v, a, j, self._vmax, self._amax, self._jmax)
                limited = any(hits.values())
        if limited:  # replace by a Ruckig transition onto the same reference
            for k, hit in hits.items():
                self.stats.limit_hits[k] += int(hit)
            source = self._replan_onto_reference(last)
            s = source.sample(now) if source is not None else last.pose()
        p, q, v, a, report, fl = guard_f(last.position, last.quat, last.velocity,
                                         last.acceleration, s.position, s.quat, h, self._lim,
                                         last.floats, s.rows)
        self.stats.limit_hits["final"] += int(report.clamped)
        self.stats.limit_hits["workspace_brake"] += int(report.braked)
        self.stats.limit_hits["workspace_clip"] += int(report.hard_clip)
        n = len(self.arms)
        out = MotionState(now, p, q, v.reshape(n, 6), a.reshape(n, 6),
                          np.clip(np.asarray(desired.gripper, float), 0.0, 1.0), floats=fl)
        if source is not None and not report.changed:
            out.cont_source = source
            cont = out.continuous_f()  # now (a FunctionPath reference moves with the state)
            # the plan's exact state is only worth starting from while it is the command's:
            # its velocity within one tick of acceleration of the emitted backward-difference
            # velocity (a plan sampled across a clock fault can be far off: a stop planned
            # from it ran at the velocity limit for seconds)
            hp = max(h, 0.0)
            if cont is not None and not all(
                    abs(c - v_) <= am * hp + 1e-6
                    for c, v_, am in zip(cont[0], out.velocity_f(), const_floats(self._amax))):
                out.drop_continuous()
        if report.deviation > REPLAN_TOL and not report.braked:  # braking: the box is the plan
            self._replan_after_guard(out)
        return out, limited or report.changed

    def _replan_onto_reference(self, start: MotionState) -> Transition | None:
        """A Ruckig transition from ``start`` onto the reference (or the hold pose), at the
        jerk limit (no soft-jerk search: this runs often)."""
        ref = FunctionPath(self._follow, rows=self._follow_rows) if self._active is not None \
            else HoldPath(start.pose())
        try:
            self._transition = RuckigBlend(start, ref, self._seam_duration,
                                           self.control_period, self._vmax, self._amax, self._jmax,
                                           soft=False)
        except BlendError as exc:
            self._ruckig_failed(exc, start)
        return self._transition

    def _follow_rows(self, times: list[float]) -> list | None:
        """``_follow`` at ``times`` in plain floats where the reference is the plain running
        chunk (a strategy that does not override ``SeamStrategy.sample``: ``_follow(t)`` is
        ``active.sample(t)`` then), else None."""
        active = self._active
        if active is None or type(self._reference).sample is not SeamStrategy.sample:
            return None
        return [(p, q, (active, g)) for p, q, g in active.samples_f(times)]

    def _replan_after_guard(self, out: MotionState) -> None:
        """The final limiter moved a running command: plan from where it really is. (Stops and
        moves are not re-planned: the limiter tracks them, and settling at their end brakes
        the command itself to rest, which always terminates.)"""
        if self._state == "running" and self._active is not None and (
                out.t - self._last_replan_t >= REPLAN_SPACING * self._seam_duration):
            self.stats.replans += 1
            self._last_replan_t = out.t
            self._replan_onto_reference(out)
