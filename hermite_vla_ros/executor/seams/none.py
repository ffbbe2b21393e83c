"""``none``: plain concatenation; the new chunk is followed from its first tick (numpy only).

A jump at the seam is left to the executor's limiter (counted in ``stats.limit_hits``).
"""
from __future__ import annotations

from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover, Transition


class NoSeam(SeamStrategy):
    """Follow the new chunk at once, no seam treatment."""

    def take_over(self, seam: Takeover) -> Transition | None:
        return None
