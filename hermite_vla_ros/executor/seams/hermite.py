"""``hermite``: a cubic Hermite bridge from the last command onto the new chunk over
``blend_steps``, matching position and velocity at both ends (docs/method.md section 2 basis).

No limits are planned here; the executor's limiter checks every command.
"""
from __future__ import annotations

import numpy as np

from hermite_vla_ros.executor.motion import MotionState, Path
from hermite_vla_ros.executor.path import PoseSample
from hermite_vla_ros.executor.seams.ahead import AheadPlanned
from hermite_vla_ros.executor.seam_error import add_error, start_error
from hermite_vla_ros.executor.seams.base import Takeover, Transition
from policy_server.hermite.basis import hermite_basis


class HermiteBlend:
    """Cubic Hermite bridge over ``[t0, t0 + duration_s]``: the command is ``path(t) + e(t)``
    with ``e`` the cubic Hermite curve (docs/method.md basis) from the start's position and
    velocity error to zero, so position and velocity match at both ends (no limits here;
    the executor's limiter checks every command)."""

    within_limits = False

    def __init__(self, start: MotionState, path: Path, duration_s: float, h: float,
                 start_pose: tuple[np.ndarray, np.ndarray] | None = None) -> None:
        self.t0 = start.t
        self.path = path
        self.duration = float(duration_s)
        e0, de0, _, _ = start_error(start, path, h, start_pose)
        self.e0 = e0
        self.m0 = [d * self.duration for d in de0]

    def done(self, t: float) -> bool:
        return t - self.t0 >= self.duration - 1e-9

    def sample(self, t: float) -> PoseSample:
        u = min(max((t - self.t0) / self.duration, 0.0), 1.0)
        h00, h10, _, _ = (float(b) for b in hermite_basis(np.asarray(u)))
        return add_error(self.path, t, [h00 * e + h10 * m for e, m in zip(self.e0, self.m0)])


class HermiteSeam(AheadPlanned):
    """Bridge each seam with a :class:`HermiteBlend` (none when the new chunk continues the
    commanded motion exactly); planned a tick ahead (:mod:`.ahead`)."""

    def plan(self, seam: Takeover) -> Transition | None:
        if seam.continues_exactly():
            return None
        return HermiteBlend(seam.start, seam.new, seam.duration_s, seam.control_period,
                            seam.start_pose)
