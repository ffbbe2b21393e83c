"""``hermite-vla bench server``: policy-server round-trip latency and throughput, one run.

Measures, for a 2-camera 224x224 observation over loopback:
1. bare in-process inference (``LocalPolicy.infer``) vs. the client round trip through the
   websocket server (p50 / p99, ms, the two measured alternately) and the overhead
   (difference and ratio of the medians);
2. throughput (requests/s) and per-request latency with 1, 4 and 8 concurrent clients,
   with micro-batching off and on (``--rounds`` repetitions, the modes interleaved).

The measurements are :mod:`hermite_vla_ros.bench.server_timing`; this module parses the
arguments and prints the table.

Without ``--checkpoint`` a seeded untrained checkpoint of the configured variant is written to
a temporary directory (inference cost is the same as a trained one's).
"""
from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from hermite_vla_ros.bench.server_timing import (bench_observation, make_checkpoint,
                                                 measure_latency, merge_runs, throughput)
from hermite_vla_ros.cli.json_output import print_json
from policy_server.models.heads.registry import head_names


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", default=None, help="checkpoint directory (default: a "
                        "temporary untrained one with --image-size images)")
    parser.add_argument("--config", default="franka_sim",
                        help="platform config for the chunk/model of the temporary checkpoint")
    parser.add_argument("--variant", default=None, choices=head_names(),
                        help="variant of the temporary checkpoint (default: config's)")
    parser.add_argument("--image-size", type=int, default=224, help="camera images, pixels")
    parser.add_argument("--requests", type=int, default=30, help="sequential round trips")
    parser.add_argument("--per-client", type=int, default=6,
                        help="requests per client in each throughput run")
    parser.add_argument("--clients", default="1,4,8", help="concurrent client counts")
    parser.add_argument("--rounds", type=int, default=2,
                        help="throughput runs are repeated this many times, interleaving "
                        "batching off/on so background load hits both alike")
    parser.add_argument("--max-wait-ms", type=float, default=5.0, help="batching wait, ms")
    parser.add_argument("--device", default="cpu", help="torch device: cpu or cuda[:n]")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _make_checkpoint(args: argparse.Namespace, tmp: str) -> Path:
    return make_checkpoint(args.config, tmp, args.image_size, args.variant)


def run(args: argparse.Namespace) -> int:
    import torch

    from policy_server.local_policy import LocalPolicy

    torch.set_num_threads(max(1, torch.get_num_threads()))
    counts = [int(c) for c in args.clients.split(",") if c.strip()]
    with tempfile.TemporaryDirectory(prefix="hvr_bench_server_") as tmp:
        ckpt = Path(args.checkpoint) if args.checkpoint else _make_checkpoint(args, tmp)
        policy = LocalPolicy.from_checkpoint(ckpt, device=args.device)
        obs = bench_observation(policy)
        meta = policy.metadata
        lat = measure_latency(policy, obs, args.requests)
        runs: dict[tuple[int, int], list] = {}
        for _ in range(args.rounds):
            for n in counts:
                for mb in (1, max(n, 2)):
                    runs.setdefault((n, mb), []).append(
                        throughput(policy, obs, n, args.per_client, mb, args.max_wait_ms))
        tput = [merge_runs(r) for r in runs.values()]
    shapes = {k: list(v.shape) for k, v in obs["images"].items()}
    out = {"variant": meta["variant"], "T": meta["action_spec"]["T"],
           "D": meta["action_spec"]["D"], "images": shapes, "device": args.device,
           "latency": lat, "throughput": tput}
    if args.json:
        print_json(out)
        return 0
    print(f"policy {out['variant']} T={out['T']} D={out['D']} images {shapes} on {args.device}")
    b, r = lat["bare"], lat["round_trip"]
    print(f"bare inference      p50 {b['p50_ms']:8.2f} ms   p99 {b['p99_ms']:8.2f} ms  "
          f"(n={b['n']})")
    print(f"client round trip   p50 {r['p50_ms']:8.2f} ms   p99 {r['p99_ms']:8.2f} ms")
    print(f"overhead            p50 {lat['overhead_p50_ms']:8.2f} ms   ratio "
          f"{lat['ratio_p50']:.3f}x  (server infer p50 {lat['server_infer']['p50_ms']:.2f} ms, "
          f"decode+check p50 {lat['server_decode_check']['p50_ms']:.2f} ms, client encode "
          f"p50 {lat['client_encode']['p50_ms']:.2f} ms)")
    w = lat["paired_overhead"]
    print(f"round trip - server infer, per request: p50 {w['p50_ms']:.2f} ms   p99 "
          f"{w['p99_ms']:.2f} ms  (codec + checks + websocket + thread hand-off)")
    print("clients  batching  requests  throughput(req/s)  latency p50/p99 (ms)  mean batch")
    base = {t["clients"]: t["throughput_rps"] for t in tput if t["max_batch"] == 1}
    for t in tput:
        mode = "off" if t["max_batch"] == 1 else f"<= {t['max_batch']}"
        gain = t["throughput_rps"] / base[t["clients"]]
        print(f"{t['clients']:7d}  {mode:8s}  {t['requests']:8d}  {t['throughput_rps']:10.2f} "
              f"({gain:4.2f}x)  {t['latency']['p50_ms']:9.1f} / {t['latency']['p99_ms']:7.1f}"
              f"  {t['mean_batch']:10.2f}")
    return 0
