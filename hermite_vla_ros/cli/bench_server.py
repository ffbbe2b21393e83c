"""``hermite-vla bench-server``: policy-server round-trip latency and throughput, one run.

Measures, for a 2-camera 224x224 observation over loopback:
1. bare in-process inference (``LocalPolicy.infer``) vs. the client round trip through the
   websocket server (p50 / p99, ms, the two measured alternately) and the overhead
   (difference and ratio of the medians);
2. throughput (requests/s) and per-request latency with 1, 4 and 8 concurrent clients,
   with micro-batching off and on (``--rounds`` repetitions, the modes interleaved).

On a shared machine the difference of two medians is noisy; the per-request paired
overhead (client round trip minus the server's inference time of the same request) is the
steadier figure for what the server adds.

Without ``--checkpoint`` a seeded untrained checkpoint of the configured variant is written to
a temporary directory (inference cost is the same as a trained one's).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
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


def _stats(ms: list[float]) -> dict[str, float]:
    a = np.asarray(ms)
    return {"p50_ms": float(np.percentile(a, 50)), "p99_ms": float(np.percentile(a, 99)),
            "n": int(a.size)}


def make_checkpoint(config: str, tmp: str | Path, image_size: int = 224,
                    variant: str | None = None) -> Path:
    """An untrained checkpoint of ``config``'s model with ``image_size`` square images."""
    from hermite_vla_ros.config import load_config
    from policy_server.checkpoint import create_untrained_checkpoint

    cfg = load_config(config)
    model = cfg.model.replace(image_size=(image_size, image_size),
                              **({"variant": variant} if variant else {}))
    return create_untrained_checkpoint(Path(tmp) / "bench", cfg.chunk, model, seed=0)


def _make_checkpoint(args: argparse.Namespace, tmp: str) -> Path:
    return make_checkpoint(args.config, tmp, args.image_size, args.variant)


def bench_observation(policy) -> dict:
    """The policy's dummy observation with random (incompressible) camera pixels."""
    obs = policy.dummy_observation()
    obs["images"] = {k: np.random.default_rng(i).integers(0, 256, v.shape, dtype=np.uint8)
                     for i, (k, v) in enumerate(obs["images"].items())}
    return obs


def measure_latency(policy, obs: dict, n: int, warmup: int = 3) -> dict[str, Any]:
    """Bare inference vs. the websocket round trip, measured alternately (ms): ``bare``,
    ``round_trip`` (send -> reply), ``paired_overhead`` (round trip minus the same request's
    server inference) and ``client_overhead`` (the whole client call: encode + round trip +
    decode, minus the server inference)."""
    return _latency(policy, obs, n, warmup)


def _latency(policy, obs: dict, n: int, warmup: int = 3) -> dict[str, Any]:
    from policy_server.server.client import WebsocketClientPolicy
    from policy_server.server.config import ClientConfig, ServerConfig
    from policy_server.server.server import ServerThread

    with ServerThread(policy, ServerConfig(port=0)) as srv:
        client = WebsocketClientPolicy(ClientConfig(url=srv.url, api_key_env=""))
        for _ in range(warmup):
            policy.infer(obs)
            client.infer(obs)
        bare, rtt, server_infer, decode, enc, wire, call = [], [], [], [], [], [], []
        for _ in range(n):  # interleaved, so background load hits both alike
            t0 = time.perf_counter()
            policy.infer(obs)
            bare.append((time.perf_counter() - t0) * 1e3)
            t0 = time.perf_counter()
            r = client.infer(obs)
            call.append((time.perf_counter() - t0) * 1e3 - r["server_timing"]["infer_ms"])
            rtt.append(r["client_timing"]["round_trip_ms"])
            enc.append(r["client_timing"]["encode_ms"])
            server_infer.append(r["server_timing"]["infer_ms"])
            decode.append(r["server_timing"]["decode_ms"])
            wire.append(rtt[-1] - r["server_timing"]["infer_ms"])  # same request: paired
        client.close()
    b, r = _stats(bare), _stats(rtt)
    return {"bare": b, "round_trip": r, "overhead_p50_ms": r["p50_ms"] - b["p50_ms"],
            "ratio_p50": r["p50_ms"] / b["p50_ms"], "server_infer": _stats(server_infer),
            "server_decode_check": _stats(decode), "client_encode": _stats(enc),
            "paired_overhead": _stats(wire), "client_overhead": _stats(call)}


def drive_clients(url: str, obs: dict, clients: int, per_client: int
                  ) -> tuple[list[float], list[int], float]:
    """``clients`` concurrent websocket clients (connected and warmed first) each send
    ``per_client`` requests of ``obs`` to ``url``, started together. Returns the round trips
    (ms), the server's batch sizes (where the reply reports one) and the wall time (s)."""
    from policy_server.server.client import WebsocketClientPolicy
    from policy_server.server.config import ClientConfig

    conns = [WebsocketClientPolicy(ClientConfig(url=url, api_key_env="", request_timeout_s=120))
             for _ in range(clients)]
    for c in conns:
        c.infer(obs)  # connect + warm
    barrier = threading.Barrier(clients + 1)
    lat: list[float] = []
    sizes: list[int] = []
    lock = threading.Lock()

    def work(c) -> None:
        barrier.wait()
        for _ in range(per_client):
            r = c.infer(obs)
            with lock:
                lat.append(r["client_timing"]["round_trip_ms"])
                size = r.get("server_timing", {}).get("batch_size")
                if size is not None:
                    sizes.append(size)

    threads = [threading.Thread(target=work, args=(c,)) for c in conns]
    for t in threads:
        t.start()
    barrier.wait()
    t0 = time.perf_counter()
    for t in threads:
        t.join()
    wall = time.perf_counter() - t0
    for c in conns:
        c.close()
    return lat, sizes, wall


def _throughput(policy, obs: dict, clients: int, per_client: int, max_batch: int,
                max_wait_ms: float) -> dict[str, Any]:
    from policy_server.server.config import ServerConfig
    from policy_server.server.server import ServerThread

    cfg = ServerConfig(port=0, max_batch=max_batch, max_wait_ms=max_wait_ms,
                       max_clients=max(8, clients))
    with ServerThread(policy, cfg) as srv:
        lat, sizes, wall = drive_clients(srv.url, obs, clients, per_client)
    return {"clients": clients, "max_batch": max_batch, "lat": lat, "sizes": sizes,
            "wall_s": wall}


def _merge(runs: list[dict[str, Any]]) -> dict[str, Any]:
    lat = [x for r in runs for x in r["lat"]]
    sizes = [x for r in runs for x in r["sizes"]]
    wall = sum(r["wall_s"] for r in runs)
    return {"clients": runs[0]["clients"], "max_batch": runs[0]["max_batch"],
            "requests": len(lat), "throughput_rps": len(lat) / wall, "latency": _stats(lat),
            "mean_batch": float(np.mean(sizes))}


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
        lat = _latency(policy, obs, args.requests)
        runs: dict[tuple[int, int], list] = {}
        for _ in range(args.rounds):
            for n in counts:
                for mb in (1, max(n, 2)):
                    runs.setdefault((n, mb), []).append(
                        _throughput(policy, obs, n, args.per_client, mb, args.max_wait_ms))
        tput = [_merge(r) for r in runs.values()]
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
