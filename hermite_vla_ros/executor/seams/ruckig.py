"""``ruckig``: a jerk-limited transition onto the new chunk, arriving ``blend_steps`` later
(:class:`hermite_vla_ros.executor.blend.RuckigBlend`; longer only when the limits force it).
"""
from __future__ import annotations

from hermite_vla_ros.executor.blend import RuckigBlend
from hermite_vla_ros.executor.seams.ahead import AheadPlanned
from hermite_vla_ros.executor.seams.base import Takeover, Transition
from hermite_vla_ros.executor.seams.landing import LandingBlend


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

