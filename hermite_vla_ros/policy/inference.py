"""Inference off the ROS callback thread. Pure core: no rclpy.

:class:`InferenceWorker` owns one thread that calls ``policy.infer``. ``submit`` never blocks:
it puts the request in a one-slot mailbox (a newer request replaces one not started yet, and
the replaced one is counted in ``superseded``), so chunk requests that arrive while a chunk is
being computed are answered with the freshest observation, never queued up behind it.

Real-time chunking: with ``prefix_for`` set, the committed prefix of each request is built
when its inference starts (so it sees the chunk published just before) and travels as the
observation key :data:`~vla_contracts.action_prefix.PREFIX_KEY` (wire form), which local and
remote backends both read.

Injected delay (``policy.inject_delay_*``, :mod:`~hermite_vla_ros.policy.delay`): with a
``delay`` injector and the node ``clock``, a computed chunk is held on the worker thread until
the node clock (sim time under ``use_sim_time``) reaches its release time, then handed on; a
request arriving meanwhile waits in the mailbox as it would behind a slow inference. The hold
sleeps (no polling): a timed wait of the node-clock time left, as wall s (exact when the node
clock is wall time), woken early by :meth:`InferenceWorker.clock_advanced` (the node calls it
when a sim clock moves, so a sim clock running ahead of wall time releases on time) and by
``close``, which ends a hold at once. The delay
of a request is drawn in ``submit`` (the caller's thread, where episodes start), so the draws of
an episode are the same whatever inference of the previous one is still running.

Episodes: ``new_episode`` (called on an episode start) numbers the requests submitted after it;
a chunk of an earlier episode that is still computed or held is never handed on (counted in
``dropped_old_episode``), nor is a request of an earlier episode still waiting.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np

from policy_server.policy import Policy
from policy_server.server.engine import check_actions
from policy_server.server.errors import PolicyOutputError
from vla_contracts.action_prefix import PREFIX_KEY, ActionPrefix
from hermite_vla_ros.policy.delay import DelayInjector


@dataclass(frozen=True)
class InferenceRequest:
    """One chunk to compute: the observation, its stamp (s, node clock), and when the
    request arrived (``received_wall``, ``time.perf_counter()`` seconds). ``delay_s`` (the
    injected delay, s) and ``episode`` are filled in by :meth:`InferenceWorker.submit`."""

    observation: dict[str, Any]
    obs_stamp: float
    received_wall: float
    request_stamp: float = 0.0
    received_clock: float | None = None  # node clock (s) at arrival; an injected delay counts
    # from it, so a worker with one refuses a request without it
    delay_s: float = 0.0
    episode: int = 0


@dataclass(frozen=True)
class InferenceResult:
    """A computed chunk and its timing: ``infer_ms`` (policy call, wall), ``queue_ms``
    (request arrival to inference start, wall), ``policy_timing`` (the backend's own),
    ``delay_ms`` (the injected delay drawn for it, node clock; 0 = none)."""

    request: InferenceRequest
    actions: np.ndarray
    infer_ms: float
    queue_ms: float
    seq: int
    policy_timing: dict[str, Any] = field(default_factory=dict)
    prefix: ActionPrefix | None = None
    delay_ms: float = 0.0


class InferenceWorker:
    """Run ``policy.infer`` on a dedicated thread.

    Args:
        policy: the backend.
        expected_shape: (T, D) every chunk must have.
        on_result: called on the worker thread with each :class:`InferenceResult`.
        on_error: called on the worker thread with (request, exception) when the backend
            raises or returns a malformed chunk; the worker keeps serving later requests
            (each failure is reported, none is silently retried).
        prefix_for: real-time chunking: the committed prefix of a request (or None), called
            on the worker thread when its inference starts.
        delay: injected delay (None or inactive: none); needs ``clock``.
        clock: the node clock (s), which an injected delay is counted on.

    Every backend's actions (local or remote) must be a real, finite ``expected_shape``
    array; any other is never handed to ``on_result``: it is counted in ``bad_actions``
    (and ``failed``) and reported to ``on_error`` as a
    :class:`~policy_server.server.errors.PolicyOutputError` naming the dtype, shape or the
    first non-finite index.
    """

    def __init__(self, policy: Policy, expected_shape: tuple[int, int],
                 on_result: Callable[[InferenceResult], None],
                 on_error: Callable[[InferenceRequest, Exception], None],
                 prefix_for: Callable[[InferenceRequest], ActionPrefix | None] | None = None,
                 delay: DelayInjector | None = None, clock: Callable[[], float] | None = None
                 ) -> None:
        if delay is not None and delay.active and clock is None:
            raise ValueError("InferenceWorker: an injected delay needs the node clock")
        self.delay = delay if delay is not None and delay.active else None
        self.clock = clock
        self.policy = policy
        self.prefix_for = prefix_for
        self.expected_shape = tuple(expected_shape)
        self.on_result, self.on_error = on_result, on_error
        self.superseded = 0
        self.completed = 0
        self.failed = 0
        self.bad_actions = 0  # chunks refused for their dtype, shape or non-finite values
        self.dropped_old_episode = 0  # chunks (and waiting requests) of an earlier episode
        self.episode = 0
        self._cv = threading.Condition()
        self._pending: InferenceRequest | None = None
        self._busy = False
        self._stop = False
        self._release_s: float | None = None  # node-clock release time of the chunk held
        self._thread = threading.Thread(target=self._run, name="policy-inference", daemon=True)
        self._thread.start()

    @property
    def busy(self) -> bool:
        """True while a chunk is being computed or one is waiting."""
        with self._cv:
            return self._busy or self._pending is not None

    def submit(self, request: InferenceRequest) -> None:
        """Hand a request to the worker (never blocks); it belongs to the current episode and
        its injected delay is drawn now.

        Raises:
            ValueError: an injected delay is active and the request has no ``received_clock``
                (its release time would be the delay past clock zero, i.e. no delay at all).
        """
        if self.delay is not None and request.received_clock is None:
            raise ValueError("InferenceRequest.received_clock (node clock s at arrival) is "
                             "required with an injected delay: it is where the delay counts from")
        with self._cv:
            delay_s = self.delay.draw_s() if self.delay is not None else 0.0
            request = replace(request, delay_s=delay_s, episode=self.episode)
            if self._pending is not None:
                self.superseded += 1
            self._pending = request
            self._cv.notify()

    def new_episode(self) -> None:
        """An episode starts: the injected delay is reseeded for it, and no chunk of an earlier
        episode is handed on any more (a waiting request of one is dropped)."""
        with self._cv:
            self.episode += 1
            if self.delay is not None:
                self.delay.new_episode()
            if self._pending is not None:
                self._pending = None
                self.dropped_old_episode += 1

    def clock_advanced(self) -> None:
        """The node clock moved (a sim clock's tick): wake a held chunk whose release time has
        come. Cheap when nothing is held."""
        with self._cv:
            if self._release_s is not None and self.clock() >= self._release_s:
                self._cv.notify_all()

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop after the chunk in progress (a pending one is dropped; a held one is not
        published)."""
        with self._cv:
            self._stop = True
            self._pending = None
            self._cv.notify()
        self._thread.join(timeout_s)

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._stop:
                    self._cv.wait()
                if self._stop:
                    return
                req, self._pending = self._pending, None
                self._busy = True
            try:
                self._infer(req)
            finally:
                with self._cv:
                    self._busy = False

    def _infer(self, req: InferenceRequest) -> None:
        t0 = time.perf_counter()
        prefix = None
        try:
            obs = req.observation
            prefix = self.prefix_for(req) if self.prefix_for is not None else None
            if prefix is not None:
                obs = dict(obs, **{PREFIX_KEY: prefix.to_wire()})
            out = self.policy.infer(obs)
            actions = self._checked(out["actions"])
        except Exception as exc:  # noqa: BLE001 - reported to the node, which publishes it
            self.failed += 1
            self.bad_actions += isinstance(exc, PolicyOutputError)
            self.on_error(req, exc)
            return
        t1 = time.perf_counter()
        if self.delay is not None:
            if not self._hold(self.delay.release_at(req.delay_s, req.received_clock, self.clock())):
                return  # closed while holding
        with self._cv:  # held through on_result: an episode cannot start in between
            if req.episode != self.episode:
                self.dropped_old_episode += 1
                return
            self.completed += 1
            self.on_result(InferenceResult(req, actions, (t1 - t0) * 1e3,
                                           (t0 - req.received_wall) * 1e3, self.completed,
                                           dict(out.get("policy_timing", {})), prefix,
                                           req.delay_s * 1e3))

    def _hold(self, release_s: float) -> bool:
        """Sleep until the node clock reaches ``release_s`` (s): each wait lasts the node-clock
        time left, in wall s, or ends early on :meth:`clock_advanced` past the release or on
        ``close``. False when the worker is closed meanwhile."""
        with self._cv:
            self._release_s = release_s
            try:
                while not self._stop:
                    left_s = release_s - self.clock()
                    if left_s <= 0:
                        return True
                    self._cv.wait(left_s)
                return False
            finally:
                self._release_s = None

    def _checked(self, raw: object) -> np.ndarray:
        """The backend's actions as float64, or :class:`PolicyOutputError` (dtype and
        finiteness checked before any cast, then the shape)."""
        actions = check_actions(raw)
        if actions.shape != self.expected_shape:
            raise PolicyOutputError(f"policy returned actions of shape {actions.shape}, "
                                    f"expected (T, D) = {self.expected_shape}")
        return actions.astype(np.float64)
