"""How a stream of absolute EE targets (one per control tick) becomes franky motions.

Each tick the driver gets one target, due one control period later (what the executor's
stream means). franky replaces the running asynchronous motion by the new one and plans it
from the robot's current commanded state (Ruckig, jerk-limited). The *form* of that motion
decides how well a moving target is tracked (``driver.franka.stream_form``):

- ``replace``: a ``CartesianMotion`` to the pose; franky plans it to rest at the pose, so a
  moving target is always chased and braked for (the original form).
- ``feedforward``: a ``CartesianWaypointMotion`` to the pose *with the stream's velocity*,
  time-optimal (no arrival time): the planner arrives early and overshoots.
- ``timed``: the same waypoint with ``minimum_time`` = the time until the target is due
  (:class:`TargetRate`), so the planner arrives at the pose with the stream's velocity
  exactly when it is due.
- ``lookahead``: ``timed`` plus a second waypoint at rest, half a period's travel further
  along the stream and one period later: a target that comes late finds the arm braking
  smoothly along the stream. franky plans one waypoint at a time, so the second does not
  change the first segment; with ``timed`` alone franky holds the reached pose when the
  next target is late, a velocity step (a real FR3 reflexes on such discontinuities).
- ``velocity``: a ``CartesianVelocityMotion`` whose twist is the stream's velocity plus a
  proportional correction of the position error (``velocity_gain``, 1/s).

The stream's velocity is a finite difference of consecutive targets over the period
(:class:`TargetRate`); the period is measured from the driver's clock between commands.
``scripts/franka_track_circle.py`` measures every form (tracking RMS and jerk).

Units: metres, radians, seconds; quaternions x, y, z, w.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

STREAM_FORMS = ("replace", "feedforward", "timed", "lookahead", "velocity")
MIN_PERIOD_S = 0.002  # franky durations are whole milliseconds
MAX_PERIOD_S = 0.2  # a longer gap between targets is a new stream, not a period


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return np.array([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz])


def rotation_vector(q_to: np.ndarray, q_from: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, base frame) of ``q_to * q_from^-1`` (shortest way round)."""
    inv = np.array([-q_from[0], -q_from[1], -q_from[2], q_from[3]])
    d = _quat_mul(np.asarray(q_to, dtype=float), inv)
    if d[3] < 0:
        d = -d
    s = float(np.linalg.norm(d[:3]))
    if s < 1e-12:
        return 2.0 * d[:3]
    return 2.0 * np.arctan2(s, d[3]) * d[:3] / s


@dataclass
class TargetRate:
    """Velocity, period and due time of a target stream.

    ``update(position, quat, now)`` returns ``(linear m/s, angular rad/s, period s, due s)``:
    the velocity at the newest target (backward difference of the last two targets over the
    period plus half a period of the backward acceleration, a second-order estimate), the
    period (an exponential average of the intervals between updates, driver clock) and how
    long from ``now`` the target is due. Targets are due on a regular grid one period after
    the previous one, so a target that arrives late (a jittery host) is due sooner and the
    arm keeps the stream's timing; an arrival more than half a period off the grid restarts
    the grid at ``now + period``. A gap longer than ``MAX_PERIOD_S`` restarts the stream at
    rest.
    """

    smoothing: float = 0.2  # weight of a new interval in the period average
    _last: tuple | None = field(default=None, init=False, repr=False)  # (pos, quat, t)
    _period: float | None = field(default=None, init=False, repr=False)
    _vel: np.ndarray | None = field(default=None, init=False, repr=False)
    _due: float | None = field(default=None, init=False, repr=False)

    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(6), init=False)

    def reset(self) -> None:
        """Forget the stream (after a fault, a hold or a long gap)."""
        self._last, self._period, self._vel, self._due = None, None, None, None
        self.acceleration = np.zeros(6)

    def update(self, position: np.ndarray, quat: np.ndarray, now: float
               ) -> tuple[np.ndarray, np.ndarray, float, float]:
        position, quat = np.asarray(position, dtype=float), np.asarray(quat, dtype=float)
        if self._last is not None and not 0.0 < now - self._last[2] <= MAX_PERIOD_S:
            self.reset()
        if self._last is not None:
            gap = now - self._last[2]
            self._period = gap if self._period is None else (
                (1 - self.smoothing) * self._period + self.smoothing * gap)
        period = float(np.clip(self._period or 0.0, MIN_PERIOD_S, MAX_PERIOD_S))
        lin, ang = np.zeros(3), np.zeros(3)
        if self._last is not None:
            p1, q1, _ = self._last
            back = np.concatenate([position - p1, rotation_vector(quat, q1)]) / period
            self.acceleration = (np.zeros(6) if self._vel is None
                                 else (back - self._vel) / period)
            est = back + 0.5 * period * self.acceleration
            lin, ang = est[:3], est[3:]
            self._vel = back
        due = now + period if self._due is None else self._due + period
        if abs(due - (now + period)) > 0.5 * period:
            due = now + period
        self._last, self._due = (position, quat, now), due
        return lin, ang, period, max(due - now, MIN_PERIOD_S)


