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

import math

import numpy as np

from hermite_vla_ros.executor.blend import BlendError, continues
from hermite_vla_ros.executor.path import PoseSample
from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover, Transition
from hermite_vla_ros.executor.seams.ahead import plan_key, same_key
from hermite_vla_ros.executor.seams.landing import LandingBlend
from vla_contracts.rotations import from_rotvecs_f, qmul_f, rel_rotvecs_f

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


def seam_jump(old, new, s: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """The jump of plain concatenation at ``s``: pose ``dp = new(s) - old(s)`` and the
    difference ``dv`` of their central-difference chart velocities (step ``h`` s), both (n, 6)
    (translation m, m/s; rotation vector rad, rad/s). In plain floats (three path samples per
    chunk in one call each, :meth:`ChunkPath.samples_f`), the arithmetic of the numpy form
    element for element."""
    (pa, qa, _), (pa0, qa0, _), (pa1, qa1, _) = old.samples_f([s, s - h, s + h])
    (pb, qb, _), (pb0, qb0, _), (pb1, qb1, _) = new.samples_f([s, s - h, s + h])
    n = len(pa)
    rots = rel_rotvecs_f(list(zip(qb, qa)) + list(zip(qb1, qb0)) + list(zip(qa1, qa0)))
    h2 = 2 * h
    dp, dv = [], []
    for i in range(n):
        dp.append([b - a for a, b in zip(pa[i], pb[i])] + list(rots[i]))
        vb = [(b - a) / h2 for a, b in zip(pb0[i], pb1[i])] + [r / h2 for r in rots[n + i]]
        va = [(b - a) / h2 for a, b in zip(pa0[i], pa1[i])] + [r / h2 for r in rots[2 * n + i]]
        dv.append([b - a for a, b in zip(va, vb)])
    return np.array(dp), np.array(dv)


class CentredBridge:
    """The correction of the module docstring over ``[t_a, t_b]`` around ``s``."""

    within_limits = False

    def __init__(self, old, new, t_a: float, s: float, h: float,
                 jump: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.old, self.new = old, new
        self.t_a, self.s = t_a, s
        self.tau = 2.0 * (s - t_a)
        self.dp, self.dv = jump if jump is not None else seam_jump(old, new, s, h)
        self._dp_rows, self._dv_rows = self.dp.tolist(), self.dv.tolist()

    def done(self, t: float) -> bool:
        return t >= self.t_a + self.tau - 1e-9

    def sample(self, t: float) -> PoseSample:
        """In plain floats, the numpy form ``base + c`` / ``exp(c_rot) base`` element for
        element (``c`` the correction of the module docstring)."""
        S, I = _smoothstep((t - self.t_a) / self.tau)
        if t < self.s:
            path, ks, kv, sign = self.old, S, self.tau * I, 1.0
        else:
            path, ks, kv, sign = self.new, 1.0 - S, (t - self.s) - self.tau * I, -1.0
        (bp, bq, g), = path.samples_f([t])
        pos, rots = [], []
        for p_row, dp, dv in zip(bp, self._dp_rows, self._dv_rows):
            c = [x * ks + y * kv for x, y in zip(dp, dv)]
            if sign < 0:
                c = [-x for x in c]
            pos.append([a + b for a, b in zip(p_row, c[:3])])
            rots.append(tuple(c[3:]))
        quat = [qmul_f(e, q) for e, q in zip(from_rotvecs_f(rots), bq)]
        return PoseSample(np.array(pos), np.array(quat), path.gripper_at(g), rows=(pos, quat))


class CentredSeam(SeamStrategy):
    """Centre each seam on the running chunk's horizon end (module docstring)."""

    lead_share = 0.5
    """The next chunk takes over half a seam before the horizon end."""

    def __init__(self) -> None:
        self._jump: tuple | None = None  # (old, new, s, h, (dp, dv)) from prepare
        self._ahead: tuple | None = None  # (plan key, horizon end, exact, on old, landing)

    def prepare(self, old, new, horizon_end: float, control_period: float) -> None:
        if old is not None and math.isfinite(horizon_end):
            s, h = horizon_end - 0.5 * control_period, 0.5 * new.dt
            self._jump = (old, new, s, h, seam_jump(old, new, s, h))

    def ahead(self, seam: Takeover) -> None:
        """The checks that depend on the command (not on the takeover time), and the ruckig
        fallback when the predicted takeover cannot be centred."""
        self._ahead = None
        exact = seam.continues_exactly()
        on_old = None if exact or seam.old is None else continues(
            seam.start, seam.old, seam.control_period, ON_PATH_TOL)
        landing = None
        if not exact and self._centred(seam, on_old) is None:
            try:
                landing = LandingBlend(seam)
            except BlendError:
                pass  # planned again at the seam, which reports it
        self._ahead = (plan_key(seam), seam.horizon_end, exact, on_old, landing)

    def clear(self) -> None:
        self._jump = self._ahead = None

    def take_over(self, seam: Takeover) -> Transition | None:
        pre, self._ahead = self._ahead, None
        if pre is not None and not (same_key(pre[0], plan_key(seam))
                                    and pre[1] == seam.horizon_end):
            pre = None
        if pre[2] if pre is not None else seam.continues_exactly():
            return None
        bridge = self._centred(seam, pre[3] if pre is not None else None)
        if bridge is not None:
            return bridge
        return pre[4] if pre is not None and pre[4] is not None else LandingBlend(seam)

    def _centred(self, seam: Takeover, on_old: bool | None = None) -> CentredBridge | None:
        """The bridge, or None when the seam cannot be centred (``on_old``: whether the
        command is on the old chunk, when already known)."""
        old, s, t_a = seam.old, seam.horizon_end, seam.new.t_start  # the takeover tick
        h = seam.control_period
        if old is None or s is None or seam.start_pose is not None:
            return None
        if s - t_a < MIN_HALF_SHARE * 0.5 * seam.duration_s or s + seam.new.dt > old.end_time:
            return None
        if not (on_old if on_old is not None else continues(seam.start, old, h, ON_PATH_TOL)):
            return None
        # plain concatenation jumps between the ticks at s - h and s: centre the bridge there
        s, hs = s - 0.5 * h, 0.5 * seam.new.dt
        pre = self._jump
        jump = pre[4] if pre is not None and pre[0] is old and pre[1] is seam.new \
            and pre[2] == s and pre[3] == hs else None
        return CentredBridge(old, seam.new, t_a, s, hs, jump)
