"""``centred``: the seam's jump smoothed symmetrically around the running chunk's horizon end.

Plain concatenation (``none``) follows the old chunk up to its horizon end (``W`` steps after
it took over) and the new one from the tick at the horizon end on, so its path jumps between
that tick and the one before, at ``s`` = the horizon end minus half a control period: by
``dp = new(s) - old(s)`` in pose and ``dv = new'(s) - old'(s)`` in velocity (translation and
rotation vector per arm). This strategy takes the new chunk over half a seam early (the core
does it, asked by :attr:`CentredSeam.lead_share`, and requests chunks that much earlier), at
the tick ``t_a``, and follows the same piecewise path plus a correction that cancels the
jump, spread evenly on both sides of ``s`` over ``[t_a, t_b = 2 s - t_a]``:

    before s:  old(t) + dp S(u) + dv tau I(u)
    after s:   new(t) - dp (1 - S(u)) - dv ((t - s) - tau I(u))

with ``tau = t_b - t_a``, ``u = (t - t_a) / tau``, ``S`` the quintic smoothstep
(``10u^3 - 15u^4 + 6u^5``: zero velocity and acceleration at both ends) and ``I`` its integral
(``I(1) = 1/2``), so position and velocity are continuous at ``s`` and the correction starts
and ends at rest. The deviation from plain concatenation is the correction alone: at most
half the jump, where a seam that starts at the horizon end deviates by the whole jump
(``hermite-vla replay BAG --bound``: the least deviation any blend can have).

Falls back to the ``ruckig`` landing seam (which starts where the command is) when the seam
cannot be centred: no old chunk, the new chunk came less than a quarter seam before the
horizon end, the old chunk ends before it, the seam starts from a measured pose, or the
command is not on the old chunk (a limiter correction, a transition still running). No limits
are planned here; the executor's final limiter checks every command. Times in seconds,
poses in metres and xyzw quaternions.
"""
from __future__ import annotations

import numpy as np

from hermite_vla_ros.executor.blend import continues
from hermite_vla_ros.executor.fastrot import from_rel_rotvec, rel_rotvec
from hermite_vla_ros.executor.path import PoseSample
from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover, Transition
from hermite_vla_ros.executor.seams.ruckig import LandingBlend

ON_PATH_TOL = 1e-7
"""Position (m) and per-tick velocity error (m) under which the command is on the old chunk."""

MIN_HALF_SHARE = 0.5
"""A seam is centred only if at least this share of its half length lies before the horizon
end (a chunk that came later gets the ruckig seam)."""


def _smoothstep(u: float) -> tuple[float, float]:
    """Quintic smoothstep ``S(u)`` and its integral ``I(u)`` on [0, 1] (clamped)."""
    u = min(max(u, 0.0), 1.0)
    u3 = u * u * u
    return u3 * (10.0 - 15.0 * u + 6.0 * u * u), u3 * u * (2.5 - 3.0 * u + u * u)


def _chart_velocity(path, t: float, h: float) -> np.ndarray:
    """Central-difference chart velocity (n, 6) of ``path`` at ``t`` (step ``h`` s)."""
    a, b = path.sample(t - h), path.sample(t + h)
    return np.concatenate([(b.position - a.position) / (2 * h),
                           rel_rotvec(b.quat, a.quat) / (2 * h)], axis=-1)


class CentredBridge:
    """The correction of the module docstring over ``[t_a, t_b]`` around ``s``."""

    within_limits = False

    def __init__(self, old, new, t_a: float, s: float, h: float) -> None:
        self.old, self.new = old, new
        self.t_a, self.s = t_a, s
        self.tau = 2.0 * (s - t_a)
        a, b = old.sample(s), new.sample(s)
        self.dp = np.concatenate([b.position - a.position, rel_rotvec(b.quat, a.quat)], -1)
        self.dv = _chart_velocity(new, s, h) - _chart_velocity(old, s, h)

    def done(self, t: float) -> bool:
        return t >= self.t_a + self.tau - 1e-9

    def sample(self, t: float) -> PoseSample:
        S, I = _smoothstep((t - self.t_a) / self.tau)
        if t < self.s:
            base, c = self.old.sample(t), self.dp * S + self.dv * (self.tau * I)
        else:
            base = self.new.sample(t)
            c = -(self.dp * (1.0 - S) + self.dv * ((t - self.s) - self.tau * I))
        return PoseSample(base.position + c[:, :3], from_rel_rotvec(c[:, 3:], base.quat),
                          base.gripper)


class CentredSeam(SeamStrategy):
    """Centre each seam on the running chunk's horizon end (module docstring)."""

    lead_share = 0.5
    """The next chunk takes over half a seam before the horizon end."""

    def take_over(self, seam: Takeover) -> Transition | None:
        if seam.continues_exactly():
            return None
        bridge = self._centred(seam)
        return bridge if bridge is not None else LandingBlend(seam)

    @staticmethod
    def _centred(seam: Takeover) -> CentredBridge | None:
        old, s, t_a = seam.old, seam.horizon_end, seam.new.t_start  # the takeover tick
        h = seam.control_period
        if old is None or s is None or seam.start_pose is not None:
            return None
        if s - t_a < MIN_HALF_SHARE * 0.5 * seam.duration_s or s + seam.new.dt > old.end_time:
            return None
        if not continues(seam.start, old, h, ON_PATH_TOL):
            return None
        # plain concatenation jumps between the ticks at s - h and s: centre the bridge there
        return CentredBridge(old, seam.new, t_a, s - 0.5 * h, 0.5 * seam.new.dt)
