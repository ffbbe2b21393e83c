"""Inference off the event loop, with optional micro-batching of concurrent requests.

``InferenceEngine.infer(obs)`` is awaited by each connection handler. Without batching
(``max_batch == 1``) each request runs ``policy.infer`` on one of ``threads`` worker threads.
With batching, requests wait in a queue; a collector takes the first, waits up to
``max_wait_s`` for up to ``max_batch - 1`` more and runs them as one forward pass
(``policy.infer_batch(list_of_obs)``; a policy without it is called per item). Every request
gets its own result back through its own future, so clients never see each other's answers.
"""
from __future__ import annotations

import asyncio
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from policy_server.policy import Observation, Policy
from policy_server.server.errors import NonFiniteActionsError, PolicyOutputError

__all__ = ["InferenceEngine", "InferTiming", "check_actions"]


def check_actions(actions: Any) -> np.ndarray:
    """A policy's ``actions`` as an array, refused unless real and finite.

    Checked before any cast (a cast to float would drop a complex array's imaginary part).

    Returns:
        the actions as a numpy array (dtype unchanged).

    Raises:
        PolicyOutputError: not a real float or integer array (names the dtype).
        NonFiniteActionsError: NaN or infinite values (names how many and the first index).
    """
    try:
        arr = np.asarray(actions)
    except (TypeError, ValueError) as exc:
        raise PolicyOutputError(f"policy returned actions that are not an array ({exc}); "
                                f"allowed: a real float or integer (T, D) array") from None
    if arr.dtype.kind not in "fiu":
        raise PolicyOutputError(f"policy returned actions of dtype {arr.dtype}; allowed: "
                                f"real float or integer")
    bad = ~np.isfinite(arr)
    if bad.any():
        first = [int(i) for i in np.argwhere(bad)[0]]
        raise NonFiniteActionsError(
            f"policy returned non-finite actions: {int(bad.sum())} of {arr.size} values are "
            f"NaN or infinite, first at {first} = {arr[tuple(first)]}; every action must be "
            f"finite")
    return arr


@dataclass(frozen=True)
class InferTiming:
    """Where one request's time went (milliseconds) and the batch it ran in."""

    queue_ms: float
    infer_ms: float
    batch_size: int


def _split_batch(result: Any, n: int) -> list[dict[str, Any]]:
    """Accept ``infer_batch`` returning a list of per-item dicts, or one dict whose
    ``actions`` has a leading batch axis."""
    if isinstance(result, list):
        items = result
    elif isinstance(result, dict) and "actions" in result:
        timing = result.get("policy_timing", {})
        items = [{"actions": result["actions"][i], "policy_timing": timing} for i in range(n)]
    else:
        raise TypeError(f"infer_batch must return a list of {n} result dicts or a dict with "
                        f"batched 'actions', got {type(result).__name__}")
    if len(items) != n:
        raise ValueError(f"infer_batch returned {len(items)} results for {n} observations")
    return items


