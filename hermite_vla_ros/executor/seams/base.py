"""The seam-strategy interface the executor core talks to (numpy only, no ROS).

A seam strategy decides how the executor passes from the chunk that is running to the next
one (docs/method.md section 5). The core (:class:`hermite_vla_ros.executor.core.ChunkExecutor`)
owns scheduling, latency alignment, limits and stops; it asks its strategy three things:

- :meth:`SeamStrategy.take_over`: a new chunk takes over now; optionally return a timed
  :class:`Transition` the core follows until it is done (Ruckig, Hermite), or change what the
  strategy samples (crossfade, ensemble);
- :meth:`SeamStrategy.sample`: the reference pose at a time (the running chunk, or a mix);
- :attr:`SeamStrategy.keeps_past_chunks` with :meth:`SeamStrategy.exhausted`: whether chunks
  are mixed rather than replaced, and whether anything is left to execute.

One abstract method (``take_over``), one module per strategy, one registry line each
(:mod:`hermite_vla_ros.executor.seams.registry`). All times are seconds in the executor's
clock; poses are metres and xyzw quaternions per arm.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar, Protocol

import numpy as np

from hermite_vla_ros.executor.blend import continues
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.path import ChunkPath, PoseSample, samples_f

if TYPE_CHECKING:
    from hermite_vla_ros.executor.config import ExecutorConfig

END_TOL_S = 1e-9
"""A chunk still covers a time up to this long after its last step (s)."""

CONTINUES_TOL = 1e-9
"""Pose and per-step velocity error (m, rad) below which a new chunk continues the command
exactly (:meth:`Takeover.continues_exactly`)."""


class Transition(Protocol):
    """A timed command the core follows instead of the reference until :meth:`done`.

    ``within_limits``: the transition was planned within the velocity/acceleration/jerk
    limits, so the limiter does not re-check it; such a transition also provides
    ``state(t) -> (velocity, acceleration)`` (n, 6) for the next one to start from.
    """

    within_limits: bool

    def sample(self, t: float) -> PoseSample: ...

    def done(self, t: float) -> bool: ...


@dataclass(frozen=True)
class Takeover:
    """What a strategy may use when a new chunk takes over (built by the core at the seam).

    Attributes:
        start: the last command (``start.t`` = its time, s), with its velocity/acceleration.
        old: the chunk that ran until now; None when the new one starts from rest.
        new: the chunk taking over (``new.t_start`` = now).
        start_pose: measured (position (n, 3), quat (n, 4)) to start from when
            ``executor.blend_from`` is ``measured`` and a measurement is there, else None.
        duration_s: requested seam length ``min(blend_steps, W) * dt`` (s).
        horizon_end: when the old chunk would have run ``W`` steps (s; None when nothing ran),
            the handover of plain concatenation (after ``new.t_start`` for a leading seam).
        control_period: control tick period (s).
        vmax, amax, jmax: per-DOF command limits (6n,) (m/s, m/s^2, m/s^3; rad/s ...).
        config: the executor configuration in force.
    """

    start: MotionState
    old: ChunkPath | None
    new: ChunkPath
    start_pose: tuple[np.ndarray, np.ndarray] | None
    duration_s: float
    horizon_end: float | None
    control_period: float
    vmax: np.ndarray
    amax: np.ndarray
    jmax: np.ndarray
    config: ExecutorConfig

    def continues_exactly(self) -> bool:
        """True when the new chunk continues the commanded motion exactly (same pose and
        finite-difference velocity) and the start is the commanded pose: nothing to blend."""
        if self.start_pose is not None:
            return False
        # one sample (in plain floats) settles the usual case: a jump
        pos = samples_f(self.new, [self.start.t])[0][0]
        cmd = self.start.floats[0] if self.start.floats is not None else self.start.position.tolist()
        if any(abs(a - b) >= CONTINUES_TOL for ra, rb in zip(pos, cmd) for a, b in zip(ra, rb)):
            return False
        return continues(self.start, self.new, self.control_period, CONTINUES_TOL)


class SeamStrategy(ABC):
    """One seam strategy; an instance belongs to one executor and may keep state per run.

    Subclasses implement :meth:`take_over`; the defaults of the other methods suit a strategy
    that replaces the running chunk after ``W`` steps and follows it alone.
    """

    lead_share: ClassVar[float] = 0.0
    """Share of a seam (``blend_steps``) by which the next chunk takes over before the running
    chunk's horizon end (and is requested earlier): 0 = at the horizon end; ``centred``: 0.5."""

    keeps_past_chunks: ClassVar[bool] = False
    """True: every chunk still covering a tick is mixed, a new chunk joins at once (``W``
    only paces the requests); False: a new chunk replaces the running one after ``W``
    steps."""

    @abstractmethod
    def take_over(self, seam: Takeover) -> Transition | None:
        """A new chunk takes over at ``seam.new.t_start``; return a transition for the core
        to follow (None: follow :meth:`sample` at once).

        Raises:
            BlendError: planning failed (the core counts it and stops).
        """

    def sample(self, t: float, active: ChunkPath, config: ExecutorConfig) -> PoseSample:
        """Reference pose at ``t`` (s) while ``active`` is the newest chunk in use."""
        return active.sample(t)

    def exhausted(self, now: float, active: ChunkPath | None, in_transition: bool) -> bool:
        """True when nothing is left to execute at ``now`` (the core then stops to rest)."""
        return active is None or (now > active.end_time + END_TOL_S and not in_transition)

    def prepare(self, old: ChunkPath | None, new: ChunkPath, horizon_end: float,
                control_period: float) -> None:
        """``new`` waits to take over from ``old`` (running, horizon end ``horizon_end`` s):
        precompute what does not depend on the command's state, so that the seam tick does
        not pay for it (called once per waiting chunk on a plain tick; the default does
        nothing). :meth:`take_over` must give the same result with or without it."""

    def ahead(self, seam: Takeover) -> None:
        """The next tick will most likely hand ``seam.new`` over from ``seam.start`` (this
        tick's command; ``seam.new.t_start`` the predicted tick time): plan now, after the
        command is out, so that :meth:`take_over` at that tick can reuse it. Only for a
        strategy whose :meth:`take_over` changes nothing but its result; it must return the
        same result with or without this call (the default does nothing)."""

    def resume(self, active: ChunkPath | None) -> None:
        """Switched to at run time while ``active`` runs (None: nothing runs)."""

    def clear(self) -> None:
        """Forget every chunk (reset, stop)."""
