"""Policy-server round-trip overhead for the 2-camera 224x224 observation (~300 KB), loopback.

The server runs as its own process (``hermite-vla serve``, as deployed: a client and a server
in one process share the GIL, and a thread waiting for it can wait a whole switch interval,
5 ms); this process is the client, and also times bare inference of the same checkpoint,
alternating with the round trips. The overhead figures are per request (the client's time
minus the server's inference time of the same request), so they do not depend on how fast
the model is. The in-process figure (``ServerThread``, what
:func:`hermite_vla_ros.bench.server_timing.measure_latency` measures) is reported beside it. Anchors: openpi's server and client (about 1.2 ms p50 on
this machine) and the floor, one copy of the observation's bytes (measured here).
Target: <= 1.0 ms p50 / 2 ms p99.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from typing import Any

import numpy as np

from hermite_vla_ros.bench.common import Figure, at_most

OPENPI_ANCHOR = "openpi: ~1.2 ms p50 (this machine)"


def copy_floor_us(nbytes: int, repeats: int = 200) -> float:
    """Median time of one copy of ``nbytes`` bytes (us): the floor of any serving path."""
    src = np.random.default_rng(0).integers(0, 256, nbytes, dtype=np.uint8)
    dst = np.empty_like(src)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.copyto(dst, src)
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e6)


@contextmanager
def served(checkpoint, config: str, timeout_s: float = 120.0):
    """``hermite-vla serve`` of ``checkpoint`` on a free loopback port, in its own process;
    yields its ``ws://`` URL."""
    argv = [sys.executable, "-m", "hermite_vla_ros.cli.main", "serve", "--checkpoint",
            str(checkpoint), "--config", config, "--port", "0", "--api-key-env", "",
            "--log-level", "WARNING"]
    # one torch thread, as policy.torch_threads in the platform configs: idle OpenMP workers
    # spin after each forward pass and would take the event loop's core on a small machine
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            env=env)
    try:
        end = time.monotonic() + timeout_s
        url = None
        while url is None:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                raise RuntimeError(f"hermite-vla serve exited with code {proc.returncode}")
            m = re.search(r"on (wss?://[0-9.]+:[0-9]+)", line)
            url = m.group(1) if m and line.startswith("serving") else None
            if time.monotonic() > end:
                raise TimeoutError(f"hermite-vla serve not listening within {timeout_s:g} s")
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


_INSTANT_SERVER = """
import json, sys, threading, numpy as np
from policy_server.server.config import ServerConfig
from policy_server.server.server import ServerThread
meta = json.loads(sys.argv[1])
T, D = meta["action_spec"]["T"], meta["action_spec"]["D"]
class Instant:  # the serving path alone: no model work, the same checks and codec
    metadata = meta
    def infer(self, obs):
        return {"actions": np.zeros((T, D), np.float32), "policy_timing": {"infer_ms": 0.0}}
    def reset(self):
        pass
with ServerThread(Instant(), ServerConfig(port=0)) as srv:
    print("serving instant on", srv.url, flush=True)
    threading.Event().wait()
"""


