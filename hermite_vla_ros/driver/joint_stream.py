"""Pure core of the ros2_control bridge's trajectory stream (no rclpy): which points each
tick's joint target becomes (``driver.ros2_control.point_fields``).

A joint_trajectory_controller (JTC) that receives a new trajectory samples its own current
state and interpolates from it to the first point by the fields the points carry: positions
only -> linear, + velocities -> cubic, + accelerations -> quintic. With positions only the
velocity of every segment is (target - current) / time_from_start, so it steps at every
replacement (every tick). With velocities and accelerations taken from the stream itself,
the interpolation leaves the current state with its own velocity and acceleration and
arrives at the target with the stream's, so the joint velocity is continuous across ticks.

- ``positions``: the original form: one point, positions only, at ``point_time_s``.
- ``velocities`` / ``accelerations``: the target at the time it is due (one stream period
  after the previous target, on a regular grid of driver ticks so a late tick is due
  sooner), with the stream's joint velocity (and acceleration) by finite differences of the
  commanded joint targets over their command stamps (second order at the newest target, on
  the uneven intervals the driver's tick sees: the acceleration is the change of the two
  backward velocities over the distance of their interval centres; a stamped target less
  than ``BURST_FRACTION`` of a period after the last one sent, the second of a late
  sender's burst, gives no points: the running trajectory covers it, and differenced over a
  sub-millisecond gap the IK's tolerance would become a velocity),
  followed by ``lookahead_points`` points
  extrapolated one period apart along the stream, the last of them at rest half a period's
  travel further (a JTC by default refuses a trajectory that ends moving). If the next tick
  is late the controller keeps moving along the stream and brakes smoothly instead of
  stopping dead at the last target.

Units: radians (metres for prismatic joints), seconds.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

POINT_FIELDS = ("positions", "velocities", "accelerations")
MIN_PERIOD_S = 1e-3
MAX_PERIOD_S = 0.2  # a longer gap between targets is a new stream, not a period
LEAD_PERIODS = 3.0  # with stamps, the first point is at least this many periods ahead
BURST_FRACTION = 0.25  # a stamped target less than this many periods after the last is not sent


@dataclass(frozen=True)
class StreamPoint:
    """One trajectory point: ``time_from_start`` (s) and the fields to send (None: absent)."""

    time_from_start: float
    positions: np.ndarray
    velocities: np.ndarray | None = None
    accelerations: np.ndarray | None = None


@dataclass
class JointStream:
    """Joint targets in, trajectory points out (one arm).

    Args:
        fields: ``positions``, ``velocities`` or ``accelerations`` (see the module docstring).
        point_time_s: ``positions`` form's time_from_start (s).
        lookahead_points: points after the target (``velocities`` / ``accelerations``).
        smoothing: weight of a new interval in the period's exponential average.
    """

    fields: str = "accelerations"
    point_time_s: float = 0.1
    lookahead_points: int = 2
    smoothing: float = 0.2
    _q: np.ndarray | None = field(default=None, init=False, repr=False)
    _t: float = field(default=0.0, init=False, repr=False)  # last stamp (or call time)
    _now: float = field(default=0.0, init=False, repr=False)  # last call time
    _v_back: np.ndarray | None = field(default=None, init=False, repr=False)
    _h_back: float = field(default=0.0, init=False, repr=False)  # the interval of _v_back
    _period: float | None = field(default=None, init=False, repr=False)
    _due: float | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.fields not in POINT_FIELDS:
            raise ValueError(f"ros2_control.point_fields = {self.fields!r}: must be one of "
                             f"{list(POINT_FIELDS)}")
        if self.lookahead_points < 0 or self.point_time_s <= 0:
            raise ValueError(f"ros2_control.lookahead_points ({self.lookahead_points}) must "
                             f"be >= 0 and point_time_s ({self.point_time_s}) > 0")

    def reset(self) -> None:
        """Forget the stream (recovery, a hold): the next target starts at rest."""
        self._q, self._v_back, self._period, self._due = None, None, None, None

    def points(self, q: np.ndarray, now: float, stamp: float | None = None,
               stamp_now: float | None = None) -> list[StreamPoint]:
        """The points for joint target ``q`` commanded at ``now``.

        Args:
            q: the joint target.
            now: the driver's tick time (s, monotonic): the target is due one period after
                the previous one on the grid of ticks (a late tick: sooner).
            stamp: the command's own stamp (s, the executor's clock). The stream's rate is
                differenced over stamps, so a tick that missed a command, or a command that
                waited for a tick, keeps the executor's timing; without stamps targets are
                taken as evenly spaced at the average interval between calls.
            stamp_now: the current time on the stamps' clock. With it the target is due one
                period after its stamp; one that comes too late for that (less than
                ``LEAD_PERIODS`` periods left) is moved along the stream (its velocity and
                acceleration) to that lead from now, so the controller never chases the
                past and a message delayed by less than the lead still finds its first
                point ahead.

        Returns:
            The trajectory's points; none for a stamped target less than
            ``BURST_FRACTION`` of a period after the last one (send nothing this tick).
        """
        q = np.asarray(q, dtype=float)
        if self.fields == "positions":
            return [StreamPoint(self.point_time_s, q)]
        t_cmd = now if stamp is None else float(stamp)
        if self._q is not None and not (0.0 < t_cmd - self._t <= MAX_PERIOD_S
                                        and now - self._now <= MAX_PERIOD_S):
            self.reset()
        vel, acc = np.zeros_like(q), np.zeros_like(q)
        if (stamp is not None and self._q is not None and self._period is not None
                and t_cmd - self._t < BURST_FRACTION * self._period):
            # the second of a burst (a late command, then the next on its grid): the running
            # trajectory and its look-ahead cover it; differenced over its sub-millisecond
            # gap the IK's tolerance would become a velocity
            return []
        if self._q is not None:
            gap = t_cmd - self._t
            self._period = gap if self._period is None else (
                (1 - self.smoothing) * self._period + self.smoothing * gap)
            # without stamps targets are evenly spaced in the executor's time: difference
            # over the average period, not over the jittery interval between calls
            h = gap if stamp is not None else float(np.clip(self._period, MIN_PERIOD_S,
                                                            MAX_PERIOD_S))
            back = (q - self._q) / h  # the velocity half an interval back
            if self._v_back is not None:  # over the centres of the two intervals
                acc = (back - self._v_back) / (0.5 * (h + self._h_back))
            vel = back + 0.5 * h * acc
            self._v_back, self._h_back = back, h
        period = float(np.clip(self._period or self.point_time_s, MIN_PERIOD_S, MAX_PERIOD_S))
        due = now + period if self._due is None else self._due + period
        if abs(due - (now + period)) > 0.5 * period:
            due = now + period
        self._q, self._t, self._now, self._due = q, t_cmd, now, due
        first = max(due - now, MIN_PERIOD_S)
        if stamp is not None and stamp_now is not None:
            left = stamp + period - stamp_now  # time until due, on the stamps' clock
            if left > 3 * period:  # clocks apart: one period from now
                left = period
            first = max(left, LEAD_PERIODS * period)
            shift = first - left  # > 0: the target came late, move it along the stream
            q = q + vel * shift + 0.5 * acc * shift ** 2
            vel = vel + acc * shift
        with_acc = self.fields == "accelerations"
        out = [StreamPoint(first, q, vel, acc if with_acc else None)]
        for j in range(1, self.lookahead_points + 1):
            t = j * period
            if j < self.lookahead_points:
                out.append(StreamPoint(first + t, q + vel * t + 0.5 * acc * t * t,
                                       vel + acc * t, acc if with_acc else None))
            else:  # at rest, half a period's travel past the previous point
                prev = q + vel * (t - period) + 0.5 * acc * (t - period) ** 2
                v_prev = vel + acc * (t - period)
                zero = np.zeros_like(q)
                out.append(StreamPoint(first + t, prev + 0.5 * v_prev * period, zero,
                                       zero if with_acc else None))
        return out
