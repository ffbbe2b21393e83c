"""Policy-server latency and throughput measurements, for ``bench server``, the report's
server section and ``scripts/bench_ray_serve.py``: bare in-process inference vs. the websocket
round trip (measured alternately, ms) and concurrent clients with micro-batching off and on.

On a shared machine the difference of two medians is noisy; the per-request paired overhead
(client round trip minus the server's inference time of the same request) is the steadier
figure for what the server adds.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from hermite_vla_ros.analysis.metrics import tail_summary


def stats(ms: list[float]) -> dict[str, float]:
    """p50 / p99 (ms) and the sample count of ``ms`` (:func:`~.metrics.tail_summary`)."""
    s = tail_summary(ms)
    return {"p50_ms": s["p50"], "p99_ms": s["p99"], "n": s["n"]}


def make_checkpoint(config: str, tmp: str | Path, image_size: int = 224,
                    variant: str | None = None) -> Path:
    """An untrained checkpoint of ``config``'s model with ``image_size`` square images."""
    from hermite_vla_ros.config import load_config
    from policy_server.checkpoint import create_untrained_checkpoint

    cfg = load_config(config)
    model = cfg.model.replace(image_size=(image_size, image_size),
                              **({"variant": variant} if variant else {}))
    return create_untrained_checkpoint(Path(tmp) / "bench", cfg.chunk, model, seed=0)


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
    b, r = stats(bare), stats(rtt)
    return {"bare": b, "round_trip": r, "overhead_p50_ms": r["p50_ms"] - b["p50_ms"],
            "ratio_p50": r["p50_ms"] / b["p50_ms"], "server_infer": stats(server_infer),
            "server_decode_check": stats(decode), "client_encode": stats(enc),
            "paired_overhead": stats(wire), "client_overhead": stats(call)}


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


def throughput(policy, obs: dict, clients: int, per_client: int, max_batch: int,
                max_wait_ms: float) -> dict[str, Any]:
    """One throughput run: ``clients`` concurrent clients against an in-process server of
    ``policy`` batching up to ``max_batch`` (waiting up to ``max_wait_ms``); raw round trips
    (ms), batch sizes and the wall time (s), for :func:`merge_runs`."""
    from policy_server.server.config import ServerConfig
    from policy_server.server.server import ServerThread

    cfg = ServerConfig(port=0, max_batch=max_batch, max_wait_ms=max_wait_ms,
                       max_clients=max(8, clients))
    with ServerThread(policy, cfg) as srv:
        lat, sizes, wall = drive_clients(srv.url, obs, clients, per_client)
    return {"clients": clients, "max_batch": max_batch, "lat": lat, "sizes": sizes,
            "wall_s": wall}


def merge_runs(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Repeated :func:`throughput` runs of one mode -> requests, requests/s, latency, mean
    batch."""
    lat = [x for r in runs for x in r["lat"]]
    sizes = [x for r in runs for x in r["sizes"]]
    wall = sum(r["wall_s"] for r in runs)
    return {"clients": runs[0]["clients"], "max_batch": runs[0]["max_batch"],
            "requests": len(lat), "throughput_rps": len(lat) / wall, "latency": stats(lat),
            "mean_batch": float(np.mean(sizes))}
