"""Seam plans made one tick ahead: the base of a strategy whose seam plan depends only on the
command it starts from, the chunks and the configuration (``ruckig``, ``hermite``).

On the tick before a handover the core calls :meth:`AheadPlanned.ahead` once the command is
out (``ChunkExecutor.after_tick``); the seam tick's :meth:`AheadPlanned.take_over` returns that
plan when it was made for the same start command, chunks and settings (:func:`plan_key`), and
plans afresh otherwise (a newer chunk, a stop, a limiter correction, a measured start), so the
result is the same either way.
"""
from __future__ import annotations

from abc import abstractmethod

from hermite_vla_ros.executor.blend import BlendError
from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover, Transition


def plan_key(seam: Takeover) -> tuple:
    """What a plan depends on (not ``new.t_start``): the objects (the command, the chunks,
    the config and the limit arrays, never changed in place) and the values."""
    return (seam.start, seam.old, seam.new, seam.config, seam.vmax, seam.amax, seam.jmax,
            seam.start_pose is None, seam.duration_s, seam.control_period)


def same_key(a: tuple, b: tuple) -> bool:
    """Two :func:`plan_key` tuples name the same objects and equal values."""
    return all(x is y or (isinstance(x, (bool, float)) and x == y) for x, y in zip(a, b))


class AheadPlanned(SeamStrategy):
    """A strategy whose :meth:`plan` is a pure function of :func:`plan_key`'s inputs."""

    def __init__(self) -> None:
        self._ahead: tuple | None = None  # (key, transition) planned by ahead()

    @abstractmethod
    def plan(self, seam: Takeover) -> Transition | None:
        """The seam's transition (None: follow the new chunk at once).

        Raises:
            BlendError: planning failed.
        """

    def ahead(self, seam: Takeover) -> None:
        self._ahead = None
        try:
            self._ahead = (plan_key(seam), self.plan(seam))
        except BlendError:
            pass  # planned again at the seam, which reports it

    def clear(self) -> None:
        self._ahead = None

    def take_over(self, seam: Takeover) -> Transition | None:
        pre, self._ahead = self._ahead, None
        if pre is not None and same_key(pre[0], plan_key(seam)):
            return pre[1]  # the same plan: nothing it depends on changed since
        return self.plan(seam)
