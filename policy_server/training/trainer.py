"""The training loop: AdamW, warm-up + cosine, seeded, validation, checkpoints, resume.

Randomness is derived from ``(seed, step)`` (batch indices from a numpy generator, flow noise
and times from ``torch.manual_seed``), so a run resumed from a checkpoint at step s draws the
same batches and noise as an uninterrupted run would from step s on.

Output directory layout::

    <out>/checkpoints/step_<n>/   training checkpoints (weights + train state, resumable)
    <out>/final/                  inference export of the last step (no train state, no
                                  training parts such as Reg's auxiliary head)
    <out>/history.jsonl           one JSON line per logged / validated step
    <out>/frames/                 the training frames (``hermite-vla train`` builds it:
                                  :mod:`policy_server.data.frame_store`)

Camera frames are read per batch from a :class:`FrameStore` (uint8, once per rendered frame),
so memory does not grow with the number of frames. Every logged step records its wall time
(``step_ms``: batch reading, forward, backward, optimiser; ``step_cpu_ms`` its CPU time over
all threads) and the process's peak resident
memory so far (``peak_rss_mb``); :meth:`Trainer.run` logs both at every validation and at the
end.

Under ``torchrun`` or ``train --nproc N`` (environment ``WORLD_SIZE > 1``) the run is
data-parallel (PyTorch DDP, :mod:`policy_server.training.distributed`): each process takes
its slice of the same global batch; rank 0 writes the history, checkpoints and export.
"""
from __future__ import annotations

import json
import math
import resource
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch
from tqdm import tqdm

from policy_server.checkpoint import (
    CheckpointError,
    export_inference,
    load_checkpoint,
    read_train_state,
    save_checkpoint,
)
from vla_contracts.chunk_spec import ChunkSpec
from policy_server.data.augment import draw_shifts
from policy_server.data.chunks import ChunkDataset, check_episodes, compute_stats
from policy_server.data.episodes import Episode
from policy_server.data.frame_store import FrameStore
from policy_server.models.config import ModelConfig
from policy_server.models.losses import TrainingModel
from policy_server.normalization import Stats
from policy_server.training import distributed as ddp
from policy_server.training.schedule import lr_at

VAL_BATCHES = 4


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far (MiB; ``getrusage``'s ``ru_maxrss``)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / (2 ** 20 if sys.platform == "darwin" else 2 ** 10)  # bytes on macOS


@dataclass
class TrainResult:
    """Where the run ended."""

    final: Path
    last_checkpoint: Path
    step: int
    history: list[dict] = field(default_factory=list)


def split_episodes(episodes: Sequence[Episode], val_fraction: float):
    """Last ``ceil(val_fraction * n)`` episodes for validation, at least one for training."""
    n = len(episodes)
    n_val = min(n - 1, math.ceil(val_fraction * n)) if val_fraction > 0 else 0
    return list(episodes[: n - n_val]), list(episodes[n - n_val:])


def _step_seed(seed: int, step: int) -> int:
    return (seed * 1_000_003 + step * 7919 + 17) % (2 ** 63)


def _optimizer_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], list]:
    sd = opt.state_dict()
    tensors = {f"opt.{i}.{k}": v for i, st in sd["state"].items() for k, v in st.items()}
    return tensors, sd["param_groups"]


