"""Policy-server round-trip overhead for the 2-camera 224x224 observation (~300 KB), loopback,
and ours against openpi's server shape, measured side by side in the same run.

The anchor (:func:`vs_openpi`): a reference server written to the shape of openpi's
``WebsocketPolicyServer`` (:mod:`.openpi_ref_server`, in a virtual environment of its own,
:mod:`.openpi_reference`) and ``hermite-vla serve``'s server, both with a policy that answers
at once, driven by the official ``openpi-client`` in interleaved requests; per request the
client's wall time minus the server's reported ``infer_ms``; the figure is the median over
rounds of ours / reference at p50 and at p99, for the 301 KB observation and the bundled
checkpoint's. Targets: <= 0.8x at p50, <= 1.0x at p99. Skipped, with the reason, when the
reference environment cannot be made.

The server also runs as its own process with a real checkpoint (``hermite-vla serve``, as
deployed: a client and a server in one process share the GIL, and a thread waiting for it
can wait a whole switch interval, 5 ms); this process is the client, and also times bare
inference of the same checkpoint, alternating with the round trips. The overhead figures are
per request (the client's time minus the server's inference time of the same request), so
they do not depend on how fast the model is. The in-process figure (``ServerThread``, what
:func:`hermite_vla_ros.bench.server_timing.measure_latency` measures) is reported beside it.
The floor: one copy of the observation's bytes (measured here). Target: <= 1.0 ms p50 /
2 ms p99.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from typing import Any

import numpy as np

from hermite_vla_ros.bench.common import Figure, at_most, listening

OLD_OPENPI_NOTE = "openpi ~1.2 ms p50 (a constant the report once used as its anchor)"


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
    with listening(argv, r"^serving.*on (wss?://[0-9.]+:[0-9]+)", "hermite-vla serve",
                   timeout_s, env) as url:
        yield url


_INSTANT_SERVER = """
import asyncio, json, sys, numpy as np
from policy_server.server.config import ServerConfig
from policy_server.server.server import PolicyServer
meta = json.loads(sys.argv[1])
T, D = meta["action_spec"]["T"], meta["action_spec"]["D"]
class Instant:  # the serving path alone: no model work, the same checks and codec
    metadata = meta
    def infer(self, obs):
        return {"actions": np.zeros((T, D), np.float32), "policy_timing": {"infer_ms": 0.0}}
    def reset(self):
        pass
async def main():  # as hermite-vla serve: the event loop in the main thread
    server = PolicyServer(Instant(), ServerConfig(port=0))
    await server.start()
    print("serving instant on", f"ws://127.0.0.1:{server.port}", flush=True)
    await asyncio.Future()
asyncio.run(main())
"""


@contextmanager
def served_instant(metadata: dict, timeout_s: float = 60.0, pythonpath: str | None = None):
    """A server process whose policy answers at once (zeros of the checkpoint's layout,
    its ``observation_spec`` checked as usual), run as ``hermite-vla serve`` runs it: the
    serving path without the model's CPU load; yields its URL. ``pythonpath``: serve that
    source tree instead of this one (a before/after comparison)."""
    meta = {k: metadata[k] for k in ("variant", "action_spec", "observation_spec")}
    env = dict(os.environ, **({"PYTHONPATH": pythonpath} if pythonpath else {}))
    with listening([sys.executable, "-c", _INSTANT_SERVER, json.dumps(meta)],
                   r"on (ws://[0-9.]+:[0-9]+)", "the instant policy server", timeout_s,
                   env) as url:
        yield url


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


def vs_openpi(cases: dict[str, tuple[dict, dict]], requests: int = 1000, rounds: int = 3,
              baselines: dict[str, str] | None = None) -> dict[str, Any]:
    """Ours against the openpi-shaped reference, side by side (:mod:`.openpi_reference`):
    for each case ``name -> (metadata, observation)`` a reference server and our instant
    server of that layout, the official client sending ``requests`` interleaved requests to
    each, per round. ``baselines``: extra servers of ours from other source trees (name ->
    tree), measured in the same interleaving (before / after a change).

    Returns ``{case: {server: ratios}}`` (:func:`.openpi_reference.ratios`).

    Raises:
        ReferenceUnavailable: the reference environment cannot be made.
    """
    from contextlib import ExitStack

    from hermite_vla_ros.bench.openpi_reference import (REFERENCE, ratios, reference_python,
                                                        served_reference, side_by_side)

    py = reference_python()
    out: dict[str, Any] = {}
    for name, (meta, obs) in cases.items():
        with ExitStack() as stack:
            urls = {REFERENCE: stack.enter_context(served_reference(py, meta["action_spec"])),
                    "ours": stack.enter_context(served_instant(meta))}
            for label, tree in (baselines or {}).items():
                urls[label] = stack.enter_context(served_instant(meta, pythonpath=tree))
            got = side_by_side(py, urls, {name: obs}, requests, rounds)[name]
        out[name] = {label: ratios(got, label) for label in urls if label != REFERENCE}
    return out


def _bundled_case(config: str) -> tuple[dict, dict] | str:
    """(metadata, observation) of ``config``'s checkpoint, or why there is none."""
    from hermite_vla_ros.config import load_config
    from hermite_vla_ros.policy.backend import resolve_checkpoint
    from policy_server.local_policy import LocalPolicy

    ckpt = load_config(config).policy.checkpoint
    if not ckpt:
        return f"config {config!r} names no policy.checkpoint"
    path = resolve_checkpoint(ckpt)
    if not path.is_dir():
        return f"checkpoint {ckpt!r} not found"
    policy = LocalPolicy.from_checkpoint(path, device="cpu", warmup=False)
    return policy.metadata, policy.dummy_observation()


