"""Handovers: when the next chunk takes over, the seam handed to the strategy, and when to ask
for the next chunk; a mixin of :class:`~hermite_vla_ros.executor.core.ChunkExecutor` (no rclpy).

A chunk takes over at the running chunk's *horizon end* (``W`` steps after it took over), or
``lead_share`` of a seam before it for a strategy that centres its seams (``centred``); the
horizon end stays where it was, so the cadence is ``W`` steps either way. The next request goes
out at ``start + W dt - (latency estimate + request_margin_s + lead)``. Times are motion-clock
seconds.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hermite_vla_ros.executor.blend import BlendError
from hermite_vla_ros.executor.path import ChunkPath, PoseSample
from hermite_vla_ros.executor.seams.base import Takeover
from vla_contracts.poses import Pose
from vla_contracts.rotations import quat_normalize


class HandoverMixin:
    """``_schedule`` / ``_handover`` / ``unblended`` / ``_want_request`` of the core."""

    def _schedule(self, now: float, measured: Mapping[str, Pose] | None) -> tuple[bool, int]:
        """Hand over to the waiting chunk when it is due. Returns (is_seam, skipped steps)."""
        pending = self._pending
        if not self._started or pending is None:
            return False, 0
        if not self._takeover_due(now):
            return False, 0
        self._pending = None
        skipped = pending.steps_before(now)
        if pending.T - skipped < self.cfg.min_remaining_steps:
            self.note_rejection("too_late", f"chunk {pending.seq}: {skipped} of {pending.T} steps "
                                f"elapsed at takeover; need >= executor.min_remaining_steps = "
                                f"{self.cfg.min_remaining_steps} left")
            self._requests.clear()  # ask again at once
            return False, 0
        self._handover(pending.path, now, measured)
        return True, skipped

    def _takeover_due(self, now: float) -> bool:
        """Whether a waiting chunk takes over at a tick at ``now`` (s)."""
        active = self._active
        if not self._seam.keeps_past_chunks and active is not None and self._state == "running":
            return not (now < self._horizon_end - self._lead_s - 0.5 * self.control_period
                        and now <= active.end_time)
        return True

    def after_tick(self) -> None:
        """Work for later ticks, done once the command is out (the node calls it after
        publishing; optional: without it the same work is done on the tick that needs it,
        with the same commands bit for bit). One of, per call: free the chunks the last
        handover dropped (~50 us); the waiting chunk's next preparation stage (integration,
        float rows: :class:`~hermite_vla_ros.executor.deferred.DeferredChunk`); the
        strategy's :meth:`~hermite_vla_ros.executor.seams.base.SeamStrategy.prepare` (once per
        chunk); when the next tick will hand over to it, the strategy's
        :meth:`~hermite_vla_ros.executor.seams.base.SeamStrategy.ahead` from this tick's
        command (the seam's plan, so the seam tick only checks and samples it)."""
        if self._retired:
            self._retired.clear()
            return
        pending = self._pending
        if pending is None or not self._started or pending.advance():
            return
        if self._prepared is not pending:
            self._prepared = pending
            self._seam.prepare(self._active if self._state == "running" else None,
                               pending.path, self._horizon_end, self.control_period)
            return
        last = self._last
        if self._ahead_of is last or self.cfg.blend_from == "measured" or last is None:
            return
        nxt = last.t + self.control_period
        if self._state in ("stopping", "moving") or not self._takeover_due(nxt):
            return
        self._ahead_of = last
        new = pending.path
        new.t_start = nxt  # the predicted takeover tick (set again at the handover)
        try:
            self._seam.ahead(self._takeover(new, nxt, None))
        finally:
            new.t_start = None

    def _takeover(self, new: ChunkPath, now: float,
                  start_pose: tuple[np.ndarray, np.ndarray] | None) -> Takeover:
        """The seam ``new`` taking over at ``now`` from the present state would get."""
        old = self._active
        early = old is not None and self._state == "running" and self._lead_s > 0
        horizon_end = self._horizon_end if early and self._horizon_end > now else None
        return Takeover(self._last, old, new, start_pose, self._seam_duration, horizon_end,
                        self.control_period, self._vmax, self._amax, self._jmax, self.cfg)

    def _handover(self, new: ChunkPath, now: float, measured: Mapping[str, Pose] | None) -> None:
        old = self._active
        start_pose = None
        if self.cfg.blend_from == "measured" and measured is not None and set(measured) >= set(self.arms):
            start_pose = (np.array([measured[a].position for a in self.arms], float),
                          quat_normalize(np.array([measured[a].quat_xyzw for a in self.arms], float)))
        new.t_start = now
        seam = self._takeover(new, now, start_pose)
        horizon_end = seam.horizon_end
        self._horizon_end = (now if horizon_end is None else horizon_end) + self.spec.W * self.dt
        # what is dropped here is freed by after_tick (freeing a chunk costs ~50 us), or here
        # at the next handover when nobody calls after_tick (replay, tests)
        if self._retired:
            self._retired.clear()
        self._retired += [self._lead_old, old, self._transition]
        self._lead_old = (old, horizon_end) if horizon_end is not None else (None, 0.0)
        self._active = new
        self.stats.chunks_executed += 1
        self._state = "running"
        self._transition, self._settling = None, False
        self._reference = self._seam
        try:
            self._transition = self._seam.take_over(seam)
        except BlendError as exc:
            self._ruckig_failed(exc)

    @property
    def _seam_duration(self) -> float:
        """Length of a seam transition: ``min(blend_steps, W)`` chunk steps (s)."""
        return min(self.cfg.blend_steps, self.spec.W) * self.dt

    @property
    def _lead_s(self) -> float:
        """How long before the running chunk's horizon end its successor takes over (s): the
        strategy's ``lead_share`` of a seam (0 but for ``centred``)."""
        if self._seam.keeps_past_chunks:
            return 0.0
        return self._seam.lead_share * self._seam_duration

    def unblended(self, t: float) -> PoseSample | None:
        """Plain concatenation at ``t``: the chunk ``none`` would follow from the same history
        (the newest in use, or the one before it until its horizon end while a leading seam
        runs), without seam treatment or limits; None when no chunk is in use."""
        old, until = self._lead_old
        if old is not None and t < until - 1e-9:
            return old.sample(t)
        return self._active.sample(t) if self._active is not None else None

    def _want_request(self, now: float) -> bool:
        if not self._started or self._pending is not None:
            return False
        newest = self._active
        running = newest is not None and self._state == "running"
        if not self._requests.want(now, newest.seq if running else None,
                                   self._horizon_end - self.spec.W * self.dt if running else None,
                                   self._lead_s):
            return False
        self.stats.requests += 1
        return True
