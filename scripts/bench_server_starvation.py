"""Can a hostile client starve the robot? Three measurements against a real policy server.

1. Prompt flood: a robot client at 10 Hz (the checkpoint's own instruction) alone, then beside
   a client sending ever-new long prompts (``--flood-chars`` characters, each one unseen, so
   each is embedded by the text encoder) interleaved with huge ones (``--huge-chars``, refused
   by ``max_prompt_chars``) until ``--flood-prompts`` distinct prompts were embedded. Reports
   the robot's round-trip p50 / p99 (ms) solo and beside the flood, its errors, and the
   prompt cache's size afterwards against its bounds.
2. Idle clients: ``max_clients`` clients connect and stay idle past ``evict_idle_after_s``;
   reports how long a newcomer then waits for its first reply (s), over ``--idle-trials``.

Usage (from the repository root)::

    python scripts/bench_server_starvation.py [--checkpoint models/franka_sim_state_ch]
        [--seconds 20] [--flood-prompts 1000] [--device cpu] [--json out.json]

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


def _robot(url: str, obs: dict, seconds: float, stop=None) -> dict:
    """10 Hz requests for ``seconds`` (or until ``stop``); round trips in ms and errors."""
    client = WebsocketClientPolicy(ClientConfig(url=url, api_key_env="", request_timeout_s=10))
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
            "max_ms": float(arr.max()) if len(arr) else None}


def _flood(url: str, obs: dict, n_prompts: int, chars: int, huge: int, stop, started,
           out) -> None:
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
    with ServerThread(policy, ServerConfig(port=0)) as srv:
        solo = _robot(srv.url, obs, args.seconds)
        ctx = multiprocessing.get_context("spawn")
        stop, started, flood_out = ctx.Event(), ctx.Event(), ctx.Manager().dict()
        t0 = time.monotonic()
        flood = ctx.Process(target=_flood, args=(srv.url, obs, args.flood_prompts,
                                                 args.flood_chars, args.huge_chars, stop,
                                                 started, flood_out))
        flood.start()
        started.wait(300)  # the first unseen prompt loaded the text encoder
        load_s = time.monotonic() - t0
        beside = _robot(srv.url, obs, args.max_flood_s, stop=_Until(flood))
        stop.set()
        flood.join(60)
        flood_s = time.monotonic() - t0
        flood_out = dict(flood_out, encoder_load_s=load_s)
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


class _Until:
    """A stop flag that is set once ``thread`` (a thread or process) has finished."""

    def __init__(self, thread) -> None:
        self._thread = thread

    def is_set(self) -> bool:
        return not self._thread.is_alive()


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
    parser.add_argument("--seconds", type=float, default=20.0, help="robot solo phase, s")
    parser.add_argument("--flood-prompts", type=int, default=1000,
                        help="distinct long prompts the flood gets embedded")
    parser.add_argument("--flood-chars", type=int, default=2048)
    parser.add_argument("--huge-chars", type=int, default=5_000_000)
    parser.add_argument("--max-flood-s", type=float, default=600.0)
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
