"""``ruckig``: a jerk-limited transition onto the new chunk, arriving ``blend_steps`` later
(:class:`hermite_vla_ros.executor.blend.RuckigBlend`; longer only when the limits force it).
"""
from __future__ import annotations

from hermite_vla_ros.executor.blend import RuckigBlend
from hermite_vla_ros.executor.path import LandingPath
from hermite_vla_ros.executor.seams.ahead import AheadPlanned
from hermite_vla_ros.executor.seams.base import Takeover, Transition


class RuckigSeam(AheadPlanned):
    """Plan a Ruckig error-space transition at each seam (none when the new chunk continues
    the commanded motion exactly); planned a tick ahead (:mod:`.ahead`)."""

    def plan(self, seam: Takeover) -> Transition | None:
        if seam.continues_exactly():
            return None
        profile = seam.config.blend_profile
        if profile == "landing":
            return LandingBlend(seam)
        return RuckigBlend(seam.start, seam.new, seam.duration_s, seam.control_period,
                           seam.vmax, seam.amax, seam.jmax, seam.start_pose, soft=profile)


class LandingBlend(RuckigBlend):
    """``landing`` profile: the least-peak-acceleration Ruckig seam onto the new chunk's
    :class:`~hermite_vla_ros.executor.path.LandingPath` at ``t0 + duration`` (its landing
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
