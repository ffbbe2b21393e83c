"""``hermite-vla bench policy``: per-variant inference latency of the ``Policy`` (p50 / p99).

The arguments and the printed table; the timing is
:func:`hermite_vla_ros.bench.policy_timing.time_policies` (fresh default-size variants, or the
``--checkpoint`` paths, timed round-robin; ratios against ``flow`` from the same run).
"""
from __future__ import annotations

import argparse

from hermite_vla_ros.bench.policy_timing import time_policies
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
            report["devices"][dev] = time_policies(
                cfg, dev, variants=args.variants, checkpoints=args.checkpoint, iters=args.iters,
                warmup=args.warmup, batch=args.batch, compile_sampler=args.compile)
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