def clip_speed(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` scaled down to norm ``limit`` when it is longer (direction kept)."""
    v = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def _ms(seconds: float) -> int:
    return max(1, int(round(seconds * 1e3)))


def build_motion(franky: Any, form: str, position: np.ndarray, quat: np.ndarray,
                 lin: np.ndarray, ang: np.ndarray, period: float, due: float,
                 measured: tuple[np.ndarray, np.ndarray] | None = None,
                 velocity_gain: float = 10.0,
                 max_speed: tuple[float, float] = (np.inf, np.inf)) -> Any:
    """The franky motion of one tick's target in ``form`` (see the module docstring).

    Args:
        franky: the imported franky module.
        position / quat: the target pose (base frame).
        lin / ang: the stream's velocity at the target (m/s, rad/s, base frame).
        period: the stream's control period (s).
        due: how long from now the target is due (s).
        measured: the measured EE (position, quat), needed by ``velocity``.
        velocity_gain: ``velocity`` form's position-error gain (1/s).
        max_speed: (m/s, rad/s) every commanded velocity is scaled down to (a jump in the
            stream must not ask franky for a waypoint velocity beyond the robot's limits).

    Raises:
        ValueError: unknown ``form`` (the message lists the known ones).
    """
    f = franky
    affine = f.Affine(np.asarray(position, dtype=float), np.asarray(quat, dtype=float))
    if form == "replace":
        return f.CartesianMotion(affine, f.ReferenceType.Absolute)
    lin, ang = clip_speed(lin, max_speed[0]), clip_speed(ang, max_speed[1])
    twist = f.RobotVelocity(f.Twist(np.asarray(lin, dtype=float), np.asarray(ang, dtype=float)))
    if form in ("feedforward", "timed", "lookahead"):
        state = f.CartesianState(f.RobotPose(affine), twist)
        timed = None if form == "feedforward" else f.Duration(_ms(due))
        wps = [f.CartesianWaypoint(state, f.ReferenceType.Absolute, minimum_time=timed)]
        if form == "lookahead":  # a late next target finds the arm braking along the stream
            p2 = np.asarray(position, dtype=float) + 0.5 * np.asarray(lin) * period
            ahead = f.Affine(p2, np.asarray(quat, dtype=float))
            wps.append(f.CartesianWaypoint(f.CartesianState(f.RobotPose(ahead)),
                                           f.ReferenceType.Absolute,
                                           minimum_time=f.Duration(_ms(period))))
        return f.CartesianWaypointMotion(wps, return_when_finished=False)
    if form == "velocity":
        if measured is None:
            raise ValueError("stream form 'velocity' needs the measured EE pose")
        v = clip_speed(lin + velocity_gain * (np.asarray(position) - measured[0]), max_speed[0])
        w = clip_speed(ang + velocity_gain * rotation_vector(quat, measured[1]), max_speed[1])
        return f.CartesianVelocityMotion(f.RobotVelocity(f.Twist(v, w)),
                                         duration=f.Duration(_ms(2 * period)))
    raise ValueError(f"unknown franka stream form {form!r}; known forms: {list(STREAM_FORMS)}")
