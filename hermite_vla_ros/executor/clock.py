"""The executor's motion clock: monotonic, and immune to jumps of the node clock (pure Python).

The node hands the executor its clock (wall time, or sim time under ``use_sim_time``). Motion
(chunk schedules, the pose history, transitions, the limiter's step ``h``) runs on a *motion
clock* ``m = now + offset``. While the node clock ticks forward by at most ``max_gap_s``
per tick the offset stays constant, so motion time equals node time exactly. A tick whose
node time went backwards, or forward by more than ``max_gap_s``, is a *clock jump*: motion
advances by one nominal control period instead and the offset absorbs the jump, so the
command never steps (chunk stamps taken before the jump then no longer fit and are rejected
with a counted reason; the executor stops and resumes on fresh chunks).
"""
from __future__ import annotations

import math
from collections.abc import Callable


class MotionClock:
    """Map node time (s) to monotonic motion time (s) (see module docstring).

    Args:
        period_s: nominal control period, the motion step of a jumped tick (s).
        max_gap_s: largest forward node-clock step taken as real elapsed time (s).
    """

    def __init__(self, period_s: float, max_gap_s: float) -> None:
        self.period_s = float(period_s)
        self.max_gap_s = float(max_gap_s)
        self.offset = 0.0
        self.last_node: float | None = None
        self.jumps = 0
        self.last_jump_s = 0.0
        self._jumped = False  # a jump was noted since the last tick

    def reset(self, now: float) -> float:
        """Start over at node time ``now`` (offset 0); returns the motion time."""
        self.offset = 0.0
        self.last_node = float(now)
        self._jumped = False
        return float(now)

    def to_motion(self, t: float) -> float:
        """A node-clock time (e.g. a chunk stamp) in motion time, with the current offset."""
        return t + self.offset

    def note_jump(self, delta_s: float) -> None:
        """The node clock just jumped by ``delta_s`` (s) between ticks (reported by the clock's
        jump callback): shift the offset so that motion time does not move, and count it. The
        next tick then advances motion by one nominal period whatever its node time (it often
        comes exactly at the jumped-to time, which would otherwise read as a repeated tick)."""
        if self.last_node is None or not math.isfinite(delta_s):
            return
        self.offset -= delta_s
        self.last_node += delta_s
        self.jumps += 1
        self.last_jump_s = float(delta_s)
        self._jumped = True

    def jump_at(self, now: float, moving: Callable[[], bool]) -> float | None:
        """The node-clock step (s) a time ``now`` between two ticks (a chunk's arrival)
        shows to be a jump, judged as :meth:`advance` judges a tick (``moving()`` asked only
        for a long forward step), or None: the caller notes it (:meth:`note_jump`) before
        mapping a stamp taken on the jumped clock, which the next tick would otherwise do
        only after the stamp was mapped with the old offset."""
        if self.last_node is None or self._jumped or not math.isfinite(now):
            return None
        step = now - self.last_node
        if step < -1e-9 or (step > self.max_gap_s and moving()):
            return step
        return None

    def advance(self, now: float, moving: bool = True) -> float | None:
        """Motion time of a tick at node time ``now``; None for a repeated tick (``now`` equal
        to the last one: the caller repeats its command) or a non-finite ``now``. A long
        forward step while not ``moving`` (at rest, nothing running) is elapsed time, not a
        jump: nothing can step."""
        if not math.isfinite(now):
            return None
        if self.last_node is None:
            return self.reset(now)
        step = now - self.last_node
        if self._jumped:  # the first tick after a noted jump (often at the jumped-to time
            self._jumped = False  # itself: step 0) is a new tick, one nominal period on
            self.offset += self.period_s - step
            self.last_node = float(now)
            return now + self.offset
        if abs(step) <= 1e-9:
            return None
        if step < 0 or (step > self.max_gap_s and moving):
            self.jumps += 1
            self.last_jump_s = step
            self.offset += self.period_s - step
        self.last_node = float(now)
        return now + self.offset
