"""The chunk executor core: one absolute EE command per control tick from a stream of chunks.

Pure numpy/ruckig (no rclpy); the node, ``hermite-vla replay`` and the benchmark drive it.
Times are seconds of the node's clock (sim time under use_sim_time), mapped to motion time.

Usage::

    ex = ChunkExecutor(spec, cfg)
    ex.reset({"arm": pose}, {"arm": 0.0}, now)    # first measured pose: hold it
    ex.start(now)
    res = ex.submit(chunk, stamp, now)            # chunk T x D, stamp = its observation stamp
    cmd = ex.tick(now, measured={"arm": pose})    # every control tick; cmd.targets per arm
    ex.after_tick()                               # once cmd is published: work for later ticks

Semantics:
- **Integration**: a chunk stamped ``s`` is anchored on the executor's own *commanded* pose at
  ``s`` (from a short history), its per-step deltas summed (translation) and composed on
  SO(3) (rotation); step ``i`` is scheduled at ``s + (i + 1) dt``. Grippers are absolute.
- **Receding horizon**: a chunk starts at the first tick after it is accepted (if nothing
  else runs) or when the running chunk has run ``W`` steps (its horizon end), half a seam
  earlier for ``centred`` (:mod:`~hermite_vla_ros.executor.handover`); a later chunk that is
  not there yet lets the running one continue up to its last step.
- **Latency alignment**: a chunk takes over at its scheduled time, so the steps that
  elapsed since its stamp are skipped (``skipped_steps``). Discarded with a counted reason
  (:data:`~hermite_vla_ros.executor.types.REJECT_REASONS`, see ``validate.py``); a newer
  chunk replaces a waiting one.
- **Requests**: ``TickCommand.request_chunk`` turns true once per chunk at its horizon end
  minus (latency estimate + request_margin_s + the seam's lead), immediately while running with
  nothing to execute, and again after ``request_timeout_s`` without an answer. The latency
  estimate is a windowed quantile of request->arrival times (forgets warm-up spikes).
- **Seams** (``blend``): a strategy from :mod:`hermite_vla_ros.executor.seams.registry`
  (``none``, ``ruckig``, ``hermite``, ``crossfade``, ``ensemble``, ``centred``; interface
  :class:`~hermite_vla_ros.executor.seams.base.SeamStrategy`). At a handover the core asks
  it to take the new chunk over (it may return a transition to follow), every tick it
  samples the strategy's reference; a strategy that keeps past chunks (``ensemble``) gets
  each new chunk at once (``W`` only paces the requests). ``is_seam`` marks the first tick
  taken from each new chunk, including the first chunk after rest. A strategy switched at run
  time takes the next chunk over; until then the reference of the previous one is followed
  (a strategy that keeps past chunks takes over the running chunk at once).
- **Limits**: every command passes the limiter stages of
  :class:`~hermite_vla_ros.executor.limit_stage.Limiter` (which owns the limits), the last of which is the final limiter
  (:mod:`hermite_vla_ros.executor.limiter`): velocity/acceleration/jerk per axis on the
  command's own divided differences, braking before the workspace box.
- **Collaborators**: the core owns what is followed (the newest chunk, the transition, the
  state) and asks :class:`~hermite_vla_ros.executor.handover.Handover` (the waiting chunk,
  takeovers, requests), :class:`~hermite_vla_ros.executor.limit_stage.Limiter` and
  :class:`~hermite_vla_ros.executor.stopping.StopPlanner` (stops, moves), each with its own
  state, passed what it needs; :mod:`~hermite_vla_ros.executor.status` reports.
- **Critical path**: ``submit`` validates and stores a chunk; its integration and the next
  seam's plan are done by ``after_tick`` once a command is out (``executor/handover.py``,
  ``executor/deferred.py``, ``SeamStrategy.prepare`` / ``ahead``), or else on the tick that
  needs them, with the same commands.
- **Watchdog / stop**: when nothing is left to run (the running chunk exhausted with nothing
  waiting, or more than one seam past its last step), on ``stop()`` and on any planning
  failure the command decelerates to rest within the stop limits
  (:class:`~hermite_vla_ros.executor.stops.StopTrajectory`; at most
  :attr:`ChunkExecutor.stop_time_bound_s`), then holds. :meth:`ChunkExecutor.move_to` stops,
  then moves to a pose on a planned trajectory (``moving``) and holds there.
- **Time**: motion runs on a monotonic motion clock (:mod:`hermite_vla_ros.executor.clock`):
  equal to the node clock while it ticks regularly; a backward jump, or a forward one over
  ``max_tick_gap_s``, advances motion by one control period (``stats.clock_jumps``), so the
  command never steps. ``TickCommand.motion_time`` is that clock. The limits hold on any tick
  times (jitter, early ticks, any rate: :mod:`~hermite_vla_ros.executor.limiter`); a tick
  more than ``late_tick_factor`` periods after the last one (and within ``max_tick_gap_s``)
  is *late*: the driver held the last command meanwhile, so the executor sends it again and
  resumes from rest there (``stats.late_ticks``; ``_late_tick``).
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hermite_vla_ros.executor.blend import BlendError
from hermite_vla_ros.executor.clock import MotionClock
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.handover import Handover
from hermite_vla_ros.executor.history import PoseHistory
from hermite_vla_ros.executor.latency import LatencyEstimator
from hermite_vla_ros.executor.limit_stage import Limiter
from hermite_vla_ros.executor.motion import MotionState
from hermite_vla_ros.executor.path import ChunkPath, FunctionPath, HoldPath, PoseSample
from hermite_vla_ros.executor.seams import registry
from hermite_vla_ros.executor.seams.base import SeamStrategy, Transition
from hermite_vla_ros.executor import status
from hermite_vla_ros.executor.stopping import StopPlanner, plan_failed
from hermite_vla_ros.executor.stops import MoveTrajectory, StopTrajectory
from hermite_vla_ros.executor.types import (ExecutorState, ExecutorStats, SubmitResult,
                                            TickCommand)
from hermite_vla_ros.executor.validate import check_chunk, check_timing
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.poses import EETarget, Pose
from vla_contracts.rotations import quat_normalize

LATE_TOL = 1e-6
"""Relative slack on ``late_tick_factor`` periods (stamps of exactly that many periods, e.g.
one lock-step tick missed twice, round either way)."""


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
        self.limiter = Limiter(config, len(self.arms))
        self.stop_time_bound_s = self.limiter.stop_time_bound_s
        """Upper bound (s) on any stop's duration, from the limits alone."""
        if config.max_tick_gap_s < 1.5 * self.control_period:
            raise ValueError(f"executor.max_tick_gap_s = {config.max_tick_gap_s} s must be >= 1.5 "
                             f"control periods ({1.5 * self.control_period:.4g} s at "
                             f"{self.control_rate_hz:g} Hz), or every tick would count as a clock jump")
        self._clock = MotionClock(self.control_period, config.max_tick_gap_s)
        self._late_gap_s = config.late_tick_factor * self.control_period * (1.0 + LATE_TOL)
        self.latency = LatencyEstimator(config.latency_initial_s, config.latency_window,
                                        config.latency_quantile, config.latency_warmup_samples)
        self._handover = Handover(spec, config, self.control_period, self.latency, self.limiter)
        self._seam_s = self._handover.seam_duration(config)
        """Length (s) of a seam transition under ``cfg`` (refreshed by :meth:`reconfigure`)."""
        # the limiter's call-backs, bound once: a tick at up to 1 kHz allocates none
        self._can_replan = self._replan_allowed
        self._replan = self._replan_onto_reference
        self._stops = StopPlanner(self.limiter)
        self._history = PoseHistory(max(config.history_s, config.max_chunk_age_s + spec.T * spec.dt))
        self.stats = ExecutorStats()
        self._last: MotionState | None = None
        self._started = False
        self._state: ExecutorState = "idle"
        self._seam: SeamStrategy = registry.create(config.blend)
        self._clear_chunks()

    # ------------------------------------------------------------------ lifecycle
    def _clear_chunks(self) -> None:
        self._active: ChunkPath | None = None  # newest chunk in use
        self._handover.clear()
        self._drop_seam_chunks()
        self._transition: Transition | None = None
        self._finished: Transition | None = None
        self._stops.clear()
        self.limiter.clear()

    def reset(self, poses: Mapping[str, Pose], grippers: Mapping[str, float], now: float) -> None:
        """Forget all chunks and counters; hold ``poses`` (and ``grippers``), not started. A
        position outside the workspace box (a measured pose after contact) is held at the
        nearest point inside it: the command never leaves the box, and the arm tracks those
        few mm in.

        Raises:
            ValueError: an arm is missing or unknown, or a quaternion is zero.
        """
        if set(poses) != set(self.arms) or set(grippers) != set(self.arms):
            raise ValueError(f"reset needs a pose and a gripper for exactly the arms "
                             f"{list(self.arms)}; got poses for {sorted(poses)}, grippers for "
                             f"{sorted(grippers)}")
        p = np.clip(np.array([np.asarray(poses[a].position, float) for a in self.arms]),
                    self.limiter.box_lo, self.limiter.box_hi)
        q = quat_normalize(np.array([np.asarray(poses[a].quat_xyzw, float) for a in self.arms]))
        g = np.clip(np.array([float(grippers[a]) for a in self.arms]), 0.0, 1.0)
        n = len(self.arms)
        t = self._clock.reset(now)
        self._last = MotionState(t, p, q, np.zeros((n, 6)), np.zeros((n, 6)), g)
        self._history.clear()
        self._history.add(t, p, q)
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
        """Drop all chunks, decelerate to rest (jerk-limited) and hold; no more requests
        (already ``holding``: stay there, see ``_plan_stop``)."""
        self._started = False
        if self._last is not None:
            self._begin_stop(watchdog=False)

    def move_to(self, poses: Mapping[str, Pose], grippers: Mapping[str, float],
                now: float) -> float:
        """Drop all chunks and stop requesting; stop (if moving), then move to ``poses`` /
        ``grippers`` on a jerk-limited trajectory (velocity limit, stop acceleration and jerk
        limits; through the final limiter) and hold there. State ``moving`` while it runs.

        Returns:
            The planned duration (s) from now: the remaining stop plus the move.

        Raises:
            ValueError: not reset yet, an arm missing or unknown, a zero quaternion, a gripper
                outside [0, 1], or a position outside the executor's workspace box.
        """
        if self._last is None:
            raise ValueError("move_to before reset: no pose has been seen yet")
        self._stops.request_move(self.arms, poses, grippers)
        self._started = False
        self._active = self._handover.pending = None
        self._drop_seam_chunks()
        last = self._last
        if last.at_rest() and self._state in ("holding", "moving"):
            self._start_move()
            return self._transition.duration if self._transition is not None else 0.0
        self._plan_stop()
        stop = self._transition
        if stop is None:
            return self.stop_time_bound_s
        return self._stops.move_time_after(stop, last.t)

    def reconfigure(self, **changes: object) -> None:
        """Change seam parameters (:data:`~hermite_vla_ros.executor.config.RUNTIME_KEYS`, through
        :meth:`ExecutorConfig.with_runtime_changes`) while running; they apply from the next
        handover. Raises ConfigError naming a fixed/unknown key or a bad value."""
        new = self.cfg.with_runtime_changes(**changes)
        if new.blend != self.cfg.blend:
            seam = registry.create(new.blend)
            seam.resume(self._active)
            if seam.keeps_past_chunks or self._seam.keeps_past_chunks:
                self._reference = seam  # otherwise the old reference runs to the next handover
            self._seam = seam
        self.cfg = new
        self._seam_s = self._handover.seam_duration(new)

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

    def diagnostics(self) -> dict[str, str]:
        """Flat key/value status for ``/diagnostics`` (:func:`~.status.diagnostics`)."""
        return status.diagnostics(self._state, self.cfg, self.chunk_seq, self.latency,
                                  self.stop_time_bound_s, self.stats)

    def health(self) -> tuple[str, str]:
        """``(level, message)`` for ``/diagnostics`` (:func:`~.status.health`)."""
        return status.health(self._state, self.stats)

    # ------------------------------------------------------------------ chunks in
    def note_rejection(self, reason: str, detail: str) -> SubmitResult:
        """Count a chunk rejected before :meth:`submit` (e.g. ``malformed_msg`` in the node)."""
        self.stats.rejections[reason] = self.stats.rejections.get(reason, 0) + 1
        self.stats.last_reject = f"{reason}: {detail}"
        return SubmitResult(False, reason, detail)

    def submit(self, chunk: np.ndarray, stamp: float, now: float) -> SubmitResult:
        """Offer a chunk conditioned on an observation stamped ``stamp`` (s), at time ``now``
        (both node clock; compared in motion time, see :mod:`~hermite_vla_ros.executor.clock`)."""
        reason, detail = check_chunk(chunk, self.spec, self.cfg)
        if reason:
            return self.note_rejection(reason, detail)
        if self._last is None or not self._started:
            return self.note_rejection("not_running", "executor is not started (call start / the "
                                       "start service after a pose has been seen)")
        newest = self._active
        jump = self._clock.jump_at(now, lambda: self._state != "holding" or not self._last.at_rest())
        if jump is not None:  # the clock jumped since the last tick: map on the new clock
            self.note_clock_jump(jump)
        stamp, now = self._clock.to_motion(stamp), self._clock.to_motion(now)
        pending = self._handover.pending
        reason, detail, skipped = check_timing(
            stamp, now, self.spec, self.cfg, newest.stamp if newest is not None else None,
            pending.stamp if pending is not None else None)
        if reason:
            return self.note_rejection(reason, detail)
        # integrated on the next plain ticks (executor/deferred.py), not here
        seq = self._handover.accept(chunk, stamp, now, self._history.at(stamp),
                                    self.cfg.interpolation == "cubic")
        self.stats.chunks_accepted += 1
        return SubmitResult(True, skipped_steps=skipped, seq=seq)

    def note_clock_jump(self, delta_s: float) -> None:
        """The node clock jumped by ``delta_s`` (s) between two ticks (the node's clock jump
        callback): motion time stays where it is; counted in ``stats.clock_jumps``."""
        if self._last is None:
            return
        self._clock.note_jump(delta_s)
        self.stats.clock_jumps += 1
        self.stats.last_clock_jump_s = float(delta_s)

    # ------------------------------------------------------------------ ticks
    def tick(self, now: float, measured: Mapping[str, Pose] | None = None) -> TickCommand:
        """Compute the command for the control tick at ``now`` (s, node clock).

        Args:
            now: tick time; a tick at the previous tick's time repeats the previous command.
            measured: latest measured pose per arm (used when ``blend_from: measured``).
        """
        if self._last is None:
            return TickCommand(now, "idle", None)
        jumps = self._clock.jumps
        t = self._clock.advance(now, moving=self._state != "holding" or not self._last.at_rest())
        if t is None:  # repeated (or non-finite) tick: the same command again
            return TickCommand(now, self._state, self._targets(self._last),
                               chunk_seq=self.chunk_seq, motion_time=self._last.t)
        if self._clock.jumps != jumps:
            self.stats.clock_jumps += 1
            self.stats.last_clock_jump_s = self._clock.last_jump_s
        elif t - self._last.t > self._late_gap_s:  # the driver held the last command meanwhile
            return self._late_tick(now, t)
        seam, skipped = self._schedule(t, measured)
        if self._started and self._state == "running" and self._exhausted(t):
            self._begin_stop(watchdog=True)
        desired = self._desired(t)
        cmd, limited = self._limit(desired, t)
        self._last = cmd
        self._history.add(t, cmd.position, cmd.quat)
        if seam:
            self.stats.seams += 1
            self.stats.last_skipped_steps = skipped
            self.stats.skipped_steps_total += skipped
        request = self._want_request(t)
        return TickCommand(now, self._state, self._targets(cmd), seam, now if seam else None,
                           request, self.chunk_seq, skipped if seam else 0, limited, t)

    def after_tick(self) -> None:
        """Work for later ticks, done once the command is out (the node calls it after
        publishing; optional: without it the same work is done on the tick that needs it,
        with the same commands bit for bit). One of, per call: free the chunks the last
        handover dropped; the waiting chunk's next preparation stage (integration,
        float rows: :class:`~hermite_vla_ros.executor.deferred.DeferredChunk`); the
        strategy's :meth:`~hermite_vla_ros.executor.seams.base.SeamStrategy.prepare` (once per
        chunk); when the next tick will hand over to it, the strategy's
        :meth:`~hermite_vla_ros.executor.seams.base.SeamStrategy.ahead` from this tick's
        command (the seam's plan, so the seam tick only checks and samples it)."""
        self._handover.after_tick(self._last, self._active, self._state, self._started,
                                  self._seam, self.cfg)

    def unblended(self, t: float) -> PoseSample | None:
        """Plain concatenation at ``t``: the chunk ``none`` would follow from the same history
        (the newest in use, or the one before it until its horizon end while a leading seam
        runs), without seam treatment or limits; None when no chunk is in use."""
        return self._handover.unblended(t, self._active)

    def _late_tick(self, now: float, t: float) -> TickCommand:
        """A tick more than ``late_tick_factor`` periods after the last one (``t`` motion
        time): the driver has held the last command over the gap, so send it again and resume
        from rest there. What was planned from the moving command is dropped: a running
        chunk is rejoined by a jerk-limited transition from rest (its schedule goes on in
        time: the gap's steps are skipped, as latency alignment skips steps) unless the gap
        outlasted it (then the executor stops, as a plain tick past the horizon would), a stop
        is over, a move is planned again from here."""
        last = self._last
        moving = self._state != "holding" or not last.at_rest()
        if moving:
            self.stats.late_ticks += 1
            self.stats.last_late_tick_s = float(t - last.t)
        n = len(self.arms)
        zeros = [0.0] * (6 * n)
        rows = (last.floats[0], last.floats[1]) if last.floats is not None else (
            last.position.tolist(), [tuple(r) for r in last.quat.tolist()])
        held = MotionState(t, last.position.copy(), last.quat.copy(), np.zeros((n, 6)),
                           np.zeros((n, 6)), last.gripper.copy(),
                           floats=(rows[0], rows[1], zeros, zeros))
        self._last = held
        self._history.add(t, held.position, held.quat)
        self._stops.settling = False
        tr, self._transition, self._finished = self._transition, None, None
        if self._started and self._state == "running" and self._exhausted(t):
            self._begin_stop(watchdog=True, start=held)  # the gap outlasted the stream: rest
        elif self._state == "running" and self._active is not None:
            self._replan_onto_reference(held)
        elif self._state == "moving" and isinstance(tr, MoveTrajectory):
            self._stops.move_target, self._state = tr.target, "holding"  # planned again from rest
        elif self._state != "running":
            self._state = "holding"
        return TickCommand(now, self._state, self._targets(held), False, None,
                           self._want_request(t), self.chunk_seq, 0, False, t)

    def _targets(self, m: MotionState) -> dict[str, EETarget]:
        return {a: EETarget(Pose(m.position[i].copy(), m.quat[i].copy()), float(m.gripper[i]))
                for i, a in enumerate(self.arms)}

    # ------------------------------------------------------------------ handovers
    def _schedule(self, now: float, measured: Mapping[str, Pose] | None) -> tuple[bool, int]:
        """Hand over to the waiting chunk when it is due. Returns (is_seam, skipped steps)."""
        if not self._started:
            return False, 0
        pending = self._handover.take_due(now, self._active, self._state == "running",
                                          self._seam, self.cfg)
        if pending is None:
            return False, 0
        skipped = pending.steps_before(now)
        if pending.T - skipped < self.cfg.min_remaining_steps:
            self.note_rejection("too_late", f"chunk {pending.seq}: {skipped} of {pending.T} steps "
                                f"elapsed at takeover; need >= executor.min_remaining_steps = "
                                f"{self.cfg.min_remaining_steps} left")
            self._handover.requests.clear()  # ask again at once
            return False, 0
        self._hand_over(pending.path, now, measured)
        return True, skipped

    def _hand_over(self, new: ChunkPath, now: float, measured: Mapping[str, Pose] | None) -> None:
        start_pose = None
        if self.cfg.blend_from == "measured" and measured is not None and set(measured) >= set(self.arms):
            start_pose = (np.array([measured[a].position for a in self.arms], float),
                          quat_normalize(np.array([measured[a].quat_xyzw for a in self.arms], float)))
        new.t_start = now
        seam = self._handover.takeover(self._last, self._active, self._state == "running", new,
                                       now, start_pose, self._seam, self.cfg)
        self._handover.handed_over(seam, now, self._transition)
        self._active = new
        self.stats.chunks_executed += 1
        self._state = "running"
        self._transition, self._stops.settling = None, False
        self._reference = self._seam
        try:
            self._transition = self._seam.take_over(seam)
        except BlendError as exc:
            self._ruckig_failed(exc)

    def _want_request(self, now: float) -> bool:
        if not self._started or not self._handover.want_request(
                now, self._active, self._state == "running", self._seam, self.cfg):
            return False
        self.stats.requests += 1
        return True

    def _drop_seam_chunks(self) -> None:
        """The strategy forgets its chunks and is the reference again (see reconfigure)."""
        self._seam.clear()
        self._reference = self._seam  # strategy whose reference is followed

    def _exhausted(self, now: float) -> bool:
        """Nothing left to run: the strategy says so, or the newest chunk ended more than one
        seam (plus two ticks) ago, whatever transition is still going on."""
        active = self._active
        if active is None or now > active.end_time + self._seam_s + 2 * self.control_period:
            return True
        return self._seam.exhausted(now, active, self._transition is not None)

    # ------------------------------------------------------------------ the command
    def _follow(self, t: float) -> PoseSample:
        """The reference pose at ``t`` without transitions (the strategy's sample)."""
        return self._reference.sample(t, self._active, self.cfg)

    def _follow_rows(self, times: list[float]) -> list | None:
        """``_follow`` at ``times`` in plain floats where the reference is the plain running
        chunk (a strategy that does not override ``SeamStrategy.sample``: ``_follow(t)`` is
        ``active.sample(t)`` then), else None."""
        active = self._active
        if active is None or type(self._reference).sample is not SeamStrategy.sample:
            return None
        return [(p, q, (active, g)) for p, q, g in active.samples_f(times)]

    def _desired(self, now: float) -> PoseSample:
        self._finished = None
        tr = self._transition
        stops = self._stops
        if tr is not None:
            if isinstance(tr, (StopTrajectory, MoveTrajectory)):
                s = tr.sample(now)
                if tr.done(now):  # ``holding`` once the command itself is at rest there
                    self._transition, self._finished, stops.settling = None, tr, True
                return s
            if not tr.done(now):
                return tr.sample(now)
            self._transition = None
        if self._state == "running" and self._active is not None:
            return self._follow(now)
        if stops.settling:  # brake the command itself to rest (bounded, a few ticks)
            if not self._last.at_rest():
                return self._last.pose()
            stops.settling = False
            self._state = "holding"
        if self._state == "holding" and stops.move_target is not None and self._last.at_rest():
            self._start_move()
            if self._transition is not None:
                return self._transition.sample(now)
        return self._last.pose()

    def _limit(self, desired: PoseSample, now: float) -> tuple[MotionState, bool]:
        """The limiter's stages (:meth:`~.limit_stage.Limiter.limit`): the command at ``now``."""
        tr = self._transition if self._transition is not None else self._finished
        return self.limiter.limit(
            self._last, desired, now, running=self._state == "running", planned=tr,
            can_replan=self._can_replan, replan_spacing_s=self._seam_s, replan=self._replan,
            stats=self.stats)

    def _replan_allowed(self) -> bool:
        """Whether the limiter may re-plan onto the reference: a chunk is running."""
        return self._state == "running" and self._active is not None

    def _replan_onto_reference(self, start: MotionState) -> Transition | None:
        """A Ruckig transition from ``start`` onto the reference (or the hold pose)."""
        ref = FunctionPath(self._follow, rows=self._follow_rows) if self._active is not None \
            else HoldPath(start.pose())
        try:
            self._transition = self.limiter.transition_onto(
                start, ref, self._seam_s, self.control_period)
        except BlendError as exc:
            self._ruckig_failed(exc, start)
        return self._transition

    # ------------------------------------------------------------------ stops and moves
    def _ruckig_failed(self, exc: BlendError, start: MotionState | None = None) -> None:
        plan_failed(self.stats, exc)
        self._begin_stop(watchdog=False, start=start)

    def _begin_stop(self, watchdog: bool, start: MotionState | None = None) -> None:
        self._active = None
        if not self._started:
            self._handover.pending = None
        self._drop_seam_chunks()
        self.stats.watchdog_stops += int(watchdog)
        self._plan_stop(start)

    def _plan_stop(self, start: MotionState | None = None) -> None:
        """Decelerate to rest from ``start`` (default: the last command); state ``stopping``.
        Already ``holding`` with nothing planned: stay holding. The hold's command is
        constant (the final limiter brings any residue to rest), and a stop planned from the
        finite differences of its first tick (e.g. a reset pose pulled inside the box) would
        move the held command again."""
        self._stops.settling = False
        if start is None and self._state == "holding" and self._transition is None:
            return
        self._transition = self._stops.stop(start if start is not None else self._last,
                                            self.stats)
        self._state = "stopping" if self._transition is not None else "holding"

    def _start_move(self) -> None:
        """Plan the requested move from the (resting) last command."""
        self._transition = self._stops.move(self._last, self.stats)
        self._state = "moving" if self._transition is not None else "holding"
