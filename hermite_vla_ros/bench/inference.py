"""Inference per variant (p50 / p99 ms, CPU and CUDA when present), via ``bench-policy``.

The variants are timed round-robin in one process by
:func:`hermite_vla_ros.bench.policy_timing.time_policies` (so background load hits them alike);
ratios are against ``flow`` from the same run: the median of the per-round ratios (each round
times the variants back to back, so load drifting over the run cancels). Anchors: the paper's inference cost table
(Reg within 0.5 % of the flow baseline, Hermite tokens (DH) about 0.6x of flow on an H100);
targets: Reg within 2 % of flow, DH faster than flow.
"""
from __future__ import annotations

from typing import Any

from hermite_vla_ros.bench.common import Figure, at_most

ANCHORS = {"reg": "paper: within 0.5 % of flow (H100)", "dh": "paper: ~0.6x flow (H100)",
           "flow": "", "ch": ""}


def measure(config: str = "franka_sim", iters: int = 30, warmup: int = 3,
            variants: str = "flow,reg,ch,dh", devices: list[str] | None = None
            ) -> tuple[dict[str, Any], list[Figure]]:
    """Time every variant on every device; returns (raw rows, figures)."""
    import torch

    from hermite_vla_ros.bench.policy_timing import time_policies
    from hermite_vla_ros.config import load_config

    cfg = load_config(config)
    # the stack's CPU thread count (policy.torch_threads): more threads than free cores spin
    # in OpenMP and slow every variant on a shared machine
    threads = torch.get_num_threads()
    if cfg.policy.torch_threads:
        torch.set_num_threads(cfg.policy.torch_threads)
    if devices is None:
        devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    raw: dict[str, Any] = {"config": config, "image_size": list(cfg.model.image_size),
                           "cameras": list(cfg.model.cameras), "iters": iters,
                           "threads": torch.get_num_threads(), "devices": {}}
    figs: list[Figure] = []
    try:
        rows_by_dev = {dev: time_policies(cfg, dev, variants=variants, iters=iters,
                                          warmup=warmup) for dev in devices}
    finally:
        torch.set_num_threads(threads)
    for dev, rows in rows_by_dev.items():
        raw["devices"][dev] = rows
        for v, r in rows.items():
            figs.append(Figure("inference", f"{v} p50 [{dev}]", r["p50_ms"], "ms",
                               note=f"p99 {r['p99_ms']:.2f} ms, {r['params']:,} params"))
            figs.append(Figure("inference", f"{v} p99 [{dev}]", r["p99_ms"], "ms"))
            ratio = r.get("p50_vs_flow")
            if v == "flow" or ratio is None:
                continue
            target, met = "", None
            if v == "reg":
                target, met = "<= 1.02 (within 2 % of flow)", at_most(ratio, 1.02)
            elif v == "dh":
                target, met = "< 1.0 (faster than flow)", at_most(ratio, 0.9999)
            figs.append(Figure("inference", f"{v} / flow p50 [{dev}]", ratio, "ratio",
                               ANCHORS.get(v, ""), target, met))
    if "cuda" not in devices:
        figs.append(Figure("inference", "CUDA", float("nan"), "ms",
                           note="no CUDA device on this machine; the CUDA path is covered by "
                                "the CPU fallbacks' tests"))
    return raw, figs
