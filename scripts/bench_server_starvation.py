"""Can a hostile client starve the robot? Three measurements against a real policy server.

1. Prompt flood: a robot client at 10 Hz (the checkpoint's own instruction, holding the
   server's reserved key, so its requests have their own inference worker) runs throughout
   while a client sends ever-new long prompts (``--flood-chars`` characters, each one unseen,
   so each is embedded by the text encoder) interleaved with huge ones (``--huge-chars``,
   refused by ``max_prompt_chars``). The flood is switched off and on in alternating windows
   of ``--window-s`` seconds (``--windows`` pairs, after the encoder has loaded), so the
   robot's solo and beside-flood round trips are sampled under the same machine load.
   Reports the robot's p50 / p99 (ms) in both, its errors, and the prompt cache's size
   afterwards against its bounds.
2. Idle clients: ``max_clients`` clients connect and stay idle past ``evict_idle_after_s``;
   reports how long a newcomer then waits for its first reply (s), over ``--idle-trials``.

Usage (from the repository root)::

    python scripts/bench_server_starvation.py [--checkpoint models/franka_sim_state_ch]
        [--windows 6] [--window-s 10] [--flood-prompts 1000] [--device cpu]
        [--encode-in-process] [--json out.json]

Prints one JSON object. Timings depend on the machine and its load; compare the solo and
flood numbers of one run, on one machine.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from policy_server.local_policy import LocalPolicy  # noqa: E402
from policy_server.models import text, text_cache  # noqa: E402
from policy_server.server.client import WebsocketClientPolicy  # noqa: E402
from policy_server.server.codec import packb  # noqa: E402
from policy_server.server.config import ClientConfig, ServerConfig  # noqa: E402
from policy_server.server.server import ServerThread  # noqa: E402


def _merge(runs: list[dict]) -> dict:
    """One summary of several :func:`_robot` runs."""
    rtts = np.concatenate([r.pop("rtts") for r in runs])
    return {"n": int(len(rtts)), "errors": sum(r["errors"] for r in runs),
            "first_errors": sum((r["first_errors"] for r in runs), [])[:3],
            "p50_ms": float(np.percentile(rtts, 50)), "p99_ms": float(np.percentile(rtts, 99)),
            "max_ms": float(rtts.max()),
            "window_p99_ms": [round(r["p99_ms"], 1) for r in runs]}


ROBOT_KEY_ENV = "BENCH_STARVATION_ROBOT_KEY"
"""The robot client's key (the server's reserved key), set by :func:`main`."""


def _robot(url: str, obs: dict, seconds: float, stop=None) -> dict:
    """10 Hz requests for ``seconds`` (or until ``stop``), holding the robot's reserved key;
    round trips in ms and errors."""
    client = WebsocketClientPolicy(ClientConfig(url=url, api_key_env=ROBOT_KEY_ENV,
                                                request_timeout_s=10))
    rtts, errors = [], []
    t_next = time.monotonic()
    t_end = t_next + seconds
    while time.monotonic() < t_end and not (stop is not None and stop.is_set()):
        t0 = time.perf_counter()
        try:
            client.infer(obs)
            rtts.append((time.perf_counter() - t0) * 1e3)
        except Exception as exc:  # counted and reported, the benchmark goes on
            errors.append(f"{type(exc).__name__}: {exc}"[:200])
        t_next += 0.1
        time.sleep(max(t_next - time.monotonic(), 0.0))
    client.close()
    arr = np.asarray(rtts)
    return {"n": len(rtts), "errors": len(errors), "first_errors": errors[:3],
            "p50_ms": float(np.percentile(arr, 50)) if len(arr) else None,
            "p99_ms": float(np.percentile(arr, 99)) if len(arr) else None,
            "max_ms": float(arr.max()) if len(arr) else None, "rtts": arr}


def _flood(url: str, obs: dict, n_prompts: int, chars: int, huge: int, stop, started,
           on, out) -> None:
    """Ever-new prompts of ``chars`` characters (each embedded), and every fifth request a
    ``huge``-character one (refused, the connection stays open), on one connection. Runs in
    a process of its own (its packing of huge frames must not share the server's GIL);
    ``started`` is set after the first embedded prompt (the encoder is loaded)."""
    import websockets.sync.client

    ws = websockets.sync.client.connect(url, compression=None, max_size=None, legacy=True)
    ws.recv(timeout=10)  # metadata
    accepted = refused = 0
    i = 0
    rng = np.random.default_rng(0)
    while accepted < n_prompts and not stop.is_set():
        if started.is_set() and not on.wait(0.2):
            continue
        i += 1
        if i % 5 == 0:
            prompt = f"{i} " + "h" * huge
        else:
            words = rng.integers(0, 26, size=chars // 4)
            prompt = (f"{i} " + " ".join("abcdefghijklmnopqrstuvwxyz"[w] * 3
                                         for w in words))[:chars]
        ws.send(packb(dict(obs, prompt=prompt)))
        reply = ws.recv(timeout=120)
        if isinstance(reply, str):
            refused += 1
            out["refusal"] = reply[:160]
        else:
            accepted += 1
            started.set()
    ws.close()
    out.update(accepted=accepted, refused=refused)


def prompt_flood(policy: LocalPolicy, args: argparse.Namespace) -> dict:
    obs = policy.dummy_observation()  # "warm up": the checkpoint's own instruction
    with ServerThread(policy, ServerConfig(port=0),
                      reserved_key=os.environ[ROBOT_KEY_ENV]) as srv:
        ctx = multiprocessing.get_context("spawn")
        stop, started, on = ctx.Event(), ctx.Event(), ctx.Event()
        flood_out = ctx.Manager().dict()
        t0 = time.monotonic()
        flood = ctx.Process(target=_flood, args=(srv.url, obs, args.flood_prompts,
                                                 args.flood_chars, args.huge_chars, stop,
                                                 started, on, flood_out))
        flood.start()
        started.wait(300)  # the first unseen prompt loaded the text encoder
        load_s = time.monotonic() - t0
        solo, beside = [], []
        for _ in range(args.windows):
            on.clear()
            time.sleep(0.5)  # the flood's request in flight finishes
            solo.append(_robot(srv.url, obs, args.window_s))
            on.set()
            beside.append(_robot(srv.url, obs, args.window_s))
        stop.set()
        on.set()
        flood.join(60)
        flood_s = time.monotonic() - t0
        flood_out = dict(flood_out, encoder_load_s=load_s)
        solo, beside = _merge(solo), _merge(beside)
        stats = text_cache.cache_stats()
        return {"robot_solo": solo, "robot_beside_flood": beside,
                "p99_increase_ms": (beside["p99_ms"] - solo["p99_ms"])
                if beside["p99_ms"] is not None and solo["p99_ms"] is not None else None,
                "flood": dict(flood_out, seconds=flood_s,
                              embedded_on_worker=srv.server.prompt_worker.prepared),
                "cache": {"entries": stats.entries, "bytes": stats.bytes, "kept": stats.kept,
                          "evicted": stats.evicted,
                          "max_entries": text_cache.DEFAULT_MAX_ENTRIES,
                          "max_bytes": text_cache.DEFAULT_MAX_BYTES}}


def _idle_trials(policy: LocalPolicy, trials: int, evict_s: float) -> dict:
    import websockets.sync.client

    obs = policy.dummy_observation()
    cfg = ServerConfig(port=0, max_clients=8, evict_idle_after_s=evict_s)
    waits = []
    with ServerThread(policy, cfg) as srv:
        for _ in range(trials):
            idle = [websockets.sync.client.connect(srv.url, compression=None, max_size=None,
                                                   legacy=True) for _ in range(8)]
            for ws in idle:
                ws.recv(timeout=10)
            time.sleep(evict_s + 0.5)
            t0 = time.monotonic()
            ninth = WebsocketClientPolicy(ClientConfig(url=srv.url, api_key_env=""))
            ninth.infer(obs)
            waits.append(time.monotonic() - t0)
            ninth.close()
            for ws in idle:
                ws.close()
            deadline = time.monotonic() + 10
            while srv.server.sessions and time.monotonic() < deadline:
                time.sleep(0.05)
        evictions = srv.server.evictions
    return {"trials": trials, "evict_idle_after_s": evict_s, "max_wait_s": max(waits),
            "median_wait_s": float(np.median(waits)), "evictions": evictions}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default=str(ROOT / "models" / "franka_sim_state_ch"))
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--windows", type=int, default=6, help="pairs of flood off / on windows")
    parser.add_argument("--window-s", type=float, default=10.0, help="length of one window, s")
    parser.add_argument("--flood-prompts", type=int, default=1000,
                        help="most distinct long prompts the flood sends")
    parser.add_argument("--flood-chars", type=int, default=2048)
    parser.add_argument("--huge-chars", type=int, default=5_000_000)
    parser.add_argument("--idle-trials", type=int, default=3)
    parser.add_argument("--idle-evict-s", type=float, default=10.0,
                        help="evict_idle_after_s of the idle-clients part (default: the "
                             "server default)")
    parser.add_argument("--encode-in-process", action="store_true",
                        help="embed prompts on a thread of the server's process (for "
                             "comparison) instead of a child process")
    parser.add_argument("--json", default=None, help="also write the result here")
    args = parser.parse_args()
    os.environ.setdefault("HERMITE_PROMPT_CACHE", str(Path("/tmp") / "bench_prompt_cache"))
    os.environ[ROBOT_KEY_ENV] = "bench-robot-key"  # the robot holds the reserved slot
    if not args.encode_in_process:
        text.encode_in_subprocess()  # as `hermite-vla serve` does
    text_cache.use_checkpoint(args.checkpoint)
    policy = LocalPolicy.from_checkpoint(args.checkpoint, device=args.device)
    result = {"checkpoint": args.checkpoint, "device": args.device,
              "encoder": "in-process thread" if args.encode_in_process else "child process",
              "cpus": os.cpu_count(), "load_avg_start": os.getloadavg()}
    result["prompt_flood"] = prompt_flood(policy, args)
    result["idle_clients"] = _idle_trials(policy, args.idle_trials, args.idle_evict_s)
    result["load_avg_end"] = os.getloadavg()
    report = json.dumps(result, indent=2)
    print(report)
    if args.json:
        Path(args.json).write_text(report + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
