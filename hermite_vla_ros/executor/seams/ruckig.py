"""``ruckig``: a jerk-limited transition onto the new chunk, arriving ``blend_steps`` later
(:class:`hermite_vla_ros.executor.blend.RuckigBlend`; longer only when the limits force it).
"""
from __future__ import annotations

from hermite_vla_ros.executor.blend import BlendError, RuckigBlend
from hermite_vla_ros.executor.path import LandingPath
from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover, Transition


class RuckigSeam(SeamStrategy):
    """Plan a Ruckig error-space transition at each seam (none when the new chunk continues
    the commanded motion exactly)."""

    def __init__(self) -> None:
        self._ahead: tuple | None = None  # (key, transition) planned by ahead()

    def ahead(self, seam: Takeover) -> None:
        self._ahead = None
        try:
            self._ahead = (plan_key(seam), self.take_over(seam))
        except BlendError:
            pass  # take_over plans again at the seam and reports it there

    def clear(self) -> None:
        self._ahead = None

    def take_over(self, seam: Takeover) -> Transition | None:
        pre, self._ahead = self._ahead, None
        if pre is not None and same_key(pre[0], plan_key(seam)):
            return pre[1]  # the same plan: nothing it depends on changed since
        if seam.continues_exactly():
            return None
        profile = seam.config.blend_profile
        if profile == "landing":
            return LandingBlend(seam)
        return RuckigBlend(seam.start, seam.new, seam.duration_s, seam.control_period,
                           seam.vmax, seam.amax, seam.jmax, seam.start_pose, soft=profile)


def plan_key(seam: Takeover) -> tuple:
    """What the plan depends on (not ``new.t_start``): the objects (the command, the chunks,
    the config and the limit arrays, never changed in place) and the values."""
    return (seam.start, seam.old, seam.new, seam.config, seam.vmax, seam.amax, seam.jmax,
            seam.start_pose is None, seam.duration_s, seam.control_period)


def same_key(a: tuple, b: tuple) -> bool:
    """Two :func:`plan_key` tuples name the same objects and equal values."""
    return all(x is y or (isinstance(x, (bool, float)) and x == y) for x, y in zip(a, b))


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
