"""The chunk executor core: one absolute EE command per control tick from a stream of chunks.

Pure numpy/ruckig (no rclpy); the node, ``hermite-vla replay`` and the benchmark drive it.
All times are seconds in one clock domain (the node's clock; sim time under use_sim_time).

Usage::

    ex = ChunkExecutor(spec, cfg)
    ex.reset({"arm": pose}, {"arm": 0.0}, now)    # first measured pose: hold it
    ex.start(now)
    res = ex.submit(chunk, stamp, now)            # chunk T x D, stamp = its observation stamp
    cmd = ex.tick(now, measured={"arm": pose})    # every control tick; cmd.targets per arm

Semantics:
- **Integration**: a chunk stamped ``s`` is anchored on the executor's own *commanded* pose at
  ``s`` (from a short history), its per-step deltas summed (translation) and composed on
  SO(3) (rotation); step ``i`` is scheduled at ``s + (i + 1) dt``. Grippers are absolute.
- **Receding horizon**: a chunk starts at the first tick after it is accepted (if nothing
  else runs) or when the running chunk has run ``W`` steps (``t_start + W dt``); a later
  chunk that is not there yet lets the running one continue up to its last step.
- **Latency alignment**: a chunk takes over at its scheduled time, so the steps that
  elapsed since its stamp are skipped (``SubmitResult.skipped_steps``, ``TickCommand.
  skipped_steps`` at the seam). Discarded with a counted reason: malformed (``bad_shape``,
  ``non_finite``, ``delta_too_large``, ``gripper_out_of_range``), ``not_running``,
  ``older_than_current`` (stamp <= running chunk's), ``out_of_order`` (stamp <= the waiting
  chunk's), ``stale`` (older than ``max_chunk_age_s``), ``future_stamp``, ``too_late``
  (fewer than ``min_remaining_steps`` left, at arrival or at takeover). A newer chunk
  replaces a waiting one.
- **Requests**: ``TickCommand.request_chunk`` turns true once per chunk at
  ``t_start + W dt - (latency estimate + request_margin_s)``, immediately while running with
  nothing to execute, and again after ``request_timeout_s`` without an answer. The latency
  estimate is a windowed quantile of request->arrival times (forgets warm-up spikes).
- **Seams** (``blend``): a strategy from :mod:`hermite_vla_ros.executor.seams.registry`
  (``none``, ``ruckig``, ``hermite``, ``crossfade``, ``ensemble``; interface
  :class:`~hermite_vla_ros.executor.seams.base.SeamStrategy`). At a handover the core asks
  it to take the new chunk over (it may return a transition to follow), every tick it
  samples the strategy's reference; a strategy that keeps past chunks (``ensemble``) gets
  each new chunk at once (``W`` only paces the requests). ``is_seam`` marks the first tick
  taken from each new chunk, including the first chunk after rest. A strategy switched at run
  time takes the next chunk over; until then the reference of the previous one is followed
  (a strategy that keeps past chunks takes over the running chunk at once).
- **Limits**: every command that is not already a Ruckig transition or stop (planned within
  the limits) is checked by finite differences against per-axis velocity, acceleration and
  jerk limits; a violating command is replaced by a Ruckig transition onto the same
  reference (counted in ``stats.limit_hits``); positions are then clipped to the workspace
  box (hard clip, counted). Plain ``none``/``crossfade``/``ensemble`` seams that jump harder
  than the limits allow are therefore smoothed by the limiter (visible in the counters).
- **Watchdog / stop**: when the running chunk is exhausted with nothing waiting, or on
  ``stop()``, the command decelerates to rest with Ruckig (velocity interface, stop limits),
  then holds. Chunks resume from rest through the seam strategy. A Ruckig failure stops.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hermite_vla_ros.executor.blend import BlendError, MotionState, RuckigBlend, StopTrajectory
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.history import PoseHistory
from hermite_vla_ros.executor.latency import LatencyEstimator, RequestScheduler
from hermite_vla_ros.executor.limits import finite_differences, violations
from hermite_vla_ros.executor.path import ChunkPath, FunctionPath, HoldPath, PoseSample
from hermite_vla_ros.executor.seams import registry
from hermite_vla_ros.executor.seams.base import SeamStrategy, Takeover, Transition
from hermite_vla_ros.executor.types import (ExecutorState, ExecutorStats, SubmitResult,
                                            TickCommand)
from hermite_vla_ros.executor.validate import check_chunk, check_timing
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import EETarget, Pose
from vla_contracts.rotations import quat_normalize


class ChunkExecutor:
    """Chunk scheduler + seam blender + limiter for ``spec.arms`` (see module docstring).

    Args:
        spec: chunk layout and step rate.
        config: executor parameters.

    Raises:
        ValueError: the configuration is inconsistent with the chunk spec.
    """

    def __init__(self, spec: ChunkSpec, config: ExecutorConfig) -> None:
        self.spec = spec
        self.cfg = config
        self.dt = spec.dt
        self.control_rate_hz = config.control_rate(spec.rate_hz)
        self.control_period = 1.0 / self.control_rate_hz
        self.arms = tuple(spec.arms)
        n = len(self.arms)
        self._vmax = np.tile(config.max_velocity, n).astype(float)
        self._amax = np.tile(config.max_acceleration, n).astype(float)
        self._jmax = np.tile(config.max_jerk, n).astype(float)
        self._stop_amax = np.minimum(np.tile(config.stop_max_acceleration, n), self._amax)
        self._stop_jmax = np.minimum(np.tile(config.stop_max_jerk, n), self._jmax)
        self._box_lo = np.asarray(config.workspace_min, float)
        self._box_hi = np.asarray(config.workspace_max, float)
        self.latency = LatencyEstimator(config.latency_initial_s, config.latency_window,
                                        config.latency_quantile, config.latency_warmup_samples)
        self._requests = RequestScheduler(self.latency, spec.W * spec.dt, config.request_margin_s,
                                          config.request_timeout_s)
        self._history = PoseHistory(max(config.history_s, config.max_chunk_age_s + spec.T * spec.dt))
        self.stats = ExecutorStats()
        self._last: MotionState | None = None
        self._started = False
        self._state: ExecutorState = "idle"
        self._seq = 0
        self._seam: SeamStrategy = registry.create(config.blend)
        self._clear_chunks()

    # ------------------------------------------------------------------ lifecycle
    def _clear_chunks(self) -> None:
        self._active: ChunkPath | None = None  # newest chunk in use
        self._pending: ChunkPath | None = None
        self._drop_seam_chunks()
        self._transition: Transition | None = None
        self._requests.clear()
        self._finished: Transition | None = None

    def reset(self, poses: Mapping[str, Pose], grippers: Mapping[str, float], now: float) -> None:
        """Forget all chunks and counters; hold ``poses`` (and ``grippers``), not started.

        Raises:
            ValueError: an arm is missing or unknown, or a quaternion is zero.
        """
        if set(poses) != set(self.arms) or set(grippers) != set(self.arms):
            raise ValueError(f"reset needs a pose and a gripper for exactly the arms "
                             f"{list(self.arms)}; got poses for {sorted(poses)}, grippers for "
                             f"{sorted(grippers)}")
        p = np.array([np.asarray(poses[a].position, float) for a in self.arms])
        q = quat_normalize(np.array([np.asarray(poses[a].quat_xyzw, float) for a in self.arms]))
        g = np.clip(np.array([float(grippers[a]) for a in self.arms]), 0.0, 1.0)
        n = len(self.arms)
        self._last = MotionState(float(now), p, q, np.zeros((n, 6)), np.zeros((n, 6)), g)
        self._history.clear()
        self._history.add(now, p, q)
        self._clear_chunks()
        self.latency.clear()
        self.stats = ExecutorStats()
        self._started = False
        self._state = "holding"

    def start(self, now: float) -> None:
        """Begin executing (and requesting) chunks.

        Raises:
            RuntimeError: ``reset`` has not been called (no pose seen yet).
        """
        if self._last is None:
            raise RuntimeError("ChunkExecutor.start before reset: no pose has been seen yet")
        self._started = True

    def stop(self, now: float) -> None:
        """Drop all chunks, decelerate to rest (jerk-limited) and hold; no more requests."""
        self._started = False
        if self._last is not None:
            self._begin_stop(watchdog=False)

    def reconfigure(self, **changes: object) -> None:
        """Change seam parameters (``config.RUNTIME_KEYS``) while running; they apply from the
        next handover. Raises ConfigError naming a fixed/unknown key or a bad value."""
        new = self.cfg.with_runtime_changes(**changes)
        if new.blend != self.cfg.blend:
            seam = registry.create(new.blend)
            seam.resume(self._active)
            if seam.keeps_past_chunks or self._seam.keeps_past_chunks:
                self._reference = seam  # otherwise the old reference runs to the next handover
            self._seam = seam
        self.cfg = new

    @property
    def state(self) -> ExecutorState:
        return self._state

    @property
    def started(self) -> bool:
        return self._started

    @property
    def chunk_seq(self) -> int:
        """Sequence number of the chunk in use (0 = none)."""
        return self._active.seq if self._active is not None else 0

    # ------------------------------------------------------------------ chunks in
    def note_rejection(self, reason: str, detail: str) -> SubmitResult:
        """Count a chunk rejected before :meth:`submit` (e.g. ``malformed_msg`` in the node)."""
        self.stats.rejections[reason] = self.stats.rejections.get(reason, 0) + 1
        self.stats.last_reject = f"{reason}: {detail}"
        return SubmitResult(False, reason, detail)

    def submit(self, chunk: np.ndarray, stamp: float, now: float) -> SubmitResult:
        """Offer a chunk conditioned on an observation stamped ``stamp`` (s), at time ``now``."""
        reason, detail = check_chunk(chunk, self.spec, self.cfg)
        if reason:
            return self.note_rejection(reason, detail)
        if self._last is None or not self._started:
            return self.note_rejection("not_running", "executor is not started (call start / the "
                                       "start service after a pose has been seen)")
        newest = self._active
        reason, detail, skipped = check_timing(
            stamp, now, self.spec, self.cfg, newest.stamp if newest is not None else None,
            self._pending.stamp if self._pending is not None else None)
        if reason:
            return self.note_rejection(reason, detail)
        anchor_p, anchor_q = self._history.at(stamp)
        self._seq += 1
        path = ChunkPath.integrate(self._seq, np.asarray(chunk, float), stamp, self.dt,
                                   anchor_p, anchor_q, cubic=self.cfg.interpolation == "cubic")
        self._requests.answered(now)
        self._pending = path
        self.stats.chunks_accepted += 1
        return SubmitResult(True, skipped_steps=skipped, seq=path.seq)

    # ------------------------------------------------------------------ ticks
    def tick(self, now: float, measured: Mapping[str, Pose] | None = None) -> TickCommand:
        """Compute the command for the control tick at ``now`` (s).

        Args:
            now: tick time; a tick not after the previous one repeats the previous command.
            measured: latest measured pose per arm (used when ``blend_from: measured``).
        """
        if self._last is None:
            return TickCommand(now, "idle", None)
        last = self._last
        if now <= last.t + 1e-9:
            return TickCommand(now, self._state, self._targets(last), chunk_seq=self.chunk_seq)
        seam, skipped = self._schedule(now, measured)
        if self._started and self._state == "running" and self._exhausted(now):
            self._begin_stop(watchdog=True)
        desired = self._desired(now)
        cmd, limited = self._limit(desired, now, measured)
        self._last = cmd
        self._history.add(now, cmd.position, cmd.quat)
        if seam:
            self.stats.seams += 1
            self.stats.last_skipped_steps = skipped
            self.stats.skipped_steps_total += skipped
        request = self._want_request(now)
        return TickCommand(now, self._state, self._targets(cmd), seam, now if seam else None,
                           request, self.chunk_seq, skipped if seam else 0, limited)

    def _targets(self, m: MotionState) -> dict[str, EETarget]:
        return {a: EETarget(Pose(m.position[i].copy(), m.quat[i].copy()), float(m.gripper[i]))
                for i, a in enumerate(self.arms)}

    def _schedule(self, now: float, measured: Mapping[str, Pose] | None) -> tuple[bool, int]:
        """Hand over to the waiting chunk when it is due. Returns (is_seam, skipped steps)."""
        pending = self._pending
        if not self._started or pending is None:
            return False, 0
        active = self._active
        if not self._seam.keeps_past_chunks and active is not None and self._state == "running":
            horizon_end = active.t_start + self.spec.W * self.dt
            if now < horizon_end - 0.5 * self.control_period and now <= active.end_time:
                return False, 0
        self._pending = None
        skipped = pending.steps_before(now)
        if pending.T - skipped < self.cfg.min_remaining_steps:
            self.note_rejection("too_late", f"chunk {pending.seq}: {skipped} of {pending.T} steps "
                                f"elapsed at takeover; need >= executor.min_remaining_steps = "
                                f"{self.cfg.min_remaining_steps} left")
            self._requests.clear()  # ask again at once
            return False, 0
        self._handover(pending, now, measured)
        return True, skipped

    def _handover(self, new: ChunkPath, now: float, measured: Mapping[str, Pose] | None) -> None:
        old = self._active
        start = self._last
        start_pose = None
        if self.cfg.blend_from == "measured" and measured is not None and set(measured) >= set(self.arms):
            start_pose = (np.array([measured[a].position for a in self.arms], float),
                          quat_normalize(np.array([measured[a].quat_xyzw for a in self.arms], float)))
        new.t_start = now
        self._active = new
        self.stats.chunks_executed += 1
        self._state = "running"
        self._transition = None
        self._reference = self._seam
        seam = Takeover(start, old, new, start_pose, self._seam_duration, self.control_period, self._vmax,
                        self._amax, self._jmax, self.cfg)
        try:
            self._transition = self._seam.take_over(seam)
        except BlendError as exc:
            self._ruckig_failed(exc)

    @property
    def _seam_duration(self) -> float:
        """Length of a seam transition: ``min(blend_steps, W)`` chunk steps (s)."""
        return min(self.cfg.blend_steps, self.spec.W) * self.dt

    def _drop_seam_chunks(self) -> None:
        """The strategy forgets its chunks and is the reference again (see reconfigure)."""
        self._seam.clear()
        self._reference = self._seam  # strategy whose reference is followed

    def _ruckig_failed(self, exc: BlendError) -> None:
        self.stats.ruckig_errors += 1
        self.stats.last_reject = f"ruckig: {exc}"
        self._begin_stop(watchdog=False)

    def _exhausted(self, now: float) -> bool:
        return self._seam.exhausted(now, self._active, self._transition is not None)

    def _begin_stop(self, watchdog: bool) -> None:
        self._active = None
        self._pending = None if not self._started else self._pending
        self._drop_seam_chunks()
        self.stats.watchdog_stops += int(watchdog)
        try:
            self._transition = StopTrajectory(self._last, self._stop_amax, self._stop_jmax,
                                              self.control_period)
            self._state = "stopping"
        except BlendError as exc:  # hold where we are: the only remaining safe command
            self.stats.ruckig_errors += 1
            self.stats.last_reject = f"ruckig: {exc}"
            self._transition = None
            self._state = "holding"

    def _follow(self, t: float) -> PoseSample:
        """The reference pose at ``t`` without transitions (the strategy's sample)."""
        return self._reference.sample(t, self._active, self.cfg)

    def _desired(self, now: float) -> PoseSample:
        self._finished = None
        tr = self._transition
        if tr is not None:
            if isinstance(tr, StopTrajectory):
                s = tr.sample(now)
                if tr.done(now):
                    self._transition = None
                    self._finished = tr
                    self._state = "holding"
                return s
            if not tr.done(now):
                return tr.sample(now)
            self._transition = None
        if self._state == "running" and self._active is not None:
            return self._follow(now)
        return self._last.pose()

    def unblended(self, t: float) -> PoseSample | None:
        """Pose of the newest chunk in use at ``t`` without any seam treatment or limits (the
        path ``none`` would follow from the same history); None when no chunk is in use."""
        return self._active.sample(t) if self._active is not None else None

    # ------------------------------------------------------------------ limits
    def _limit(self, desired: PoseSample, now: float,
               measured: Mapping[str, Pose] | None) -> tuple[MotionState, bool]:
        last, h = self._last, now - self._last.t
        tr = self._transition if self._transition is not None else self._finished
        source = tr if tr is not None and tr.within_limits else None
        s = desired
        v, a, j = finite_differences(last, np.clip(s.position, self._box_lo, self._box_hi), s.quat, h)
        hits = violations(v, a, j, self._vmax, self._amax, self._jmax)
        limited = any(hits.values()) and self._state == "running" and source is None
        if limited:  # replace by a Ruckig transition onto the same reference
            for k, hit in hits.items():
                self.stats.limit_hits[k] += int(hit)
            ref = FunctionPath(self._follow) if self._active is not None else HoldPath(last.pose())
            try:
                self._transition = RuckigBlend(last, ref, self._seam_duration,
                                               self.control_period, self._vmax, self._amax, self._jmax)
            except BlendError as exc:
                self._ruckig_failed(exc)
            source = self._transition
            s = source.sample(now) if source is not None else last.pose()
        p = np.clip(s.position, self._box_lo, self._box_hi)
        clipped = bool(np.any(p != s.position))
        self.stats.limit_hits["workspace"] += int(clipped)
        v, a, _ = finite_differences(last, p, s.quat, h)
        n = len(self.arms)
        out = MotionState(now, p, s.quat, v.reshape(n, 6), a.reshape(n, 6),
                          np.asarray(desired.gripper, float))
        if source is not None and not clipped:
            out.cont_source = source
            if isinstance(getattr(source, "path", None), FunctionPath):
                out.continuous  # its reference moves with the executor's state: evaluate now
        return out, limited or clipped

    # ------------------------------------------------------------------ requests
    def _want_request(self, now: float) -> bool:
        if not self._started or self._pending is not None:
            return False
        newest = self._active
        running = newest is not None and self._state == "running"
        if not self._requests.want(now, newest.seq if running else None,
                                   newest.t_start if running else None):
            return False
        self.stats.requests += 1
        return True

    # ------------------------------------------------------------------ diagnostics
    def diagnostics(self) -> dict[str, str]:
        """Flat key/value status for ``/diagnostics`` (values as strings)."""
        out = {"state": self._state, "blend": self.cfg.blend, "chunk_seq": str(self.chunk_seq),
               "latency_estimate_s": f"{self.latency.estimate:.4f}",
               "latency_samples": str(self.latency.count)}
        out.update(self.stats.as_values())
        return out
