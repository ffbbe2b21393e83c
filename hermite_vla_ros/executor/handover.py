"""Handovers of :class:`~hermite_vla_ros.executor.core.ChunkExecutor`: the chunk waiting to
take over, when it does, the seam handed to the strategy, and when to ask for the next chunk
(:class:`Handover`, which owns that state; no rclpy).

A chunk takes over at the running chunk's *horizon end* (``W`` steps after it took over), or
``lead_share`` of a seam before it for a strategy that centres its seams (``centred``); the
horizon end stays where it was, so the cadence is ``W`` steps either way. The next request goes
out at ``start + W dt - (latency estimate + request_margin_s + lead)``. Times are motion-clock
seconds.
"""
from __future__ import annotations

import numpy as np

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.deferred import DeferredChunk
from hermite_vla_ros.executor.latency import LatencyEstimator, RequestScheduler
from hermite_vla_ros.executor.limit_stage import Limiter
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.path import ChunkPath, PoseSample
from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover
from vla_contracts.chunk_spec import ChunkSpec


class Handover:
    """The chunk queue and its schedule for one executor.

    Args:
        spec: chunk layout and step rate.
        config: executor parameters (request margin and timeout; fixed for its life).
        control_period: control tick period (s).
        latency: the latency estimator the requests feed and read.
        limiter: the limits a seam is handed.

    Attributes:
        pending: the accepted chunk waiting to take over (None: none).
        horizon_end: when the running chunk has run ``W`` steps (s, motion time).
        requests: when to ask for the next chunk.
        seq: sequence number of the last accepted chunk.
    """

    def __init__(self, spec: ChunkSpec, config: ExecutorConfig, control_period: float,
                 latency: LatencyEstimator, limiter: Limiter) -> None:
        self.spec = spec
        self.control_period = control_period
        self.limiter = limiter
        self.requests = RequestScheduler(latency, spec.W * spec.dt, config.request_margin_s,
                                         config.request_timeout_s)
        self.seq = 0
        self.clear()

    def clear(self) -> None:
        """Forget every chunk and request (reset, stop)."""
        self.pending: DeferredChunk | None = None
        self.horizon_end = -np.inf
        self._lead_old: tuple[ChunkPath | None, float] = (None, 0.0)  # a leading seam's old chunk
        self._prepared: DeferredChunk | None = None  # the last one the strategy prepared
        self._retired: list = []  # dropped at a handover, freed by after_tick
        self.ahead_of: MotionState | None = None  # the command the strategy last looked ahead from
        self.requests.clear()

    # ------------------------------------------------------------------ chunks in
    def accept(self, chunk: np.ndarray, stamp: float, now: float, anchor: tuple,
               cubic: bool) -> int:
        """Store a validated chunk stamped ``stamp`` (s) anchored on ``anchor`` (position
        (n, 3), quat (n, 4)) as the waiting one (integrated on later ticks,
        :class:`~hermite_vla_ros.executor.deferred.DeferredChunk`); returns its sequence
        number."""
        self.seq += 1
        self.pending = DeferredChunk(self.seq, np.array(chunk, dtype=float), stamp,
                                     self.spec.dt, anchor[0], anchor[1], cubic)
        self.requests.answered(now)
        return self.seq

    # ------------------------------------------------------------------ takeovers
    def seam_duration(self, config: ExecutorConfig) -> float:
        """Length of a seam transition: ``min(blend_steps, W)`` chunk steps (s)."""
        return min(config.blend_steps, self.spec.W) * self.spec.dt

    def lead_s(self, seam: SeamStrategy, config: ExecutorConfig) -> float:
        """How long before the running chunk's horizon end its successor takes over (s): the
        strategy's ``lead_share`` of a seam (0 but for ``centred``)."""
        if seam.keeps_past_chunks:
            return 0.0
        return seam.lead_share * self.seam_duration(config)

    def takeover_due(self, now: float, active: ChunkPath | None, running: bool,
                     seam: SeamStrategy, config: ExecutorConfig) -> bool:
        """Whether a waiting chunk takes over at a tick at ``now`` (s); ``active``: the newest
        chunk in use, ``running``: the executor's state is ``running``."""
        if not seam.keeps_past_chunks and active is not None and running:
            return not (now < self.horizon_end - self.lead_s(seam, config)
                        - 0.5 * self.control_period and now <= active.end_time)
        return True

    def take_due(self, now: float, active: ChunkPath | None, running: bool,
                 seam: SeamStrategy, config: ExecutorConfig) -> DeferredChunk | None:
        """The waiting chunk, taken out of the queue, when it takes over at ``now``."""
        pending = self.pending
        if pending is None or not self.takeover_due(now, active, running, seam, config):
            return None
        self.pending = None
        return pending

    def takeover(self, last: MotionState, active: ChunkPath | None, running: bool,
                 new: ChunkPath, now: float, start_pose: tuple[np.ndarray, np.ndarray] | None,
                 seam: SeamStrategy, config: ExecutorConfig) -> Takeover:
        """The seam ``new`` taking over at ``now`` from ``last`` after ``active`` gets."""
        early = active is not None and running and self.lead_s(seam, config) > 0
        horizon_end = self.horizon_end if early and self.horizon_end > now else None
        lim = self.limiter
        return Takeover(last, active, new, start_pose, self.seam_duration(config), horizon_end,
                        self.control_period, lim.vmax, lim.amax, lim.jmax, config)

    def handed_over(self, seam: Takeover, now: float, transition: object) -> None:
        """``seam.new`` took over at ``now`` from ``seam.old``; ``transition``: what ran until
        now (dropped)."""
        horizon_end = seam.horizon_end
        self.horizon_end = (now if horizon_end is None else horizon_end) \
            + self.spec.W * self.spec.dt
        # what is dropped here is freed by after_tick (freeing a chunk is not free), or here
        # at the next handover when nobody calls after_tick (replay, tests)
        if self._retired:
            self._retired.clear()
        self._retired += [self._lead_old, seam.old, transition]
        self._lead_old = (seam.old, horizon_end) if horizon_end is not None else (None, 0.0)

    def after_tick(self, last: MotionState | None, active: ChunkPath | None, state: str,
                   started: bool, seam: SeamStrategy, config: ExecutorConfig) -> None:
        """Work for later ticks, once the command ``last`` is out (see
        :meth:`~hermite_vla_ros.executor.core.ChunkExecutor.after_tick`; ``active`` the newest
        chunk in use, ``state`` the executor's, ``seam`` its strategy)."""
        if self._retired:
            self._retired.clear()
            return
        pending = self.pending
        if pending is None or not started or pending.advance():
            return
        running = state == "running"
        if self._prepared is not pending:
            self._prepared = pending
            seam.prepare(active if running else None, pending.path, self.horizon_end,
                         self.control_period)
            return
        if self.ahead_of is last or config.blend_from == "measured" or last is None:
            return
        nxt = last.t + self.control_period
        if state in ("stopping", "moving") or not self.takeover_due(nxt, active, running, seam,
                                                                  config):
            return
        self.ahead_of = last
        new = pending.path
        new.t_start = nxt  # the predicted takeover tick (set again at the handover)
        try:
            seam.ahead(self.takeover(last, active, running, new, nxt, None, seam, config))
        finally:
            new.t_start = None

    # ------------------------------------------------------------------ out
    def unblended(self, t: float, active: ChunkPath | None) -> PoseSample | None:
        """Plain concatenation at ``t``: the chunk ``none`` would follow from the same history
        (``active``, or the one before it until its horizon end while a leading seam runs),
        without seam treatment or limits; None when no chunk is in use."""
        old, until = self._lead_old
        if old is not None and t < until - 1e-9:
            return old.sample(t)
        return active.sample(t) if active is not None else None

    def want_request(self, now: float, active: ChunkPath | None, running: bool,
                     seam: SeamStrategy, config: ExecutorConfig) -> bool:
        """Whether to ask for the next chunk at ``now`` (arguments as for
        :meth:`takeover_due`); never while one waits."""
        if self.pending is not None:
            return False
        on = active is not None and running
        return self.requests.want(now, active.seq if on else None,
                                  self.horizon_end - self.spec.W * self.spec.dt if on else None,
                                  self.lead_s(seam, config))
