#!/usr/bin/env python3
"""Throughput of ``serve --ray`` (Ray Serve fleet behind the websocket front) against the
single-process server (``hermite-vla serve``), measured in one run, rounds interleaved.

    .venv/bin/python scripts/bench_ray_serve.py [--replicas 2] [--clients 1,4] [--rounds 3]
        [--per-client 8] [--image-size 64] [--variant flow] [--json]

Both servers serve the same seeded untrained checkpoint of ``--config``'s model (inference
cost equals a trained one's) with micro-batching up to 8 (the single-process engine's
batching; Serve's ``@serve.batch`` per replica for the fleet). Each round runs every client
count against both, alternating which goes first, so background load hits both alike.
Printed: per server and client count, the median over rounds of throughput (requests/s)
and of per-request p50 latency (ms), and the fleet / single ratio of median throughput.
A local Ray instance (``--num-cpus`` CPUs, loopback, no dashboard) is started and stopped.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _round(url: str, obs: dict, clients: int, per_client: int) -> tuple[float, float]:
    """(requests/s, p50 latency ms) of ``clients`` concurrent clients, ``per_client`` each."""
    from hermite_vla_ros.bench.server_timing import drive_clients

    lat, _sizes, wall = drive_clients(url, obs, clients, per_client)
    return clients * per_client / wall, float(np.percentile(lat, 50))


def main() -> int:
    from policy_server.models.heads.registry import head_names

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default="franka_sim")
    ap.add_argument("--variant", default="flow", choices=head_names())
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--replicas", type=int, default=2)
    ap.add_argument("--num-cpus", type=int, default=2, help="CPUs of the local Ray instance")
    ap.add_argument("--clients", default="1,4")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--per-client", type=int, default=8)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    os.environ.pop("RAY_ADDRESS", None)
    import ray

    from hermite_vla_ros.config import load_config
    from policy_server.checkpoint import create_untrained_checkpoint
    from policy_server.local_policy import LocalPolicy
    from policy_server.server.config import ServerConfig
    from policy_server.server.ray_fleet import (FleetOptions, FleetPolicy, deploy_fleet,
                                                front_config, shutdown_fleet, start_ray)
    from policy_server.server.server import ServerThread

    clients = [int(c) for c in args.clients.split(",")]
    cfg = load_config(args.config)
    model = cfg.model.replace(image_size=(args.image_size, args.image_size),
                              variant=args.variant)
    tmp = tempfile.mkdtemp(prefix="bench_fleet_")
    ck = create_untrained_checkpoint(Path(tmp) / "ck", cfg.chunk, model, seed=0)
    policy = LocalPolicy.from_checkpoint(ck)
    obs = policy.dummy_observation()
    load = os.getloadavg()
    start_ray(num_cpus=args.num_cpus)
    results: dict = {"single": {}, "fleet": {}}
    try:
        opts = FleetOptions(replicas=args.replicas, num_cpus_per_replica=args.num_cpus
                            / args.replicas, max_batch=8, max_wait_ms=2.0)
        fleet = FleetPolicy(deploy_fleet(str(ck), opts), opts)
        base = ServerConfig(port=0, max_batch=8, max_wait_ms=2.0,
                            max_clients=max(8, max(clients)))
        with ServerThread(policy, base) as single, \
                ServerThread(fleet, front_config(base, opts)) as front:
            urls = {"single": single.url, "fleet": front.url}
            for r in range(args.rounds):
                order = ("single", "fleet") if r % 2 == 0 else ("fleet", "single")
                for n in clients:
                    for name in order:
                        rps, p50 = _round(urls[name], obs, n, args.per_client)
                        results[name].setdefault(n, []).append((rps, p50))
        shutdown_fleet()
    finally:
        ray.shutdown()
    table = {}
    for n in clients:
        row = {}
        for name in ("single", "fleet"):
            rps = [x[0] for x in results[name][n]]
            p50 = [x[1] for x in results[name][n]]
            row[name] = {"rps_median": float(np.median(rps)), "p50_ms_median":
                         float(np.median(p50)), "rps_rounds": rps}
        row["fleet_over_single_rps"] = row["fleet"]["rps_median"] / row["single"]["rps_median"]
        table[n] = row
    out = {"replicas": args.replicas, "ray_num_cpus": args.num_cpus,
           "image_size": args.image_size, "variant": args.variant, "rounds": args.rounds,
           "per_client": args.per_client, "loadavg_before": load,
           "loadavg_after": os.getloadavg(), "cpus": os.cpu_count(), "clients": table}
    if args.json:
        print(json.dumps(out))
    else:
        print(f"load {load[0]:.1f} -> {out['loadavg_after'][0]:.1f} on {os.cpu_count()} CPUs; "
              f"{args.replicas} replicas, {args.rounds} rounds x {args.per_client} requests "
              f"per client, {args.variant} {args.image_size}px")
        for n, row in table.items():
            print(f"{n} clients: single {row['single']['rps_median']:.1f} req/s "
                  f"(p50 {row['single']['p50_ms_median']:.0f} ms), fleet "
                  f"{row['fleet']['rps_median']:.1f} req/s (p50 "
                  f"{row['fleet']['p50_ms_median']:.0f} ms), fleet/single "
                  f"{row['fleet_over_single_rps']:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
