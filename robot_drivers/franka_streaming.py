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
  exactly when it is due; with nothing after it franky holds the pose when the next target
  is late, a velocity step (a real FR3 reflexes on such discontinuities).
- ``lookahead``: ``timed`` plus a second waypoint at rest, half a period's travel further
  along the stream and one period later: a late target finds the arm braking smoothly.
- ``predict``: ``timed``, then the next target extrapolated one period along the stream
  (position, velocity and rotation to second order), then the brake point after that: a
  target that comes a little late finds the arm still on the stream's path, one that does
  not come finds it braking to rest one and a half periods' travel on (within the workspace
  box). franky plans one waypoint at a time, so the later waypoints do not change the first
  segment.
- ``velocity``: a ``CartesianVelocityMotion`` whose twist is the stream's velocity plus a
  proportional correction (``velocity_gain``, 1/s) of where the *commanded* pose would be
  at the due time against the target.

Timing: the motion starts at franky's next 1 kHz cycle, and libfranka low-pass filters the
command (first order, ``cutoff_frequency``), which delays it by ``1 / (2 pi f_c)`` (1.6 ms
at franky's default 100 Hz); :func:`command_latency` is that sum, and the timed forms plan
to arrive that much before the due time (the filtered command then arrives on time). franky
durations are whole milliseconds, so the waypoint is moved along the stream's velocity to
where the stream is at the rounded arrival time.

The stream's period and due times are estimated from the arrival times on a regular grid
(:class:`TargetRate`), its velocity by finite differences of consecutive targets over the
estimated period. ``scripts/franka_track_circle.py`` measures every form.

Units: metres, radians, seconds; quaternions x, y, z, w.
"""
from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

STREAM_FORMS = ("replace", "feedforward", "timed", "lookahead", "predict", "velocity")
MIN_PERIOD_S = 0.002  # franky durations are whole milliseconds
MAX_PERIOD_S = 0.2  # a longer gap between targets is a new stream, not a period
CONTROL_CYCLE_S = 0.001  # libfranka's control period
NO_FILTER_HZ = 1000.0  # libfranka's kMaxCutoffFrequency: the low-pass filter is off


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


def rotate(quat: np.ndarray, rotvec: np.ndarray) -> np.ndarray:
    """``quat`` turned by the rotation vector ``rotvec`` (rad, base frame): exp(rotvec) * quat."""
    rotvec = np.asarray(rotvec, dtype=float)
    a = float(np.linalg.norm(rotvec))
    axis = rotvec / a if a > 1e-12 else np.zeros(3)
    turn = np.concatenate([np.sin(a / 2) * axis, [np.cos(a / 2)]])
    return _quat_mul(turn, np.asarray(quat, dtype=float))


def command_latency(cutoff_frequency: float, pickup_s: float = CONTROL_CYCLE_S) -> float:
    """How long (s) after ``robot.move`` a planned pose reaches the robot: ``pickup_s`` until
    franky starts the motion plus the lag ``1 / (2 pi f_c)`` of libfranka's first-order
    low-pass filter at ``cutoff_frequency`` Hz (none at ``NO_FILTER_HZ`` or above)."""
    lag = 0.0 if cutoff_frequency >= NO_FILTER_HZ else 1.0 / (2 * np.pi * cutoff_frequency)
    return pickup_s + lag


@dataclass
class TargetRate:
    """Velocity, period and due time of a target stream.

    ``update(position, quat, now)`` returns ``(linear m/s, angular rad/s, period s, due s)``:
    the velocity at the newest target (backward difference of the last two targets over the
    period plus half a period of the backward acceleration, a second-order estimate), the
    period and how long from ``now`` the target is due. The targets are ticks of a regular
    grid that arrive late by a varying latency: the period is the least-squares slope of the
    last ``window`` arrival times (before the newest) against their tick numbers (the clock's
    jitter averages out instead of entering every velocity), the grid's phase the earliest
    of the last ``phase_window`` arrivals (each
    tick is due one period after the grid's tick, so a target that arrives late is due
    sooner and the arm keeps the stream's timing). A missed tick counts as two periods; an
    arrival more than half a period after the grid restarts the grid at it; a gap longer
    than ``MAX_PERIOD_S`` restarts the stream at rest. ``acceleration`` is the last backward
    acceleration (m/s^2 then rad/s^2).
    """

    window: int = 60  # arrivals (ticks) the period is estimated from
    phase_window: int = 15  # the latest arrivals the grid's phase is the earliest of
    _arrivals: deque = field(default_factory=deque, init=False, repr=False)  # (tick, s)
    _last: tuple | None = field(default=None, init=False, repr=False)  # (pos, quat)
    _period: float | None = field(default=None, init=False, repr=False)
    _vel: np.ndarray | None = field(default=None, init=False, repr=False)

    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(6), init=False)

    def __post_init__(self) -> None:
        if self.window < 2 or not 1 <= self.phase_window <= self.window:
            raise ValueError(f"TargetRate.window = {self.window}, phase_window = "
                             f"{self.phase_window}: need window >= 2 and "
                             "1 <= phase_window <= window")

    def reset(self) -> None:
        """Forget the stream (after a fault, a hold or a long gap)."""
        self._arrivals.clear()
        self._last, self._period, self._vel = None, None, None
        self.acceleration = np.zeros(6)

    def _fit(self) -> None:
        """The period: the slope of the arrivals before the newest (a late newest one would
        tilt it), of the only interval while there is one."""
        arrivals = list(self._arrivals)
        ticks, times = np.array(arrivals[:-1] if len(arrivals) > 2 else arrivals, dtype=float).T
        dk = ticks - ticks.mean()
        self._period = float(np.clip(np.dot(dk, times - times.mean()) / np.dot(dk, dk),
                                     MIN_PERIOD_S, MAX_PERIOD_S))

    def update(self, position: np.ndarray, quat: np.ndarray, now: float
               ) -> tuple[np.ndarray, np.ndarray, float, float]:
        position, quat = np.asarray(position, dtype=float), np.asarray(quat, dtype=float)
        if self._arrivals and not 0.0 < now - self._arrivals[-1][1] <= MAX_PERIOD_S:
            self.reset()
        steps = 1
        if self._arrivals:
            gap = now - self._arrivals[-1][1]
            if self._period is not None:
                steps = max(1, int(round(gap / self._period)))
            self._arrivals.append((self._arrivals[-1][0] + steps, now))
            while len(self._arrivals) > self.window:
                self._arrivals.popleft()
            self._fit()
        else:
            self._arrivals.append((0, now))
        period = self._period or MIN_PERIOD_S
        lin, ang = np.zeros(3), np.zeros(3)
        if self._last is not None:
            p1, q1 = self._last
            back = np.concatenate([position - p1, rotation_vector(quat, q1)]) / (steps * period)
            self.acceleration = (np.zeros(6) if self._vel is None
                                 else (back - self._vel) / period)
            est = back + 0.5 * period * self.acceleration
            lin, ang = est[:3], est[3:]
            self._vel = back
        self._last = (position, quat)
        tick = self._arrivals[-1][0]
        recent = list(self._arrivals)[-self.phase_window:]
        phase = min(t - (k - tick) * period for k, t in recent)  # grid time of tick
        if now - phase > 0.5 * period:  # far behind the grid: the stream's phase moved
            self._arrivals.clear()
            self._arrivals.append((tick, now))
            phase = now
        return lin, ang, period, max(phase + period - now, MIN_PERIOD_S)


def clip_speed(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` scaled down to norm ``limit`` when it is longer (direction kept)."""
    v = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(v))
    return v * (limit / n) if n > limit else v


def _ms(seconds: float) -> int:
    return max(1, int(round(seconds * 1e3)))


def _waypoint(f: Any, position: np.ndarray, quat: np.ndarray, minimum_s: float,
              lin: np.ndarray | None = None, ang: np.ndarray | None = None) -> Any:
    pose = f.RobotPose(f.Affine(np.asarray(position, dtype=float), np.asarray(quat, dtype=float)))
    state = (f.CartesianState(pose) if lin is None else f.CartesianState(
        pose, f.RobotVelocity(f.Twist(np.asarray(lin, dtype=float), np.asarray(ang, dtype=float)))))
    return f.CartesianWaypoint(state, f.ReferenceType.Absolute,
                               minimum_time=f.Duration(_ms(minimum_s)))


def build_motion(franky: Any, form: str, position: np.ndarray, quat: np.ndarray,
                 lin: np.ndarray, ang: np.ndarray, period: float, due: float,
                 commanded: tuple[np.ndarray, np.ndarray] | None = None,
                 velocity_gain: float = 10.0,
                 max_speed: tuple[float, float] = (np.inf, np.inf), *,
                 latency: float = 0.0, acceleration: np.ndarray | None = None,
                 clamp: Callable[[np.ndarray], np.ndarray] | None = None) -> Any:
    """The franky motion of one tick's target in ``form`` (see the module docstring).

    Args:
        franky: the imported franky module.
        position / quat: the target pose (base frame).
        lin / ang: the stream's velocity at the target (m/s, rad/s, base frame).
        period: the stream's control period (s).
        due: how long from now the target is due (s).
        commanded: the robot's commanded EE (position, quat) (``O_T_EE_c``), needed by
            ``velocity``.
        velocity_gain: ``velocity`` form's position-error gain (1/s).
        max_speed: (m/s, rad/s) every commanded velocity is scaled down to (a jump in the
            stream must not ask franky for a waypoint velocity beyond the robot's limits).
        latency: how long (s) a planned pose takes to reach the robot
            (:func:`command_latency`); the timed forms plan to arrive that much earlier.
        acceleration: the stream's acceleration (6,) (m/s^2, rad/s^2; ``predict``
            extrapolates with it; None: zero).
        clamp: maps a position into the workspace box (the timed forms pass their waypoints
            through it: the whole-ms shift and the extrapolation must not leave the box;
            None: no box).

    Raises:
        ValueError: unknown ``form`` (the message lists the known ones), or ``velocity``
            without ``commanded``.
    """
    f = franky
    position, quat = np.asarray(position, dtype=float), np.asarray(quat, dtype=float)
    if form == "replace":
        return f.CartesianMotion(f.Affine(position, quat), f.ReferenceType.Absolute)
    lin, ang = clip_speed(lin, max_speed[0]), clip_speed(ang, max_speed[1])
    box = clamp or (lambda p: p)
    if form == "feedforward":
        state = f.CartesianState(f.RobotPose(f.Affine(position, quat)),
                                 f.RobotVelocity(f.Twist(lin, ang)))
        return f.CartesianWaypointMotion(
            [f.CartesianWaypoint(state, f.ReferenceType.Absolute)], return_when_finished=False)
    arrive = max(due - latency, MIN_PERIOD_S)
    if form in ("timed", "lookahead", "predict"):
        shift = _ms(arrive) * 1e-3 - arrive  # franky's whole milliseconds: move along
        p1, q1 = box(position + lin * shift), rotate(quat, ang * shift)
        wps = [_waypoint(f, p1, q1, arrive, lin, ang)]
        step = _ms(period) * 1e-3
        if form == "lookahead":  # a late next target finds the arm braking along the stream
            wps.append(_waypoint(f, box(p1 + 0.5 * lin * step), q1, step))
        elif form == "predict":  # the next target extrapolated, then the brake point
            acc = np.zeros(6) if acceleration is None else np.asarray(acceleration, dtype=float)
            p2 = p1 + lin * step + 0.5 * acc[:3] * step ** 2
            q2 = rotate(q1, ang * step + 0.5 * acc[3:] * step ** 2)
            v2 = clip_speed(lin + acc[:3] * step, max_speed[0])
            w2 = clip_speed(ang + acc[3:] * step, max_speed[1])
            inside = box(p2)
            if not np.allclose(inside, p2):  # the box's face: arrive there at rest
                v2, w2 = np.zeros(3), np.zeros(3)
            wps.append(_waypoint(f, inside, q2, step, v2, w2))
            wps.append(_waypoint(f, box(inside + 0.5 * v2 * step), q2, step))
        return f.CartesianWaypointMotion(wps, return_when_finished=False)
    if form == "velocity":
        if commanded is None:
            raise ValueError("stream form 'velocity' needs the commanded EE pose")
        err = position - np.asarray(commanded[0], dtype=float) - lin * arrive
        rot = rotation_vector(quat, commanded[1]) - ang * arrive
        v = clip_speed(lin + velocity_gain * err, max_speed[0])
        w = clip_speed(ang + velocity_gain * rot, max_speed[1])
        return f.CartesianVelocityMotion(f.RobotVelocity(f.Twist(v, w)),
                                         duration=f.Duration(_ms(2 * period)))
    raise ValueError(f"unknown franka stream form {form!r}; known forms: {list(STREAM_FORMS)}")
