"""One Ray Serve replica of a checkpoint: the fleet's unit of inference (``serve --ray``).

Each replica loads one checkpoint (:class:`~policy_server.local_policy.LocalPolicy`) and
answers already-checked observations. Concurrent requests that reach the same replica are
batched by Ray Serve (``@serve.batch``, up to ``max_batch`` requests, waiting at most
``max_wait_s`` seconds for company) into one forward pass; a batch that fails is re-run item
by item (:meth:`InferenceEngine._run_batch`, the single-process server's rule) so only the
request that breaks the policy fails.

The websocket protocol (handshake, auth, limits, schema checks) stays in
:class:`policy_server.server.server.PolicyServer`; see :mod:`policy_server.server.ray_fleet`.
Ray is imported here, so import this module only where Ray is installed.
"""
from __future__ import annotations

import asyncio
import os
import socket
from typing import Any

from ray import serve

__all__ = ["PolicyReplica"]


@serve.deployment(name="PolicyReplica")
class PolicyReplica:
    """A loaded checkpoint behind Ray Serve.

    Args:
        checkpoint: checkpoint directory (must exist on the replica's node).
        device: torch device of this replica (``cuda`` when it was given GPUs).
        seed: sampler noise seed (each replica has its own generator).
        max_batch: largest batch one forward pass takes (1 = no batching).
        max_wait_s: how long the first request of a batch waits for company, seconds.
    """

    def __init__(self, checkpoint: str, device: str = "cpu", seed: int = 0,
                 max_batch: int = 8, max_wait_s: float = 0.002) -> None:
        from policy_server.local_policy import LocalPolicy
        from policy_server.server.engine import InferenceEngine

        self._policy = LocalPolicy.from_checkpoint(checkpoint, device=device, seed=seed)
        # the engine is used only for its batch rule (_run_batch); it starts no threads
        self._engine = InferenceEngine(self._policy, threads=1, max_batch=max_batch)
        self._batched.set_max_batch_size(max_batch)
        self._batched.set_batch_wait_timeout_s(max_wait_s)
        self._id = f"{socket.gethostname()}:{os.getpid()}"
        self.batches = 0

    def metadata(self) -> dict[str, Any]:
        """The policy's handshake metadata (``variant``, ``action_spec``, ``observation_spec``)."""
        return dict(self._policy.metadata)

    def pid(self) -> int:
        """This replica's process id (tests kill it to check replacement)."""
        return os.getpid()

    @serve.batch(max_batch_size=8, batch_wait_timeout_s=0.002)
    async def _batched(self, observations: list[dict[str, Any]]) -> list[Any]:
        results, infer_ms = await asyncio.to_thread(self._engine._run_batch, observations)
        self.batches += 1
        out: list[Any] = []
        for r in results:
            if isinstance(r, BaseException):
                out.append(r)
            else:
                r = dict(r)
                r["fleet"] = {"replica": self._id, "batch_size": len(observations),
                              "replica_infer_ms": infer_ms}
                out.append(r)
        return out

    async def infer(self, observation: dict[str, Any]) -> dict[str, Any]:
        """One chunk for one observation (batched with concurrent ones on this replica).

        Raises:
            Exception: the policy's own failure for this observation.
        """
        result = await self._batched(observation)
        if isinstance(result, BaseException):
            raise result
        return result