@contextmanager
def served_instant(metadata: dict, timeout_s: float = 60.0):
    """A server process whose policy answers at once (zeros of the checkpoint's layout,
    its ``observation_spec`` checked as usual): the serving path without the model's CPU
    load; yields its URL."""
    meta = {k: metadata[k] for k in ("variant", "action_spec", "observation_spec")}
    proc = subprocess.Popen([sys.executable, "-c", _INSTANT_SERVER, json.dumps(meta)],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        end = time.monotonic() + timeout_s
        while True:
            line = proc.stdout.readline()
            m = re.search(r"on (ws://[0-9.]+:[0-9]+)", line)
            if m:
                break
            if (not line and proc.poll() is not None) or time.monotonic() > end:
                raise RuntimeError("the instant policy server did not start")
        yield m.group(1)
    finally:
        proc.terminate()
        proc.wait(10.0)


def remote_latency(policy, obs: dict, url: str, n: int, warmup: int = 5,
                   bare: bool = True) -> dict[str, Any]:
    """Against a server at ``url``: per request, the client call minus the server's
    inference (``client_overhead``) and the round trip alone minus it (``paired_overhead``),
    and bare in-process inference of ``policy`` alternating with them (ms)."""
    from hermite_vla_ros.bench.server_timing import stats as _stats
    from policy_server.server.client import WebsocketClientPolicy
    from policy_server.server.config import ClientConfig

    client = WebsocketClientPolicy(ClientConfig(url=url, api_key_env="", request_timeout_s=60))
    try:
        for _ in range(warmup):
            client.infer(obs)
            if bare:
                policy.infer(obs)
        times, wire, call, infer, decode = [], [], [], [], []
        for _ in range(n):
            if bare:
                t0 = time.perf_counter()
                policy.infer(obs)
                times.append((time.perf_counter() - t0) * 1e3)
            t0 = time.perf_counter()
            r = client.infer(obs)
            total = (time.perf_counter() - t0) * 1e3
            st = r["server_timing"]
            infer.append(st["infer_ms"])
            decode.append(st["decode_ms"])
            call.append(total - st["infer_ms"])
            wire.append(r["client_timing"]["round_trip_ms"] - st["infer_ms"])
    finally:
        client.close()
    return {"bare": _stats(times or [float("nan")]), "server_infer": _stats(infer), "server_decode_check":
            _stats(decode), "paired_overhead": _stats(wire), "client_overhead": _stats(call)}


def measure(config: str = "franka_sim", requests: int = 60, image_size: int = 224,
            variant: str = "reg") -> tuple[dict[str, Any], list[Figure]]:
    """Round-trip overhead on loopback; returns (raw numbers, figures)."""
    from hermite_vla_ros.bench.server_timing import (bench_observation, make_checkpoint,
                                                     measure_latency)
    from policy_server.local_policy import LocalPolicy

    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # like the server process (and policy.torch_threads)
    with tempfile.TemporaryDirectory(prefix="hvr_bench_srv_") as tmp:
        ckpt = make_checkpoint(config, tmp, image_size, variant)
        policy = LocalPolicy.from_checkpoint(ckpt, device="cpu")
        obs = bench_observation(policy)
        nbytes = int(sum(v.nbytes for v in obs["images"].values()) + obs["state"].nbytes)
        with served(ckpt, config) as url:
            lat = remote_latency(policy, obs, url, requests)
        inproc = measure_latency(policy, obs, max(10, requests // 3))
        with served_instant(policy.metadata) as url:
            instant = remote_latency(policy, obs, url, requests * 3, bare=False)
    torch.set_num_threads(threads)
    floor = copy_floor_us(nbytes)
    raw = {"observation_bytes": nbytes, "copy_floor_us": floor, **lat, "in_process": inproc,
           "instant_policy": instant}
    ins = instant["client_overhead"]
    p, c = lat["paired_overhead"], lat["client_overhead"]
    ip = inproc["paired_overhead"]
    floor_text = f"floor: one copy of {nbytes / 1e3:.0f} KB = {floor:.0f} us"
    figs = [
        Figure("server", "round trip - server infer, p50", p["p50_ms"], "ms", OPENPI_ANCHOR,
               "<= 1.0 ms", at_most(p["p50_ms"], 1.0), f"{nbytes / 1e3:.0f} KB observation, "
               f"n={p['n']}"),
        Figure("server", "round trip - server infer, p99", p["p99_ms"], "ms", floor_text,
               "<= 2.0 ms", at_most(p["p99_ms"], 2.0)),
        Figure("server", "client call - server infer, p50", c["p50_ms"], "ms", OPENPI_ANCHOR,
               note="includes client encode + decode"),
        Figure("server", "client call - server infer, p99", c["p99_ms"], "ms"),
        Figure("server", "server decode + checks, p50", lat["server_decode_check"]["p50_ms"],
               "ms", floor_text),
        Figure("server", "serving path alone (instant policy): client call, p50", ins["p50_ms"],
               "ms", OPENPI_ANCHOR, "<= 1.0 ms", at_most(ins["p50_ms"], 1.0),
               "server process with a policy that answers at once: codec, checks, websocket, "
               f"hand-off; n={ins['n']}"),
        Figure("server", "serving path alone (instant policy): client call, p99", ins["p99_ms"],
               "ms", "", "<= 2.0 ms", at_most(ins["p99_ms"], 2.0)),
        Figure("server", "in-process ServerThread: round trip - infer, p50", ip["p50_ms"], "ms",
               note=f"client and server share the GIL; p99 {ip['p99_ms']:.2f} ms"),
        Figure("server", "client encode, p50 (in-process run)",
               inproc["client_encode"]["p50_ms"], "ms"),
        Figure("server", "bare inference, p50", lat["bare"]["p50_ms"], "ms",
               note=f"{variant}, {image_size}x{image_size} x{len(obs['images'])} cams"),
    ]
    return raw, figs