class InferenceEngine:
    """Run a policy's inference on worker threads, optionally micro-batched.

    Args:
        policy: the served policy (shared by all clients; must not keep per-request state).
        threads: worker threads (>= 1).
        max_batch: largest batch (1 disables batching).
        max_wait_s: how long a batch's first request waits for company, seconds.
        max_waiting: how many requests can be outstanding at most (the server passes its
            number of connected clients: each has at most one request in flight); a batch
            that already holds that many starts without waiting out ``max_wait_s``.
        robot_lane: give the reserved-slot clients (the robot) a worker thread of their own,
            outside the batches: ``infer(obs, robot=True)`` never waits behind another
            client's inference, only shares the CPU / GPU with it.
    """

    def __init__(self, policy: Policy, threads: int = 1, max_batch: int = 1,
                 max_wait_s: float = 0.002,
                 max_waiting: Callable[[], int] | None = None,
                 robot_lane: bool = False) -> None:
        self._policy = policy
        self._max_waiting = max_waiting
        self._threads = threads
        self._max_batch = max_batch
        self._max_wait_s = max_wait_s
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="policy-infer")
        self._robot_pool = (ThreadPoolExecutor(max_workers=1, thread_name_prefix="policy-robot")
                            if robot_lane else None)
        self._queue: asyncio.Queue | None = None
        self._collectors: list[asyncio.Task] = []
        self.batches_run = 0

    @property
    def pending(self) -> int:
        """Requests waiting for a batch (0 without batching)."""
        return self._queue.qsize() if self._queue is not None else 0

    @property
    def batching(self) -> bool:
        return self._max_batch > 1

    async def start(self) -> None:
        """Start the batch collectors (call from the serving event loop)."""
        if self.batching:
            self._queue = asyncio.Queue()
            self._collectors = [asyncio.create_task(self._collect(), name=f"batcher-{i}")
                                for i in range(self._threads)]

    async def stop(self) -> None:
        for task in self._collectors:
            task.cancel()
        for task in self._collectors:
            try:
                await task
            except asyncio.CancelledError:
                pass
        self._collectors = []
        self._pool.shutdown(wait=True, cancel_futures=True)
        if self._robot_pool is not None:
            self._robot_pool.shutdown(wait=True, cancel_futures=True)

    def _run_one(self, obs: Observation) -> tuple[dict[str, Any], float]:
        t0 = time.perf_counter()
        result = self._policy.infer(obs)
        return result, (time.perf_counter() - t0) * 1e3

    def _run_each(self, batch: list[Observation]) -> list[dict[str, Any] | BaseException]:
        out: list[dict[str, Any] | BaseException] = []
        for obs in batch:
            try:
                out.append(self._policy.infer(obs))
            except Exception as exc:  # handed to that request's waiter, which refuses it
                out.append(exc)
        return out

    def _run_batch(self, batch: list[Observation]
                   ) -> tuple[list[dict[str, Any] | BaseException], float]:
        """One forward pass; if it fails and holds several requests, each is re-run alone so
        only the request that breaks the policy is refused."""
        t0 = time.perf_counter()
        infer_batch = getattr(self._policy, "infer_batch", None)
        if infer_batch is None:
            results = self._run_each(batch)
        elif len(batch) == 1:
            results = _split_batch(infer_batch(batch), 1)
        else:
            try:
                results = _split_batch(infer_batch(batch), len(batch))
            except Exception:
                results = self._run_each(batch)
        return results, (time.perf_counter() - t0) * 1e3

    async def infer(self, obs: Observation, robot: bool = False
                    ) -> tuple[dict[str, Any], InferTiming]:
        """Infer one observation (``robot``: on the robot lane when there is one); the
        policy's exceptions propagate to the caller.

        Raises:
            PolicyOutputError: the result's ``actions`` are not real and finite
                (:func:`check_actions`; :class:`NonFiniteActionsError` for NaN / inf).
        """
        loop = asyncio.get_running_loop()
        t_enq = time.perf_counter()
        lane = self._robot_pool if robot and self._robot_pool is not None else (
            None if self.batching else self._pool)
        if lane is not None:  # the robot's own worker, or the shared ones without batching
            result, infer_ms = await loop.run_in_executor(lane, self._run_one, obs)
            total_ms = (time.perf_counter() - t_enq) * 1e3
            answer = result, InferTiming(max(total_ms - infer_ms, 0.0), infer_ms, 1)
        else:
            fut: asyncio.Future = loop.create_future()
            assert self._queue is not None, "InferenceEngine.start() was not awaited"
            await self._queue.put((obs, fut, t_enq))
            answer = await fut
        if isinstance(answer[0], dict) and "actions" in answer[0]:
            check_actions(answer[0]["actions"])
        return answer

    async def _collect(self) -> None:
        loop = asyncio.get_running_loop()
        assert self._queue is not None
        while True:
            batch = [await self._queue.get()]
            deadline = loop.time() + self._max_wait_s
            while len(batch) < self._max_batch:
                if self._max_waiting is not None and len(batch) >= self._max_waiting():
                    break  # everyone who could send a request already has
                if not self._queue.empty():  # already waiting: joins even past the deadline
                    batch.append(self._queue.get_nowait())
                    continue
                remaining = deadline - loop.time()
                if remaining <= 0:
                    break
                try:
                    batch.append(await asyncio.wait_for(self._queue.get(), remaining))
                except TimeoutError:
                    break
            live = [item for item in batch if not item[1].done()]
            if not live:
                continue
            t_start = time.perf_counter()
            try:
                results, infer_ms = await loop.run_in_executor(
                    self._pool, self._run_batch, [obs for obs, _, _ in live])
            except Exception as exc:  # delivered to every waiting request, which refuses it
                for _, fut, _ in live:
                    if not fut.done():
                        fut.set_exception(exc)
                continue
            self.batches_run += 1
            for (_, fut, t_enq), result in zip(live, results):
                if fut.done():
                    continue
                if isinstance(result, BaseException):
                    fut.set_exception(result)
                else:
                    queue_ms = (t_start - t_enq) * 1e3
                    fut.set_result((result, InferTiming(queue_ms, infer_ms, len(live))))
