"""``hermite-vla bench-policy``: per-variant inference latency of the ``Policy`` (p50 / p99).

Each variant is built at the config's default sizes (randomly initialised: latency does not
depend on the weights) or loaded from ``--checkpoint`` paths, then timed end to end through
``LocalPolicy.infer`` (validation, preprocessing, encoder, sampler, denormalisation). Variants
are timed round-robin, one call each per round (the order reversed every other round), so
background load hits them alike; ratios are against ``flow`` from the same run.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from hermite_vla_ros.config import ConfigError, load_config
from hermite_vla_ros.cli.json_output import print_json
from policy_server.models.heads.registry import head_names


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="franka_sim", help="platform YAML or bundled name")
    parser.add_argument("--variants", default=",".join(head_names()),
                        help="comma-separated variants (default: every registered head, "
                             f"{','.join(head_names())})")
    parser.add_argument("--checkpoint", action="append", default=[],
                        help="time these checkpoints instead of fresh default-size models")
    parser.add_argument("--iters", type=int, default=100, help="timed calls per variant")
    parser.add_argument("--warmup", type=int, default=5, help="untimed calls per variant")
    parser.add_argument("--device", default="auto",
                        help="cpu, cuda or auto (cpu, plus cuda when present)")
    parser.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: default)")
    parser.add_argument("--batch", type=int, default=1, help="observations per call")
    parser.add_argument("--compile", action="store_true", help="torch.compile the sampler")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _policies(args, cfg, device: str, tmp: Path):
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.local_policy import LocalPolicy

    out = {}
    if args.checkpoint:
        for path in args.checkpoint:
            p = LocalPolicy.from_checkpoint(path, device, args.compile, warmup=False)
            out[f"{p.metadata['variant']}:{Path(path).name}"] = p
        return out
    for v in [s.strip() for s in args.variants.split(",") if s.strip()]:
        model = dataclasses.replace(cfg.model, variant=v)
        ck = create_untrained_checkpoint(tmp / v, cfg.chunk, model, seed=0)
        out[v] = LocalPolicy.from_checkpoint(ck, device, args.compile, warmup=False)
    return out


def bench_device(args, cfg, device: str) -> dict:
    """Time every policy on ``device``; returns per-variant stats (ms)."""
    with tempfile.TemporaryDirectory(prefix="bench_policy_") as tmp:
        policies = _policies(args, cfg, device, Path(tmp))
        obs = {k: [p.dummy_observation()] * args.batch for k, p in policies.items()}
        for _ in range(args.warmup):
            for k, p in policies.items():
                p.infer_batch(obs[k])
        times: dict[str, list[float]] = {k: [] for k in policies}
        order = list(policies.items())
        for i in range(args.iters):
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


def run(args: argparse.Namespace) -> int:
    import torch

    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        print(f"error: {exc}")
        return 2
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device == "auto":
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    else:
        devices = [args.device]
    report = {"config": str(args.config), "T": cfg.chunk.T, "D": cfg.chunk.D,
              "K": cfg.chunk.K, "iters": args.iters, "batch": args.batch,
              "threads": torch.get_num_threads(), "devices": {}}
    try:
        for dev in devices:
            report["devices"][dev] = bench_device(args, cfg, dev)
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    if args.json:
        print_json(report)
        return 0
    m = cfg.model
    print(f"bench-policy: T={cfg.chunk.T} D={cfg.chunk.D} K={cfg.chunk.K} "
          f"image={m.image_size[0]}x{m.image_size[1]} x{len(m.cameras)} cams "
          f"d_model={m.d_model} layers={m.expert_layers} flow_steps={m.flow_steps} "
          f"batch={args.batch} iters={args.iters} threads={report['threads']}")
    for dev, rows in report["devices"].items():
        print(f"[{dev}]")
        print(f"  {'variant':<16}{'p50 ms':>9}{'p99 ms':>9}{'mean ms':>9}{'vs flow':>9}"
              f"{'params':>11}")
        for k, r in rows.items():
            ratio = f"{r['p50_vs_flow']:.3f}" if r["p50_vs_flow"] is not None else "-"
            print(f"  {k:<16}{r['p50_ms']:>9.2f}{r['p99_ms']:>9.2f}{r['mean_ms']:>9.2f}"
                  f"{ratio:>9}{r['params']:>11,}")
    return 0
