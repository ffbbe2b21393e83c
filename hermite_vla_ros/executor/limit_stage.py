"""The limiter of :class:`~hermite_vla_ros.executor.core.ChunkExecutor`: its limits and its
two stages (numpy + ruckig, no ROS).

1. A command that is not from a planned transition and whose divided differences exceed the
   limits is replaced by a Ruckig transition onto the same reference (``limit_hits``
   velocity/acceleration/jerk).
2. Every command passes the final limiter (:func:`hermite_vla_ros.executor.limiter.guard`):
   divided differences within the limits on any tick times, inside the box.
   When that had to move the command by more than ``REPLAN_TOL`` (other than by braking before
   the box, which is the plan there) while running, a transition onto the reference is planned
   from where the command really is.

The re-plans are the core's (it owns what is followed); :class:`Limiter` asks for them
through the ``replan`` callback and plans them (:meth:`Limiter.transition_onto`).
"""
from __future__ import annotations

from collections.abc import Callable

import numpy as np

from hermite_vla_ros.executor.blend import RuckigBlend
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.limiter import guard
from hermite_vla_ros.executor.limiter_types import Limits
from hermite_vla_ros.executor.limits import divided_differences_f, violations
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.path import PoseSample
from hermite_vla_ros.executor.seam_error import const_floats
from hermite_vla_ros.executor.seams.base import Transition
from hermite_vla_ros.executor.stops import stop_time_bound
from hermite_vla_ros.executor.types import ExecutorStats

REPLAN_TOL = 1e-5
"""A command the final limiter moved farther than this (m or rad) re-plans (see above), at
most once per ``REPLAN_SPACING`` of the seam duration (0: at every such tick; measured on
noisy chunks, re-planning at every tick keeps the command closest to its reference)."""

REPLAN_SPACING = 0.0


class Limiter:
    """The command limits of ``n`` arms (flat ``(6n,)`` per-DOF arrays, never changed in
    place) and the limiter stages (module docstring).

    Attributes:
        vmax, amax, jmax: velocity, acceleration, jerk limits (m/s.., rad/s..).
        stop_amax, stop_jmax: the stop limits, within ``amax`` / ``jmax``.
        box_lo, box_hi: workspace corners (3,) m.
        limits: the same as the final limiter's :class:`~.limiter_types.Limits`.
        stop_time_bound_s: upper bound (s) on any stop's duration, from the limits alone.
    """

    def __init__(self, config: ExecutorConfig, n_arms: int) -> None:
        self.vmax = np.tile(config.max_velocity, n_arms).astype(float)
        self.amax = np.tile(config.max_acceleration, n_arms).astype(float)
        self.jmax = np.tile(config.max_jerk, n_arms).astype(float)
        self.stop_amax = np.minimum(np.tile(config.stop_max_acceleration, n_arms), self.amax)
        self.stop_jmax = np.minimum(np.tile(config.stop_max_jerk, n_arms), self.jmax)
        self.box_lo = np.asarray(config.workspace_min, float)
        self.box_hi = np.asarray(config.workspace_max, float)
        self.limits = Limits(self.vmax, self.amax, self.jmax, self.box_lo, self.box_hi)
        self.stop_time_bound_s = stop_time_bound(self.vmax, self.amax, self.jmax,
                                                 self.stop_amax, self.stop_jmax)
        self.last_replan_t = -np.inf  # motion time of the last re-plan after the final limiter

    def clear(self) -> None:
        """Forget the last re-plan (reset, new chunks)."""
        self.last_replan_t = -np.inf

    def transition_onto(self, start: MotionState, reference: object, duration_s: float,
                        h: float) -> RuckigBlend:
        """A Ruckig transition from ``start`` onto ``reference`` arriving ``duration_s`` later
        (``h``: control period, s), at the jerk limit (no soft-jerk search: this runs often).

        Raises:
            BlendError: Ruckig failed.
        """
        return RuckigBlend(start, reference, duration_s, h, self.vmax, self.amax, self.jmax,
                           soft=False)

    def limit(self, last: MotionState, desired: PoseSample, now: float, *, running: bool,
              planned: Transition | None, can_replan: Callable[[], bool],
              replan_spacing_s: float,
              replan: Callable[[MotionState], Transition | None],
              stats: ExecutorStats) -> tuple[MotionState, bool]:
        """Both stages (module docstring): the command emitted at ``now`` after ``last``.

        Args:
            desired: the wish (reference, transition, stop or hold sample).
            running: the executor runs a chunk (stage 1 applies).
            planned: the transition the wish came from (or that just finished), if any.
            can_replan: whether a re-plan after the final limiter may be asked for (asked
                after stage 1, whose re-plan may have failed into a stop).
            replan_spacing_s: least time (s) between such re-plans.
            replan: plans a transition onto the reference from a state (the core's).
            stats: counters to add the limit hits to.

        Returns:
            The command and whether any stage changed the wish.
        """
        source = planned if planned is not None and planned.within_limits else None
        s = desired
        limited = False
        if running and source is None:
            pos, quat = s.rows if s.rows is not None else (
                s.position.tolist(), [tuple(r) for r in s.quat.tolist()])
            lo, hi = const_floats(self.box_lo), const_floats(self.box_hi)
            clipped = [[min(max(x, a), b) for x, a, b in zip(row, lo, hi)] for row in pos]
            hits = violations(*divided_differences_f(last, clipped, quat, now),
                              const_floats(self.vmax), const_floats(self.amax),
                              const_floats(self.jmax))
            limited = any(hits.values())
        if limited:  # replace by a Ruckig transition onto the same reference
            for k, hit in hits.items():
                stats.limit_hits[k] += int(hit)
            source = replan(last)
            s = source.sample(now) if source is not None else last.pose()
        g = guard(last, s.position, s.quat, now, self.limits, s.rows)
        report = g.report
        stats.limit_hits["final"] += int(report.clamped)
        stats.limit_hits["workspace_brake"] += int(report.braked)
        stats.limit_hits["braking"] += int(report.braking)
        stats.limit_hits["workspace_clip"] += int(report.hard_clip)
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
                    for c, v_, am in zip(cont[0], out.slope_f(), const_floats(self.amax))):
                out.drop_continuous()
        if report.deviation > REPLAN_TOL and not report.braked:  # braking: the box is the plan
            # the final limiter moved a running command: plan from where it really is (stops
            # and moves are not re-planned: the limiter tracks them, and settling at their
            # end brakes the command itself to rest, which always terminates)
            if can_replan() and out.t - self.last_replan_t >= REPLAN_SPACING * replan_spacing_s:
                stats.replans += 1
                self.last_replan_t = out.t
                replan(out)
        return out, limited or report.changed