def _vs_openpi_figures(side: dict[str, Any] | str, labels: dict[str, str]) -> list[Figure]:
    """The side-by-side figures (or, with ``side`` a reason, the same figures skipped)."""
    figs = []
    for case, what in labels.items():
        r = side.get(case, {}).get("ours") if isinstance(side, dict) else None
        why = side if isinstance(side, str) else side.get(f"{case}_skipped", "not measured")
        for q, bound in (("p50", 0.8), ("p99", 1.0)):
            name = f"ours / openpi reference, {what}, {q}"
            if r is None:
                figs.append(Figure("server", name, float("nan"), "x", "openpi reference: "
                                   "not measured", f"<= {bound:.1f}x", None, f"skipped: {why}"))
                continue
            n = sum(row["answered"] for row in r["rounds"]) // len(r["rounds"])
            per_round = ", ".join(f"{row[q + '_ratio']:.2f}" for row in r["rounds"])
            figs.append(Figure(
                "server", name, r[f"{q}_ratio"], "x",
                f"openpi reference, same run: {r[f'ref_{q}_ms']:.2f} ms (ours "
                f"{r[f'ours_{q}_ms']:.2f} ms)", f"<= {bound:.1f}x", at_most(r[f"{q}_ratio"], bound),
                f"client wall - server infer_ms, official openpi-client; median of "
                f"{len(r['rounds'])} rounds x {n} interleaved requests each; "
                f"rounds {per_round}"))
    return figs


def measure(config: str = "franka_sim", requests: int = 60, image_size: int = 224,
            variant: str = "reg", side_requests: int = 1000,
            side_rounds: int = 3) -> tuple[dict[str, Any], list[Figure]]:
    """Round-trip overhead on loopback, and ours against the openpi-shaped reference
    (:func:`vs_openpi`, ``side_requests`` per server and round); returns (raw numbers,
    figures)."""
    from hermite_vla_ros.bench.openpi_reference import ReferenceUnavailable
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
        cases: dict[str, tuple[dict, dict]] = {"cameras": (policy.metadata, obs)}
        bundled = _bundled_case(config)
        if isinstance(bundled, tuple):
            cases["bundled"] = bundled
        side: dict[str, Any] | str
        try:
            side = vs_openpi(cases, side_requests, side_rounds)
            if isinstance(bundled, str):
                side["bundled_skipped"] = bundled
        except ReferenceUnavailable as exc:
            side = str(exc)
        except (RuntimeError, TimeoutError, subprocess.TimeoutExpired) as exc:
            side = f"the side-by-side run failed: {type(exc).__name__}: {exc}"[:300]
        with served(ckpt, config) as url:
            lat = remote_latency(policy, obs, url, requests)
        inproc = measure_latency(policy, obs, max(10, requests // 3))
        with served_instant(policy.metadata) as url:
            instant = remote_latency(policy, obs, url, requests * 3, bare=False)
    torch.set_num_threads(threads)
    floor = copy_floor_us(nbytes)
    raw = {"observation_bytes": nbytes, "copy_floor_us": floor, **lat, "in_process": inproc,
           "instant_policy": instant, "vs_openpi": side}
    ref = side.get("cameras", {}).get("ours") if isinstance(side, dict) else None
    anchor = (f"openpi reference, same run: {ref['ref_p50_ms']:.2f} ms p50 (its client)"
              if ref else "openpi reference: not measured")
    old_note = "earlier constant, never measured here: " + OLD_OPENPI_NOTE
    ins = instant["client_overhead"]
    p, c = lat["paired_overhead"], lat["client_overhead"]
    ip = inproc["paired_overhead"]
    floor_text = f"floor: one copy of {nbytes / 1e3:.0f} KB = {floor:.0f} us"
    figs = _vs_openpi_figures(side, {"cameras": f"{nbytes / 1e3:.0f} KB cameras + state",
                                     "bundled": "bundled observation"})
    figs += [
        Figure("server", "round trip - server infer, p50", p["p50_ms"], "ms", anchor,
               "<= 1.0 ms", at_most(p["p50_ms"], 1.0), f"{nbytes / 1e3:.0f} KB observation, "
               f"n={p['n']}; our client"),
        Figure("server", "round trip - server infer, p99", p["p99_ms"], "ms", floor_text,
               "<= 2.0 ms", at_most(p["p99_ms"], 2.0)),
        Figure("server", "client call - server infer, p50", c["p50_ms"], "ms", anchor,
               note=f"includes client encode + decode; {old_note}"),
        Figure("server", "client call - server infer, p99", c["p99_ms"], "ms"),
        Figure("server", "server decode + checks, p50", lat["server_decode_check"]["p50_ms"],
               "ms", floor_text),
        Figure("server", "serving path alone (instant policy): client call, p50", ins["p50_ms"],
               "ms", anchor, "<= 1.0 ms", at_most(ins["p50_ms"], 1.0),
               "server process with a policy that answers at once: codec, checks, websocket, "
               f"hand-off; our client; n={ins['n']}"),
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
