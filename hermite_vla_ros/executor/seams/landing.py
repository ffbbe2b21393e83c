"""The ``landing`` seam profile, shared by the ``ruckig`` and ``centred`` strategies (no
strategy owns it): its reference :class:`LandingPath`, a path's constant-acceleration
extension through its state at the landing time (plain floats, like the paths of
:mod:`hermite_vla_ros.executor.path`), and :class:`LandingBlend`, the Ruckig seam onto it.
Positions m, quaternions xyzw, times s; ``n`` = number of arms."""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from hermite_vla_ros.executor.blend import RuckigBlend
from hermite_vla_ros.executor.path import FloatSample, PoseSample, gripper_of, samples_f
from hermite_vla_ros.executor.seams.base import Takeover
from vla_contracts.rotations import from_rotvecs_f, qmul_f, rel_rotvecs_f

if TYPE_CHECKING:
    from hermite_vla_ros.executor.path import ChunkPath, FunctionPath, HoldPath


class LandingPath:
    """The constant-acceleration extension of a path through its state at ``t_land`` (s):
    ``p(t) = p_L + v_L d + a_L d^2 / 2`` with ``d = t - t_land``, ``q(t) = exp(d w_L) q_L``,
    gripper the path's at ``t_land``; ``v_L``, ``a_L``, ``w_L`` from forward differences over
    ``h`` (the motion the path continues with after ``t_land``; second order in ``h``).

    A seam planned onto this reference (instead of the chunk itself) arrives at the chunk's
    landing pose, velocity and acceleration without copying the chunk's own step-to-step
    wiggles inside the seam window (they are the noise floor of the windowed seam metric).
    Computed in plain floats (rows per arm)."""

    def __init__(self, path: "ChunkPath | HoldPath | FunctionPath", t_land: float,
                 h: float) -> None:
        self.t_land = float(t_land)
        s0, s1, s2 = samples_f(path, [t_land + k * h for k in (0, 1, 2)])
        self._p, self._q = s0[0], s0[1]
        self._gripper = gripper_of(path, s0[2])
        hh = h * h
        self._a = [[(c - 2 * b + a) / hh for a, b, c in zip(r0, r1, r2)]
                   for r0, r1, r2 in zip(s0[0], s1[0], s2[0])]
        self._v = [[(b - a) / h - 0.5 * h * acc for a, b, acc in zip(r0, r1, ra)]
                   for r0, r1, ra in zip(s0[0], s1[0], self._a)]
        self._w = [[x / h for x in w] for w in rel_rotvecs_f(list(zip(s1[1], s0[1])))]
        self._memo: dict[float, FloatSample] = {}

    def samples_f(self, times: list[float]) -> list[FloatSample]:
        """:meth:`sample` at ``times`` (s) in plain floats (one sin/cos call)."""
        out, rots, slots, memo = [], [], [], self._memo
        for t in times:
            hit = memo.get(t)
            if hit is not None:
                out.append(hit)
                continue
            d = t - self.t_land
            dd = 0.5 * d * d
            pos = [[p + d * v + dd * a for p, v, a in zip(rp, rv, ra)]
                   for rp, rv, ra in zip(self._p, self._v, self._a)]
            if d != 0.0:
                slots.append((len(out), len(rots)))
                rots.extend([d * x for x in w] for w in self._w)
                out.append((pos, None, t))
            else:
                out.append(memo.setdefault(t, (pos, self._q, None)))
        if slots:
            qs = from_rotvecs_f(rots)
            for i, k in slots:
                t = out[i][2]
                out[i] = memo[t] = (out[i][0],
                                    [qmul_f(qs[k + a], q) for a, q in enumerate(self._q)], None)
        if len(memo) > 16:
            memo.clear()
        return out

    def gripper_at(self, token: object) -> np.ndarray:
        """The path's gripper at ``t_land`` (n,) (a copy)."""
        return self._gripper.copy()

    def sample(self, t: float) -> PoseSample:
        pos, quat, _ = self.samples_f([t])[0]
        return PoseSample(np.array(pos), np.array(quat), self._gripper.copy(), rows=(pos, quat))

    def velocity_f(self, t: float) -> list[float]:
        """:meth:`velocity` flat (6n,) in plain floats."""
        d, out = t - self.t_land, []
        for rv, ra, w in zip(self._v, self._a, self._w):
            out += [v + d * a for v, a in zip(rv, ra)]
            out += w
        return out

    def velocity(self, t: float) -> np.ndarray:
        return np.array(self.velocity_f(t)).reshape(-1, 6)


class LandingBlend(RuckigBlend):
    """``landing`` profile: the least-peak-acceleration Ruckig seam onto the new chunk's
    :class:`LandingPath` at ``t0 + duration`` (its landing
    pose and velocity, without the chunk's own wiggles inside the window); then the chunk.
    Falls back to the ``min_acceleration`` seam onto the chunk (where a late arrival is
    harmless) when the plan is longer than asked: the extension would be landed on late, after
    the chunk has left it."""

    def __init__(self, seam: Takeover) -> None:
        t_land = seam.start.t + seam.duration_s
        ref = LandingPath(seam.new, t_land, seam.control_period)
        args = (seam.duration_s, seam.control_period, seam.vmax, seam.amax, seam.jmax,
                seam.start_pose)
        super().__init__(seam.start, ref, *args, soft="min_acceleration")
        if self.duration > seam.duration_s + 1e-9:  # landed late: the chunk moved on
            super().__init__(seam.start, seam.new, *args, soft="min_acceleration")
