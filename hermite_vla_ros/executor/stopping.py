"""Stops, planned moves and settling of :class:`~hermite_vla_ros.executor.core.ChunkExecutor`
(a mixin: the core's state, this file's behaviour; numpy + ruckig, no ROS).

A stop decelerates from the last command to rest within the stop limits
(:class:`~hermite_vla_ros.executor.stops.StopTrajectory`); a move (:meth:`move_to`) stops
first, then follows a :class:`~hermite_vla_ros.executor.stops.MoveTrajectory` to the target
pose. Either ends ``holding`` only once the command itself is at rest (see ``_desired``).
A failed plan never leaves the arm moving: the final limiter brings the hold to rest.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hermite_vla_ros.executor.blend import BlendError
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.path import PoseSample
from hermite_vla_ros.executor.stops import MoveTrajectory, StopTrajectory
from vla_contracts.poses import Pose
from vla_contracts.rotations import quat_normalize


class StopMoveMixin:
    """Stop / move-to / at-rest behaviour (uses the core's ``_last``, limits and state)."""

    def _ruckig_failed(self, exc: BlendError, start: MotionState | None = None) -> None:
        self.stats.ruckig_errors += 1
        self.stats.last_reject = f"ruckig: {exc}"
        self._begin_stop(watchdog=False, start=start)

    def _begin_stop(self, watchdog: bool, start: MotionState | None = None) -> None:
        self._active = None
        self._pending = None if not self._started else self._pending
        self._drop_seam_chunks()
        self.stats.watchdog_stops += int(watchdog)
        self._plan_stop(start)

    def _plan_stop(self, start: MotionState | None = None) -> None:
        """Decelerate to rest from ``start`` (default: the last command); state ``stopping``.
        Already ``holding`` with nothing planned: stay holding. The hold's command is
        constant (the final limiter brings any residue to rest), and a stop planned from the
        finite differences of its first tick (e.g. a reset pose pulled inside the box) would
        move the held command again."""
        self._settling = False
        if start is None and self._state == "holding" and self._transition is None:
            return
        try:
            self._transition = StopTrajectory(start if start is not None else self._last,
                                              self._stop_amax, self._stop_jmax, self._jmax)
            self._state = "stopping"
        except BlendError as exc:  # the final limiter alone brings the hold to rest
            self.stats.ruckig_errors += 1
            self.stats.last_reject = f"ruckig: {exc}"
            self._transition = None
            self._state = "holding"

    def move_to(self, poses: Mapping[str, Pose], grippers: Mapping[str, float],
                now: float) -> float:
        """Drop all chunks and stop requesting; stop (if moving), then move to ``poses`` /
        ``grippers`` on a jerk-limited trajectory (velocity limit, stop acceleration and jerk
        limits; through the final limiter) and hold there. State ``moving`` while it runs.

        Returns:
            The planned duration (s) from now: the remaining stop plus the move.

        Raises:
            ValueError: not reset yet, an arm missing or unknown, a zero quaternion, a gripper
                outside [0, 1], or a position outside the executor's workspace box.
        """
        if self._last is None:
            raise ValueError("move_to before reset: no pose has been seen yet")
        if set(poses) != set(self.arms) or set(grippers) != set(self.arms):
            raise ValueError(f"move_to needs a pose and a gripper for exactly the arms "
                             f"{list(self.arms)}; got {sorted(poses)} / {sorted(grippers)}")
        p = np.array([np.asarray(poses[a].position, float) for a in self.arms])
        q = quat_normalize(np.array([np.asarray(poses[a].quat_xyzw, float) for a in self.arms]))
        g = np.array([float(grippers[a]) for a in self.arms])
        if not np.all(np.isfinite(p)) or np.any(p < self._box_lo) or np.any(p > self._box_hi):
            raise ValueError(f"move_to target {p.tolist()} is outside the executor workspace box "
                             f"{self._box_lo.tolist()} .. {self._box_hi.tolist()}")
        if np.any(~np.isfinite(g)) or np.any(g < 0) or np.any(g > 1):
            raise ValueError(f"move_to grippers {g.tolist()} must be in [0, 1]")
        self._started = False
        self._active = self._pending = None
        self._drop_seam_chunks()
        self._move_to = PoseSample(p, q, g)
        last = self._last
        if self._at_rest() and self._state in ("holding", "moving"):
            self._start_move()
            return self._transition.duration if self._transition is not None else 0.0
        self._plan_stop()
        stop = self._transition
        if stop is None:
            return self.stop_time_bound_s
        left = stop.t0 + stop.duration - last.t
        end = stop.sample(stop.t0 + stop.duration)
        try:
            move = MoveTrajectory(0.0, end, self._move_to, self._vmax, self._stop_amax,
                                  self._stop_jmax)
        except BlendError:
            return left
        return left + move.duration

    def _start_move(self) -> None:
        """Plan the requested move from the (resting) last command."""
        target, self._move_to, self._settling = self._move_to, None, False
        try:
            self._transition = MoveTrajectory(self._last.t, self._last.pose(), target,
                                              self._vmax, self._stop_amax, self._stop_jmax)
            self._state = "moving"
        except BlendError as exc:
            self.stats.ruckig_errors += 1
            self.stats.last_reject = f"ruckig: {exc}"
            self._transition = None
            self._state = "holding"

    def _at_rest(self) -> bool:
        """The last command is at rest (velocity and acceleration at round-off level)."""
        return bool(np.abs(self._last.velocity).max() <= 1e-9
                    and np.abs(self._last.acceleration).max() <= 1e-6)