def _restore_optimizer(opt: torch.optim.Optimizer, tensors: dict[str, torch.Tensor],
                       groups: list) -> None:
    state: dict[int, dict[str, torch.Tensor]] = {}
    for key, v in tensors.items():
        if key.startswith("opt."):
            _, i, name = key.split(".", 2)
            state.setdefault(int(i), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": groups})


class Trainer:
    """One training run of one variant (see module docstring)."""

    def __init__(self, spec: ChunkSpec, model: ModelConfig, episodes: Sequence[Episode],
                 out_dir: str | Path, resume: str | Path | None = None,
                 device: str | torch.device = "cpu", progress: bool = True,
                 log: Callable[[str], None] = print, frames: FrameStore | None = None) -> None:
        """``episodes`` with images, or without (frames moved into ``frames``, see
        :class:`ChunkDataset`)."""
        self.spec, self.cfg, self.tc = spec, model, model.train
        from policy_server.local_policy import resolve_device

        self.out = Path(out_dir)
        self.device = resolve_device(device)
        self.dist = ddp.init_process_group(self.device)
        if self.dist is not None and self.device.type == "cuda":
            self.device = torch.device("cuda", self.dist.local_rank)
        self.main = self.dist is None or self.dist.is_main
        progress = progress and self.main
        self.progress, self.log = progress, log
        if self.tc.num_threads:
            torch.set_num_threads(self.tc.num_threads)
        check_episodes(episodes, spec, model)
        train_eps, val_eps = split_episodes(episodes, self.tc.val_fraction)
        self.start_step = 0
        torch.manual_seed(self.tc.seed)
        if self.dist is not None:
            ddp.shard(np.zeros(self.tc.batch_size), self.dist)  # divisible, or a clear error
            self.model = ddp.ShardedTrainingModel(spec, model, self.dist.rank,
                                                  self.dist.world_size).to(self.device)
        else:
            self.model = TrainingModel(spec, model).to(self.device)
        train_meta = None
        if resume is not None:
            ck = load_checkpoint(resume)
            mine = {k: v for k, v in model.to_dict().items() if k != "train"}
            theirs = {k: v for k, v in ck.model.to_dict().items() if k != "train"}
            if mine != theirs or ck.spec != spec:
                raise CheckpointError(f"{resume}: its chunk/model config (apart from "
                                      "model.train) differs from the one given; resume with "
                                      "the checkpoint's own config")
            tensors, train_meta = read_train_state(resume)
            self.model.net.load_state_dict(ck.net.state_dict())
            if self.model.aux is not None:
                aux = {k[4:]: v for k, v in tensors.items() if k.startswith("aux.")}
                self.model.aux.load_state_dict(aux)
            self.stats: Stats = ck.stats
            self.start_step = int(train_meta["step"])
        else:
            self.stats = compute_stats(train_eps, spec, model, seed=self.tc.seed)
        self.model.net.load_stats(self.stats)
        self.train_set = ChunkDataset(train_eps, spec, model, self.stats, frames)
        self.val_set = ChunkDataset(val_eps, spec, model, self.stats, frames) \
            if val_eps else None
        self.step_ms: list[float] = []  # wall time per step
        self.step_cpu_ms: list[float] = []  # CPU time of the process (all threads) per step
        self.opt = torch.optim.AdamW(self.model.parameters(), lr=self.tc.lr,
                                     weight_decay=self.tc.weight_decay)
        if train_meta is not None:
            _restore_optimizer(self.opt, tensors, train_meta["param_groups"])
        self.ddp_model = None
        if self.dist is not None:
            from torch.nn.parallel import DistributedDataParallel

            ids = [self.device.index] if self.device.type == "cuda" else None
            self.ddp_model = DistributedDataParallel(
                self.model, device_ids=ids, find_unused_parameters=self._has_unused())
        self.history: list[dict] = []
        if resume is None and self.main:  # a fresh run starts a fresh history
            (self.out / "history.jsonl").unlink(missing_ok=True)

    def _has_unused(self) -> bool:
        """Whether some parameter gets no gradient from the training loss (Reg with
        lambda = 0: the auxiliary head), probed on one batch without touching the run's
        random state or gradients; DDP must then look for unused parameters."""
        with torch.random.fork_rng(devices=[]):
            n = min(len(self.train_set), 2)
            loss, _ = self.model.loss(self.train_set.batch(np.arange(n), self.device))
            params = [p for p in self.model.parameters() if p.requires_grad]
            grads = torch.autograd.grad(loss, params, allow_unused=True)
        return any(g is None for g in grads)

    def _batch_index(self, step: int) -> np.ndarray:
        rng = np.random.default_rng(_step_seed(self.tc.seed, step))
        return rng.integers(0, len(self.train_set), size=self.tc.batch_size)

    def validate(self) -> dict[str, float] | None:
        """Mean loss terms over up to VAL_BATCHES fixed validation batches (no grad)."""
        if self.val_set is None:
            return None
        self.model.eval()
        sums: dict[str, float] = {}
        n = len(self.val_set)
        chunks = np.array_split(np.arange(n), min(VAL_BATCHES, max(1, n // self.tc.batch_size)))
        with torch.no_grad(), torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.tc.seed + 12345)
            for idx in chunks:
                _, terms = self.model.loss(self.val_set.batch(idx[: self.tc.batch_size],
                                                              self.device))
                for k, v in terms.items():
                    sums[k] = sums.get(k, 0.0) + v / len(chunks)
        self.model.train()
        return sums

    def save(self, step: int, path: Path) -> Path:
        """Training checkpoint after ``step`` optimiser steps (resumable)."""
        tensors, groups = _optimizer_tensors(self.opt)
        if self.model.aux is not None:
            tensors.update({f"aux.{k}": v for k, v in self.model.aux.state_dict().items()})
        meta = {"step": step, "param_groups": groups, "seed": self.tc.seed}
        return save_checkpoint(path, self.model.net, self.spec, self.cfg, self.stats, step,
                               tensors, meta)

    def _record(self, entry: dict) -> None:
        if not self.main:
            return
        self.history.append(entry)
        self.out.mkdir(parents=True, exist_ok=True)
        with open(self.out / "history.jsonl", "a") as f:
            f.write(json.dumps(entry) + "\n")

    def run(self) -> TrainResult:
        """Train from ``start_step`` to ``train.steps``; returns the final export's path."""
        tc = self.tc
        self.model.train()
        bar = tqdm(range(self.start_step, tc.steps), initial=self.start_step, total=tc.steps,
                   disable=not self.progress, desc=f"train {self.cfg.variant}", dynamic_ncols=True)
        last_ckpt = None
        for step in bar:
            lr = lr_at(step, tc.steps, tc.lr, tc.min_lr, tc.warmup_steps)
            for g in self.opt.param_groups:
                g["lr"] = lr
            t0, c0 = time.perf_counter(), time.process_time()
            torch.manual_seed(_step_seed(tc.seed, step))
            index = self._batch_index(step)
            shift = tc.random_shift_px if self.train_set.frame_rows else 0
            shifts = draw_shifts(len(index), len(self.train_set.frame_rows), shift) \
                if shift else None
            if self.dist is None:
                loss, terms = self.model.loss(self.train_set.batch(index, self.device, shift,
                                                                   shifts))
            else:  # this rank's slice of the same global batch; DDP averages the gradients
                assert self.ddp_model is not None
                batch = self.train_set.batch(ddp.shard(index, self.dist), self.device, shift,
                                             None if shifts is None else
                                             ddp.shard(shifts, self.dist))
                loss, terms = self.ddp_model(batch)
                terms = ddp.mean_terms(terms, self.dist, self.device)
            if not math.isfinite(terms["total"]):
                raise FloatingPointError(f"loss became {terms['total']} at step {step}; "
                                         f"terms {terms}; lower model.train.lr")
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            if tc.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), tc.grad_clip)
            self.opt.step()
            self.step_ms.append((time.perf_counter() - t0) * 1e3)
            self.step_cpu_ms.append((time.process_time() - c0) * 1e3)
            done = step + 1
            if done % tc.log_every == 0 or done == tc.steps:
                bar.set_postfix({k: f"{v:.4f}" for k, v in terms.items()}, refresh=False)
                self._record({"step": done, "lr": lr, **{f"train_{k}": v
                                                         for k, v in terms.items()},
                              "step_ms": self.step_ms[-1], "step_cpu_ms": self.step_cpu_ms[-1],
                              "peak_rss_mb": peak_rss_mb()})
            if self.main and tc.val_every and (done % tc.val_every == 0 or done == tc.steps):
                val = self.validate()
                if val is not None:
                    self._record({"step": done, **{f"val_{k}": v for k, v in val.items()}})
                    bar.write(f"step {done}: val " + " ".join(f"{k}={v:.4f}"
                                                              for k, v in val.items())
                              + f"; {self.cost_line()}")
            if tc.ckpt_every and done % tc.ckpt_every == 0:
                last_ckpt = self._save_main(done)
        bar.close()
        if self.main and self.step_ms:
            self.log(f"training cost: {self.cost_line()}")
        if last_ckpt is None or not last_ckpt.name.endswith(f"{tc.steps:06d}"):
            last_ckpt = self._save_main(tc.steps)
        final = self.out / "final"
        if self.main:
            export_inference(last_ckpt, final)
        self._barrier()
        return TrainResult(final, last_ckpt, tc.steps, self.history)

    def cost_line(self) -> str:
        """``<median> ms per step (<cpu> ms CPU; batch B, last <n> steps), peak RSS <x> MiB``
        (CPU time counts all threads and does not grow when other jobs share the cores)."""
        recent, cpu = self.step_ms[-200:], self.step_cpu_ms[-200:]
        med = float(np.median(recent)) if recent else float("nan")
        med_cpu = float(np.median(cpu)) if cpu else float("nan")
        return (f"{med:.1f} ms per step ({med_cpu:.1f} ms CPU; median, batch "
                f"{self.tc.batch_size}, last {len(recent)} steps), peak RSS "
                f"{peak_rss_mb():.0f} MiB")

    def _save_main(self, step: int) -> Path:
        """Rank 0 saves the checkpoint after ``step``; every rank waits for it."""
        path = self.out / "checkpoints" / f"step_{step:06d}"
        if self.main:
            self.save(step, path)
        self._barrier()
        return path

    def _barrier(self) -> None:
        if self.dist is not None:
            torch.distributed.barrier()
