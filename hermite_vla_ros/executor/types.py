"""Result and command types of the chunk executor core (pure Python / numpy)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from vla_contracts.poses import EETarget

ExecutorState = Literal["idle", "running", "stopping", "moving", "holding"]
"""``idle``: no pose seen yet (reset not called), nothing is commanded; ``running``: executing
chunks (including seam transitions); ``stopping``: jerk-limited deceleration to rest (watchdog
or stop request); ``moving``: a planned move to a pose (``move_to``, e.g. an episode reset on
a real arm); ``holding``: at rest on the last commanded pose."""

REJECT_REASONS: tuple[str, ...] = (
    "bad_shape", "non_finite", "delta_too_large", "gripper_out_of_range", "not_running",
    "older_than_current", "out_of_order", "stale", "future_stamp", "too_late", "malformed_msg",
    "bad_stamp",
)
"""Every reason a chunk can be discarded for (``ChunkExecutor.rejections`` keys)."""


LIMIT_KINDS: tuple[str, ...] = ("velocity", "acceleration", "jerk", "final", "workspace_brake",
                                 "braking", "workspace_clip")
"""``limit_hits`` keys: ticks whose reference exceeded velocity/acceleration/jerk (replaced by a
transition), ticks the final limiter changed (``final``: the velocity/acceleration/jerk
interval; ``workspace_brake``: braking before the box; ``braking``: an axis followed its
braking trajectory, no command nearer the wish keeping the limits on every later tick), and
ticks whose position had to be clipped to the box (``workspace_clip``: round-off only, an
error)."""


@dataclass(frozen=True)
class SubmitResult:
    """What happened to a submitted chunk.

    Attributes:
        accepted: the chunk will be (or is being) executed.
        reason: "" when accepted, else one of :data:`REJECT_REASONS`.
        detail: human-readable explanation naming the bad value and what is allowed.
        skipped_steps: steps already elapsed at submission (scheduled before ``now``).
        seq: sequence number given to an accepted chunk (0 when rejected).
    """

    accepted: bool
    reason: str = ""
    detail: str = ""
    skipped_steps: int = 0
    seq: int = 0


@dataclass(frozen=True)
class TickCommand:
    """The executor's output for one control tick.

    Attributes:
        stamp: tick time (s).
        state: see :data:`ExecutorState`.
        targets: per-arm absolute EE target (pose in base frame, gripper 0..1); None while
            ``idle`` (nothing may be commanded before a pose has been seen).
        is_seam: this is the first tick taken from a new chunk (a handover).
        seam_stamp: stamp of that tick (= ``stamp``) when ``is_seam``, else None.
        request_chunk: the caller should ask the policy for a new chunk now.
        chunk_seq: sequence number of the newest chunk in use (0 = none).
        skipped_steps: at a seam, steps of the new chunk skipped by latency alignment.
        limited: a velocity/acceleration/jerk or workspace limit altered this command.
        motion_time: the executor's monotonic motion clock at this tick (s); its increments
            equal the node clock's while that ticks regularly (see executor/clock.py).
    """

    stamp: float
    state: ExecutorState
    targets: dict[str, EETarget] | None
    is_seam: bool = False
    seam_stamp: float | None = None
    request_chunk: bool = False
    chunk_seq: int = 0
    skipped_steps: int = 0
    limited: bool = False
    motion_time: float = 0.0


@dataclass
class ExecutorStats:
    """Counters and estimates for diagnostics (all since the last ``reset``)."""

    chunks_accepted: int = 0
    chunks_executed: int = 0
    seams: int = 0
    requests: int = 0
    skipped_steps_total: int = 0
    last_skipped_steps: int = 0
    rejections: dict[str, int] = field(default_factory=lambda: {r: 0 for r in REJECT_REASONS})
    limit_hits: dict[str, int] = field(default_factory=lambda: {k: 0 for k in LIMIT_KINDS})
    watchdog_stops: int = 0
    ruckig_errors: int = 0
    replans: int = 0
    clock_jumps: int = 0
    last_clock_jump_s: float = 0.0
    late_ticks: int = 0  # ticks after a gap over late_tick_factor periods: resumed from rest
    last_late_tick_s: float = 0.0  # the last such gap (s)
    last_reject: str = ""

    def as_values(self) -> dict[str, str]:
        """Counters as flat string key/values (``rejected.<reason>``, ``limit_hits.<kind>``)."""
        out = {"chunks_accepted": str(self.chunks_accepted),
               "chunks_executed": str(self.chunks_executed), "seams": str(self.seams),
               "requests": str(self.requests), "last_skipped_steps": str(self.last_skipped_steps),
               "skipped_steps_total": str(self.skipped_steps_total),
               "watchdog_stops": str(self.watchdog_stops), "ruckig_errors": str(self.ruckig_errors),
               "replans": str(self.replans), "clock_jumps": str(self.clock_jumps),
               "last_clock_jump_s": f"{self.last_clock_jump_s:.6g}",
               "late_ticks": str(self.late_ticks),
               "last_late_tick_s": f"{self.last_late_tick_s:.6g}",
               "last_reject": self.last_reject}
        out.update({f"rejected.{k}": str(v) for k, v in self.rejections.items()})
        out.update({f"limit_hits.{k}": str(v) for k, v in self.limit_hits.items()})
        return out
