"""Per-variant inference latency of the ``Policy`` (p50 / p99, ms), for ``bench policy`` and
the report's inference section.

Each variant is built at the config's default sizes (randomly initialised: latency does not
depend on the weights) or loaded from checkpoint paths, then timed end to end through
``LocalPolicy.infer_batch`` (validation, preprocessing, encoder, sampler, denormalisation).
Variants are timed round-robin, one call each per round (the order reversed every other round),
so background load hits them alike; ratios are against ``flow`` from the same run.
"""
from __future__ import annotations

import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np


def _policies(cfg, device: str, tmp: Path, variants: str, checkpoints: list[str],
              compile_sampler: bool) -> dict:
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.local_policy import LocalPolicy

    out = {}
    if checkpoints:
        for path in checkpoints:
            p = LocalPolicy.from_checkpoint(path, device, compile_sampler, warmup=False)
            out[f"{p.metadata['variant']}:{Path(path).name}"] = p
        return out
    for v in [s.strip() for s in variants.split(",") if s.strip()]:
        model = dataclasses.replace(cfg.model, variant=v)
        ck = create_untrained_checkpoint(tmp / v, cfg.chunk, model, seed=0)
        out[v] = LocalPolicy.from_checkpoint(ck, device, compile_sampler, warmup=False)
    return out


def time_policies(cfg, device: str, *, variants: str = "flow,reg,ch,dh",
                  checkpoints: list[str] | None = None, iters: int = 100, warmup: int = 5,
                  batch: int = 1, compile_sampler: bool = False) -> dict:
    """Time every policy (fresh default-size ``variants`` of ``cfg``'s model, or the
    ``checkpoints``) on ``device``, ``batch`` observations per call, ``iters`` timed rounds
    after ``warmup``; returns per-variant stats: ``p50_ms``, ``p99_ms``, ``mean_ms``,
    ``params``, ``p50_vs_flow`` (median per-round ratio) and ``p50_ratio_of_medians``."""
    with tempfile.TemporaryDirectory(prefix="bench_policy_") as tmp:
        policies = _policies(cfg, device, Path(tmp), variants, checkpoints or [],
                             compile_sampler)
        obs = {k: [p.dummy_observation()] * batch for k, p in policies.items()}
        for _ in range(warmup):
            for k, p in policies.items():
                p.infer_batch(obs[k])
        times: dict[str, list[float]] = {k: [] for k in policies}
        order = list(policies.items())
        for i in range(iters):
            for k, p in (order if i % 2 == 0 else order[::-1]):
                t0 = time.perf_counter()
                p.infer_batch(obs[k])
                times[k].append((time.perf_counter() - t0) * 1e3)
        rows = {}
        for k, p in policies.items():
            t = np.asarray(times[k])
            rows[k] = {"p50_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)),
                       "mean_ms": float(t.mean()), "params": p.metadata["num_parameters"]}
    base = next((k for k in rows if k.split(":")[0] == "flow"), None)
    for k, r in rows.items():
        # the median of per-round ratios: each round times every variant back to back, so
        # load that drifts over the run cancels (the ratio of the two medians does not)
        r["p50_vs_flow"] = (float(np.median(np.asarray(times[k]) / np.asarray(times[base])))
                            if base else None)
        r["p50_ratio_of_medians"] = r["p50_ms"] / rows[base]["p50_ms"] if base else None
    return rows
