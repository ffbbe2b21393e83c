"""Planned motions to rest and to a pose (numpy + ruckig, no ROS), in the chart of
:mod:`hermite_vla_ros.executor.blend` (per arm position m, rotation vector rad).

- :class:`StopTrajectory`: decelerate to rest within the stop limits, then stand still.
  An acceleration above ``stop_max_acceleration`` at the start (inherited from upstream) is
  first brought back within it at the normal jerk limit (phase 1, at most ``amax / jmax``
  s; to zero when it points along the motion), then Ruckig's velocity interface brings the
  velocity to zero within the stop limits (phase 2).
- :class:`MoveTrajectory`: from rest to a target pose at rest (Ruckig position interface,
  velocity limit and stop acceleration/jerk limits), e.g. an episode reset on a real arm.
- :func:`stop_time_bound`: an upper bound on any stop's duration from a state within the
  limits, computed from the limits alone.
Constructors raise :class:`~hermite_vla_ros.executor.blend.BlendError` when Ruckig fails.
"""
from __future__ import annotations

import numpy as np
import ruckig

from hermite_vla_ros.executor.blend import (BlendError, from_chart, plan_ruckig, ruckig_input,
                                            to_chart)
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.path import PoseSample


def stop_time_bound(vmax: np.ndarray, amax: np.ndarray, jmax: np.ndarray,
                    stop_amax: np.ndarray, stop_jmax: np.ndarray) -> float:
    """Longest stop (s) from any state with ``|v| <= vmax`` and ``|a| <= amax`` (per DOF):
    phase 1 (``amax / jmax``), bringing an acceleration along the motion to zero
    (``A_s / J_s``, raising the speed by ``A_s^2 / (2 J_s)``), and the deceleration
    (``v / A_s + A_s / J_s``)."""
    a_s, j_s = np.minimum(stop_amax, amax), np.minimum(stop_jmax, jmax)
    t = amax / jmax + 2 * a_s / j_s + (vmax + a_s * a_s / (2 * j_s)) / a_s
    return float(np.max(t))


class StopTrajectory:
    """Jerk-limited deceleration to rest, then standstill (see module docstring).

    Args:
        start: current commanded motion (its velocity at ``start.t``: the planned trajectory's
            when it came from one, else the slope of its last divided differences).
        amax, jmax: per-DOF stop limits (6n,).
        jerk_limit: per-DOF normal jerk limit (6n,) of phase 1 (default ``jmax``).
    """

    within_limits = True
    """Planned within the limits (see :attr:`RuckigBlend.within_limits`)."""

    def __init__(self, start: MotionState, amax: np.ndarray, jmax: np.ndarray,
                 jerk_limit: np.ndarray | None = None) -> None:
        self.t0 = start.t
        self.q_ref = start.quat.copy()
        self.gripper = start.gripper.copy()
        n_dof = start.position.size * 2
        x0 = to_chart(start.position, start.quat, self.q_ref)
        cont = start.continuous_f()
        if cont is not None:
            v0, a0 = (np.array(x) for x in cont)
        else:  # divided differences -> state at start.t (second order, its own last step)
            v0 = np.array(start.slope_f(), dtype=float)
            a0 = start.acceleration.reshape(-1).astype(float)
        j1 = np.asarray(jmax if jerk_limit is None else jerk_limit, float)
        over = np.abs(a0) > amax
        a1 = np.where(over, np.where(a0 * v0 > 0, 0.0, np.sign(a0) * amax), a0)
        self.tau = float(np.max(np.abs(a1 - a0) / j1))
        self._x0, self._v0, self._a0 = x0, v0, a0
        self._j1 = (a1 - a0) / self.tau if self.tau > 0 else np.zeros_like(a0)
        x1, v1, _ = self._phase1(self.tau)
        inp = ruckig_input(n_dof, x1, v1, a1, np.maximum(np.abs(v1), 1e-3) * 2, amax, jmax)
        inp.control_interface = ruckig.ControlInterface.Velocity
        inp.target_velocity = [0.0] * n_dof
        inp.target_acceleration = [0.0] * n_dof
        self.traj = plan_ruckig(ruckig.Ruckig(n_dof), inp, "stop")
        self.duration = self.tau + self.traj.duration

    def _phase1(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        j = self._j1
        return (self._x0 + self._v0 * t + self._a0 * t * t / 2 + j * t ** 3 / 6,
                self._v0 + self._a0 * t + j * t * t / 2, self._a0 + j * t)

    def _at(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tau = min(max(t - self.t0, 0.0), self.duration)
        if tau < self.tau:
            return self._phase1(tau)
        return tuple(np.asarray(z) for z in self.traj.at_time(tau - self.tau))

    def done(self, t: float) -> bool:
        return t - self.t0 >= self.duration - 1e-9

    def sample(self, t: float) -> PoseSample:
        p, q = from_chart(self._at(t)[0], self.q_ref)
        return PoseSample(p, q, self.gripper.copy())

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Continuous velocity and acceleration (n, 6) at ``t``."""
        _, v, a = self._at(t)
        n = len(v) // 6
        return v.reshape(n, 6), a.reshape(n, 6)


class MoveTrajectory:
    """From rest at ``start`` to rest at ``target`` (poses (n, 3) / (n, 4), grippers (n,)),
    time-optimal within ``vmax`` and the stop acceleration/jerk limits, all DOFs phase-
    synchronised where Ruckig can (a straight line in the chart), starting at ``t0`` (s)."""

    within_limits = True

    def __init__(self, t0: float, start: PoseSample, target: PoseSample, vmax: np.ndarray,
                 amax: np.ndarray, jmax: np.ndarray) -> None:
        self.t0 = float(t0)
        self.target = PoseSample(target.position.copy(), target.quat.copy(),
                                 target.gripper.copy())
        self.q_ref = target.quat.copy()
        self.g0, self.g1 = start.gripper.copy(), target.gripper.copy()
        x0 = to_chart(start.position, start.quat, self.q_ref)
        x1 = to_chart(target.position, target.quat, self.q_ref)
        n_dof = x0.size
        inp = ruckig_input(n_dof, x0, np.zeros(n_dof), np.zeros(n_dof), vmax, amax, jmax)
        inp.target_position = list(map(float, x1))
        inp.target_velocity = [0.0] * n_dof
        inp.target_acceleration = [0.0] * n_dof
        inp.synchronization = ruckig.Synchronization.Phase
        try:
            self.traj = plan_ruckig(ruckig.Ruckig(n_dof), inp, "move to pose")
        except BlendError:
            inp.synchronization = ruckig.Synchronization.Time
            self.traj = plan_ruckig(ruckig.Ruckig(n_dof), inp, "move to pose")
        self.duration = self.traj.duration

    def done(self, t: float) -> bool:
        return t - self.t0 >= self.duration - 1e-9

    def _tau(self, t: float) -> float:
        return min(max(t - self.t0, 0.0), self.duration)

    def sample(self, t: float) -> PoseSample:
        tau = self._tau(t)
        x, _, _ = self.traj.at_time(tau)
        p, q = from_chart(np.asarray(x), self.q_ref)
        f = tau / self.duration if self.duration > 0 else 1.0
        return PoseSample(p, q, self.g0 + f * (self.g1 - self.g0))

    def state(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Continuous velocity and acceleration (n, 6) at ``t``."""
        _, v, a = self.traj.at_time(self._tau(t))
        n = len(v) // 6
        return np.asarray(v).reshape(n, 6), np.asarray(a).reshape(n, 6)
