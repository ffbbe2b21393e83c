"""Stops and planned moves of :class:`~hermite_vla_ros.executor.core.ChunkExecutor`
(:class:`StopPlanner`, which owns the requested move and the settling flag; numpy + ruckig,
no ROS).

A stop decelerates from the last command to rest within the stop limits
(:class:`~hermite_vla_ros.executor.stops.StopTrajectory`); a move (``ChunkExecutor.move_to``)
stops first, then follows a :class:`~hermite_vla_ros.executor.stops.MoveTrajectory` to the
target pose. Either ends ``holding`` only once the command itself is at rest (the core's
``_desired``). A failed plan never leaves the arm moving: the final limiter brings the hold to
rest.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from hermite_vla_ros.executor.blend import BlendError
from hermite_vla_ros.executor.limit_stage import Limiter
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.path import PoseSample
from hermite_vla_ros.executor.stops import MoveTrajectory, StopTrajectory
from hermite_vla_ros.executor.types import ExecutorStats
from vla_contracts.poses import Pose
from vla_contracts.rotations import quat_normalize


def plan_failed(stats: ExecutorStats, exc: BlendError) -> None:
    """Count a failed Ruckig plan (``ruckig_errors``, ``last_reject``)."""
    stats.ruckig_errors += 1
    stats.last_reject = f"ruckig: {exc}"


class StopPlanner:
    """Plans stops and moves within the stop limits of ``limiter``.

    Attributes:
        move_target: the pose a requested move goes to once the command is at rest (None:
            no move requested).
        settling: a stop or move has ended: the command itself is being braked to rest.
    """

    def __init__(self, limiter: Limiter) -> None:
        self._lim = limiter
        self.clear()

    def clear(self) -> None:
        """No move requested, not settling."""
        self.move_target: PoseSample | None = None
        self.settling = False

    def stop(self, start: MotionState, stats: ExecutorStats) -> StopTrajectory | None:
        """A stop from ``start``; None when it could not be planned (counted in ``stats``:
        the final limiter alone brings the hold to rest)."""
        self.settling = False
        lim = self._lim
        try:
            return StopTrajectory(start, lim.stop_amax, lim.stop_jmax, lim.jmax)
        except BlendError as exc:
            plan_failed(stats, exc)
            return None

    def move(self, last: MotionState, stats: ExecutorStats) -> MoveTrajectory | None:
        """The requested move, planned from the (resting) command ``last`` (the request is
        consumed); None when it could not be planned (counted in ``stats``)."""
        target, self.move_target, self.settling = self.move_target, None, False
        lim = self._lim
        try:
            return MoveTrajectory(last.t, last.pose(), target, lim.vmax, lim.stop_amax,
                                  lim.stop_jmax)
        except BlendError as exc:
            plan_failed(stats, exc)
            return None

    def request_move(self, arms: Sequence[str], poses: Mapping[str, Pose],
                     grippers: Mapping[str, float]) -> None:
        """Check and keep a move target (see ``ChunkExecutor.move_to``).

        Raises:
            ValueError: an arm missing or unknown, a zero quaternion, a gripper outside
                [0, 1], or a position outside the workspace box.
        """
        if set(poses) != set(arms) or set(grippers) != set(arms):
            raise ValueError(f"move_to needs a pose and a gripper for exactly the arms "
                             f"{list(arms)}; got {sorted(poses)} / {sorted(grippers)}")
        p = np.array([np.asarray(poses[a].position, float) for a in arms])
        q = quat_normalize(np.array([np.asarray(poses[a].quat_xyzw, float) for a in arms]))
        g = np.array([float(grippers[a]) for a in arms])
        lo, hi = self._lim.box_lo, self._lim.box_hi
        if not np.all(np.isfinite(p)) or np.any(p < lo) or np.any(p > hi):
            raise ValueError(f"move_to target {p.tolist()} is outside the executor workspace box "
                             f"{lo.tolist()} .. {hi.tolist()}")
        if np.any(~np.isfinite(g)) or np.any(g < 0) or np.any(g > 1):
            raise ValueError(f"move_to grippers {g.tolist()} must be in [0, 1]")
        self.move_target = PoseSample(p, q, g)

    def move_time_after(self, stop: StopTrajectory, now: float) -> float:
        """Planned time (s) from ``now`` to the end of the requested move after ``stop``."""
        left = stop.t0 + stop.duration - now
        end = stop.sample(stop.t0 + stop.duration)
        lim = self._lim
        try:
            move = MoveTrajectory(0.0, end, self.move_target, lim.vmax, lim.stop_amax,
                                  lim.stop_jmax)
        except BlendError:
            return left
        return left + move.duration
