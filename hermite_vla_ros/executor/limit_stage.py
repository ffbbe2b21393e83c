"""The two limiter stages of :class:`~hermite_vla_ros.executor.core.ChunkExecutor` (a mixin;
numpy + ruckig, no ROS).

1. A command that is not from a planned transition and whose divided differences exceed the
   limits is replaced by a Ruckig transition onto the same reference (``limit_hits``
   velocity/acceleration/jerk).
2. Every command passes the final limiter (:func:`hermite_vla_ros.executor.limiter.guard`):
   divided differences within the limits on any tick times, inside the box.
   When that had to move the command by more than ``REPLAN_TOL`` (other than by braking before
   the box, which is the plan there) while running, a transition onto the reference is planned
   from where the command really is.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hermite_vla_ros.executor.blend import BlendError, RuckigBlend
from hermite_vla_ros.executor.limiter import guard
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.limits import divided_differences_f, violations
from hermite_vla_ros.executor.path import FunctionPath, HoldPath, PoseSample
from hermite_vla_ros.executor.seam_floats import const_floats
from hermite_vla_ros.executor.seams.base import SeamStrategy, Transition
from vla_contracts.poses import Pose

REPLAN_TOL = 1e-5
"""A command the final limiter moved farther than this (m or rad) re-plans (see above), at
most once per ``REPLAN_SPACING`` of the seam duration (0: at every such tick; measured on
noisy chunks, re-planning at every tick keeps the command closest to its reference)."""

REPLAN_SPACING = 0.0


def _reference_hits(last: MotionState, s: PoseSample, t: float, box_lo: list[float],
                    box_hi: list[float], vmax: list[float], amax: list[float],
                    jmax: list[float]) -> dict[str, bool]:
    """Which limits the box-clipped command ``s`` at ``t`` exceeds on its divided differences
    after ``last`` (:mod:`~hermite_vla_ros.executor.limits`)."""
    pos, quat = s.rows if s.rows is not None else (
        s.position.tolist(), [tuple(r) for r in s.quat.tolist()])
    clipped = [[min(max(x, lo), hi) for x, lo, hi in zip(row, box_lo, box_hi)] for row in pos]
    return violations(*divided_differences_f(last, clipped, quat, t), vmax, amax, jmax)


class LimitStageMixin:
    """Limiter stages and re-planning (uses the core's ``_last``, limits, transition, state)."""

    def _limit(self, desired: PoseSample, now: float,
               measured: Mapping[str, Pose] | None) -> tuple[MotionState, bool]:
        """Both limiter stages (module docstring): the command emitted at ``now``."""
        last = self._last
        tr = self._transition if self._transition is not None else self._finished
        source = tr if tr is not None and tr.within_limits else None
        s = desired
        limited = False
        if self._state == "running" and source is None:
            hits = _reference_hits(last, s, now, const_floats(self._box_lo),
                                   const_floats(self._box_hi), const_floats(self._vmax),
                                   const_floats(self._amax), const_floats(self._jmax))
            limited = any(hits.values())
        if limited:  # replace by a Ruckig transition onto the same reference
            for k, hit in hits.items():
                self.stats.limit_hits[k] += int(hit)
            source = self._replan_onto_reference(last)
            s = source.sample(now) if source is not None else last.pose()
        g = guard(last, s.position, s.quat, now, self._lim, s.rows)
        report = g.report
        self.stats.limit_hits["final"] += int(report.clamped)
        self.stats.limit_hits["workspace_brake"] += int(report.braked)
        self.stats.limit_hits["braking"] += int(report.braking)
        self.stats.limit_hits["workspace_clip"] += int(report.hard_clip)
        out = MotionState(now, g.position, g.quat, g.velocity, g.acceleration,
                          np.clip(np.asarray(desired.gripper, float), 0.0, 1.0), floats=g.floats,
                          steps=g.steps, brake=g.brake)
        if source is not None and not report.changed:
            out.cont_source = source
            cont = out.continuous_f()  # now (a FunctionPath reference moves with the state)
            # the plan's exact state is only worth starting from while it is the command's:
            # its velocity within one tick of acceleration of the emitted command's slope
            # (a plan sampled across a clock fault can be far off: a stop planned from it
            # ran at the velocity limit for seconds)
            hp = max(now - last.t, 0.0)
            if cont is not None and not all(
                    abs(c - v_) <= am * hp + 1e-6
                    for c, v_, am in zip(cont[0], out.slope_f(), const_floats(self._amax))):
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
