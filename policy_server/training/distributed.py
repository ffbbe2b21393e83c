"""Data-parallel training with PyTorch DDP (``train --nproc N`` or under ``torchrun``).

What each process does, and why the run equals a single-process one at the same global batch:

- every rank draws the same global batch index at step s (the trainer's ``(seed, step)``
  numpy generator over all training chunks of all episodes) and keeps its contiguous block
  ``[r * b, (r + 1) * b)``, ``b = batch_size / world_size`` (:func:`shard`: the sampler is
  sharded per step over the episodes' chunks, not per epoch, so the batches are exactly the
  single-process ones);
- the flow noise and times are drawn for the whole global batch from the same
  ``(seed, step)`` torch seed and sliced the same way (:class:`ShardedTrainingModel`), so each
  sample sees the noise it would see in one process;
- DDP averages the gradients of the per-rank mean losses, which is the gradient of the global
  mean loss (equal shards); clipping and AdamW then run on identical gradients on every rank;
- logged loss terms are averaged over ranks (:func:`mean_terms`); rank 0 alone writes the
  history, checkpoints and the final export; every rank loads a ``--resume`` checkpoint.

Backend: NCCL when training on CUDA, gloo on CPU. Process groups come from the standard
``torchrun`` environment (``RANK``, ``WORLD_SIZE``, ``LOCAL_RANK``, ``MASTER_ADDR``,
``MASTER_PORT``); :func:`spawn` starts ``N`` local processes with it set (loopback).
"""
from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import torch
import torch.distributed as dist

from policy_server.models.losses import TrainingModel

__all__ = ["DistContext", "context_from_env", "init_process_group", "shard", "mean_terms",
           "ShardedTrainingModel", "spawn", "free_port"]


@dataclass(frozen=True)
class DistContext:
    """This process's place in the group."""

    rank: int
    world_size: int
    local_rank: int
    backend: str

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def context_from_env() -> tuple[int, int, int] | None:
    """``(rank, world_size, local_rank)`` from the torchrun environment, or None when this is
    not a distributed launch (no ``WORLD_SIZE`` or ``WORLD_SIZE=1``)."""
    world = int(os.environ.get("WORLD_SIZE", "1") or 1)
    if world <= 1:
        return None
    return (int(os.environ["RANK"]), world, int(os.environ.get("LOCAL_RANK", "0")))


def init_process_group(device: torch.device) -> DistContext | None:
    """Join the process group described by the environment (None when not distributed).

    Returns:
        the context; on CUDA the process's device is ``cuda:LOCAL_RANK``.
    """
    place = context_from_env()
    if place is None:
        return None
    rank, world, local = place
    backend = "nccl" if device.type == "cuda" else "gloo"
    if backend == "gloo" and os.environ.get("MASTER_ADDR", "") in ("127.0.0.1", "localhost"):
        os.environ.setdefault("GLOO_SOCKET_IFNAME", "lo")  # loopback only on one machine
    if backend == "nccl":
        torch.cuda.set_device(local)
    if not dist.is_initialized():
        dist.init_process_group(backend, rank=rank, world_size=world)
    return DistContext(rank, world, local, backend)


def shard(index: np.ndarray, ctx: DistContext) -> np.ndarray:
    """This rank's contiguous block of a global batch index.

    Raises:
        ValueError: the global batch is not divisible by the world size.
    """
    n = len(index)
    if n % ctx.world_size:
        raise ValueError(f"model.train.batch_size {n} is not divisible by the {ctx.world_size} "
                         f"training processes; use a multiple of {ctx.world_size}")
    b = n // ctx.world_size
    return index[ctx.rank * b:(ctx.rank + 1) * b]


def mean_terms(terms: dict[str, float], ctx: DistContext,
               device: torch.device | str = "cpu") -> dict[str, float]:
    """Loss terms averaged over ranks (the global batch's terms, equal shards); ``device``:
    where the reduction runs (the training device: NCCL reduces CUDA tensors only)."""
    keys = sorted(terms)
    t = torch.tensor([terms[k] for k in keys], dtype=torch.float64, device=device)
    dist.all_reduce(t)
    t /= ctx.world_size
    return {k: float(v) for k, v in zip(keys, t.tolist())}


class ShardedTrainingModel(TrainingModel):
    """:class:`TrainingModel` whose ``forward(batch)`` is the training loss with the flow noise
    and times of this rank's slice of the global batch (what DDP wraps). ``loss`` called
    directly (validation) draws noise for the batch it gets, as in one process."""

    def __init__(self, spec: Any, cfg: Any, rank: int, world_size: int) -> None:
        super().__init__(spec, cfg)
        self._rank, self._world = rank, world_size
        self._sharded = False

    def _flow_inputs(self, a: torch.Tensor):
        if not self._sharded:
            return super()._flow_inputs(a)
        b = a.shape[0]
        lo, hi = self._rank * b, (self._rank + 1) * b
        eps = torch.randn((b * self._world,) + tuple(a.shape[1:]), device=a.device,
                          dtype=a.dtype)[lo:hi]
        t = torch.rand(b * self._world, device=a.device, dtype=a.dtype)[lo:hi]
        t = t * (1 - self.cfg.t_min) + self.cfg.t_min
        tb = t.view(-1, 1, 1)
        return eps, t, tb * eps + (1 - tb) * a

    def forward(self, batch: dict) -> tuple[torch.Tensor, dict[str, float]]:
        self._sharded = True
        try:
            return self.loss(batch)
        finally:
            self._sharded = False


def free_port() -> int:
    """A free TCP port on loopback (for a local process group's rendezvous)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _entry(rank: int, fn: Callable[..., Any], world: int, port: int, fn_args: tuple) -> None:
    os.environ.update(RANK=str(rank), LOCAL_RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1",
                      MASTER_PORT=str(port), GLOO_SOCKET_IFNAME="lo")
    try:
        fn(*fn_args)
    finally:
        if dist.is_initialized():
            dist.destroy_process_group()


def spawn(fn: Callable[..., Any], nproc: int, *fn_args: Any) -> None:
    """Run ``fn(*fn_args)`` in ``nproc`` fresh processes forming one local process group
    (loopback rendezvous; each sees the torchrun environment variables).

    Raises:
        torch.multiprocessing.ProcessRaisedException: a process failed (its traceback).
    """
    import torch.multiprocessing as tmp

    tmp.start_processes(_entry, args=(fn, nproc, free_port(), fn_args), nprocs=nproc,
                        join=True, start_method="spawn")
