"""``hermite-vla serve --checkpoint DIR [--host 127.0.0.1] [--port 8000]``: serve a checkpoint
over the openpi-compatible websocket protocol (no ROS needed on the GPU box).

Settings come from the ``server`` section of ``--config`` (defaults without it); flags
override them. Authentication is on when the environment variable named by
``server.api_key_env`` (default ``HERMITE_VLA_API_KEY``) holds a key. Prints one line
``serving <checkpoint> on ws://HOST:PORT ...`` once it accepts connections (``--port 0``
prints the port picked). SIGINT / SIGTERM close every connection and exit 0.
"""
from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import signal
import sys

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--checkpoint", required=True, help="checkpoint directory")
    parser.add_argument("--config", default=None,
                        help="platform config (path or bundled name) for the server section")
    parser.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=None, help="TCP port (default 8000; 0: any)")
    parser.add_argument("--device", default="cpu", help="torch device: cpu or cuda[:n]")
    parser.add_argument("--max-batch", type=int, default=None,
                        help="micro-batch up to N concurrent requests (1 = off)")
    parser.add_argument("--max-wait-ms", type=float, default=None,
                        help="how long a batch waits for more requests, ms")
    parser.add_argument("--max-frame-bytes", type=int, default=None,
                        help="largest accepted request, bytes")
    parser.add_argument("--api-key-env", default=None,
                        help="environment variable holding the required API key")
    parser.add_argument("--seed", type=int, default=0, help="sampler noise seed")
    parser.add_argument("--log-level", default="INFO",
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"])


def _server_config(args: argparse.Namespace):
    from hermite_vla_ros.config import StackConfig, load_config

    base = load_config(args.config).server if args.config else StackConfig().server
    overrides = {"host": args.host, "port": args.port, "max_batch": args.max_batch,
                 "max_wait_ms": args.max_wait_ms, "max_frame_bytes": args.max_frame_bytes,
                 "api_key_env": args.api_key_env}
    return dataclasses.replace(base, **{k: v for k, v in overrides.items() if v is not None})


async def _serve(server, banner: str) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await server.start()
    print(banner.format(port=server.port), flush=True)
    await stop.wait()
    await server.close()


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: "
                        "%(message)s")
    from hermite_vla_ros.config import ConfigError
    from policy_server.server.auth import resolve_api_key

    try:
        cfg = _server_config(args)
    except (ConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from policy_server.checkpoint import CheckpointError
    from policy_server.local_policy import LocalPolicy
    from policy_server.server.server import PolicyServer

    try:
        policy = LocalPolicy.from_checkpoint(args.checkpoint, device=args.device, seed=args.seed)
    except (CheckpointError, ValueError, FileNotFoundError) as exc:
        print(f"error: cannot load checkpoint {args.checkpoint!r}: {exc}", file=sys.stderr)
        return 2
    api_key = resolve_api_key(cfg.api_key_env)
    if cfg.host not in LOOPBACK and api_key is None:
        print(f"warning: serving on {cfg.host} without authentication; set "
              f"{cfg.api_key_env} to require an API key", file=sys.stderr)
    server = PolicyServer(policy, cfg, api_key)
    meta = policy.metadata
    banner = (f"serving {args.checkpoint} ({meta.get('variant')}, T={meta['action_spec']['T']}, "
              f"D={meta['action_spec']['D']}) on ws://{cfg.host}:{{port}} "
              f"(auth {'on' if api_key else 'off'}, max_batch {cfg.max_batch})")
    try:
        asyncio.run(_serve(server, banner))
    except OSError as exc:
        print(f"error: cannot listen on {cfg.host}:{cfg.port}: {exc}", file=sys.stderr)
        return 1
    return 0
