"""``hermite-vla serve --checkpoint DIR [--host 127.0.0.1] [--port 8000]``: serve a checkpoint
over the openpi-compatible websocket protocol (no ROS needed on the GPU box).

Settings come from the ``server`` section of ``--config`` (defaults without it); flags
override them. Authentication is on when the environment variable named by
``server.api_key_env`` (default ``HERMITE_VLA_API_KEY``) holds a key; the robot's key, in
the variable named by ``server.reserved_key_env`` (default ``HERMITE_VLA_ROBOT_KEY``), gets a
slot no other client can take or evict. ``--tls-cert`` and ``--tls-key`` serve ``wss://``.
Prompts are at most ``--max-prompt-chars`` characters; their embeddings are cached in memory
(``--prompt-cache-entries``, ``--prompt-cache-bytes``) and written to disk only for the
checkpoint's own instructions and the ``--persist-prompt`` ones (embedded before the port is
bound). Unseen prompts are embedded in a child process at a lower CPU priority, so inference
for known prompts never waits for the text encoder. See ``docs/serving.md``. Everything (configuration, TLS files, checkpoint, device,
the policy's specs) is checked before the port is bound; a user error prints one line
``error: ...`` naming the problem and exits 2 (1 when the port cannot be bound). Off
loopback, a warning says when the API key or the observations would travel in clear.
Prints one line ``serving <checkpoint> on ws[s]://HOST:PORT ...`` once it accepts
connections (``--port 0`` prints the port picked). SIGINT / SIGTERM close every connection
and exit 0.

``--ray`` serves a fleet instead: the same websocket front (this process, same protocol,
auth, limits and schema checks) hands each checked observation to a Ray Serve deployment of
``--replicas N`` replicas (or ``--autoscale MIN:MAX``), each holding the checkpoint on
``--num-gpus-per-replica G`` GPUs (0: CPU) and batching its concurrent requests with Ray
Serve (``--max-batch``, ``--max-wait-ms``); a dead replica is replaced by Serve and its
in-flight requests re-sent (:mod:`policy_server.server.ray_fleet`). ``--ray-address``
(default ``$RAY_ADDRESS``) joins an existing cluster (``ray start --head``); without one a
local instance is started and stopped with the server.
"""
from __future__ import annotations

import argparse
import asyncio
import dataclasses
import ipaddress
import logging
import signal
import sys

_EPILOG = """time bounds (server section of --config; --idle-timeout overrides the first):
  idle_timeout_s       a client that completes no inference for this long (after connecting
                       or after its last reply; not while its inference runs) is closed with
                       code 1000 "idle ..." and its max_clients slot freed (default {idle_timeout_s:g} s)
  handshake_timeout_s  TCP accept to open websocket, TLS included (default {handshake_timeout_s:g} s)
  send_timeout_s       a reply not taken by the client within this long drops the
                       connection (default {send_timeout_s:g} s)
  evict_idle_after_s   a client with no inference for this long gives its slot to a new
                       client when all are taken (close 1000 "evicted ..."; control frames
                       are not activity; default {evict_idle_after_s:g} s)
slots and prompts: the key in ${reserved_key_env} (server.reserved_key_env) is the robot's:
it gets a reserved slot that no other key holder can take or evict. A prompt longer than
max_prompt_chars ({max_prompt_chars}) is refused and the connection stays open; at most
prompt_cache_entries ({prompt_cache_entries}) client prompts / prompt_cache_bytes
({prompt_cache_bytes}) are cached, in memory only.
TLS: --tls-cert/--tls-key (server.tls_cert_file/tls_key_file, PEM) serve wss://; clients
verify the certificate against client.ca_file (policy.server_ca_file on the robot).
Off loopback without TLS the API key and observations travel in clear (a warning says so)."""


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback IP addresses (127.0.0.0/8, ::1)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip()).is_loopback
    except ValueError:
        return False  # a host name other than localhost may resolve to anything


def plaintext_warnings(host: str, tls: bool, auth: bool, api_key_env: str) -> list[str]:
    """Warnings for serving on ``host`` (a string check only; nothing is bound): without TLS
    off loopback, and without authentication off loopback."""
    if is_loopback(host):
        return []
    out = []
    if not tls:
        out.append(f"warning: serving on {host} without TLS: the API key and the observations "
                   f"travel in clear; pass --tls-cert FILE --tls-key FILE to serve wss://")
    if not auth:
        out.append(f"warning: serving on {host} without authentication; set {api_key_env} "
                   f"to require an API key")
    return out


def configure(parser: argparse.ArgumentParser) -> None:
    from policy_server.server.config import ServerConfig

    parser.epilog = _EPILOG.format(**dataclasses.asdict(ServerConfig()))
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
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
    parser.add_argument("--idle-timeout", type=float, default=None, metavar="S",
                        help="close a client idle for S seconds, freeing its slot "
                             "(server.idle_timeout_s)")
    parser.add_argument("--evict-idle-after", type=float, default=None, metavar="S",
                        help="a client idle for more than S seconds gives its slot to a new "
                             "client when all are taken (server.evict_idle_after_s)")
    parser.add_argument("--reserved-key-env", default=None, metavar="NAME",
                        help="environment variable holding the robot's key: a slot nobody "
                             "else can take or evict (server.reserved_key_env)")
    parser.add_argument("--max-prompt-chars", type=int, default=None, metavar="N",
                        help="longest accepted prompt, characters (server.max_prompt_chars)")
    parser.add_argument("--prompt-cache-entries", type=int, default=None, metavar="N",
                        help="client prompt embeddings kept in memory "
                             "(server.prompt_cache_entries)")
    parser.add_argument("--prompt-cache-bytes", type=int, default=None, metavar="B",
                        help="bytes those may hold (server.prompt_cache_bytes)")
    parser.add_argument("--persist-prompt", action="append", default=None, metavar="TEXT",
                        help="embed TEXT at start-up and keep it on disk; repeatable, added "
                             "to server.persist_prompts")
    parser.add_argument("--tls-cert", default=None, metavar="FILE",
                        help="PEM certificate chain: serve wss:// (server.tls_cert_file)")
    parser.add_argument("--tls-key", default=None, metavar="FILE",
                        help="PEM private key of --tls-cert (server.tls_key_file)")
    parser.add_argument("--seed", type=int, default=0, help="sampler noise seed")
    fleet = parser.add_argument_group("fleet on Ray Serve (--ray)")
    fleet.add_argument("--ray", action="store_true",
                       help="serve through a Ray Serve deployment of replicas")
    size = fleet.add_mutually_exclusive_group()
    size.add_argument("--replicas", type=int, default=None, help="fixed replicas (default 1)")
    size.add_argument("--autoscale", default=None, metavar="MIN:MAX",
                      help="autoscale between MIN and MAX replicas on ongoing requests")
    fleet.add_argument("--num-gpus-per-replica", type=float, default=0.0, metavar="G",
                       help="GPUs reserved per replica (> 0: replicas run on cuda)")
    fleet.add_argument("--num-cpus-per-replica", type=float, default=1.0, metavar="C",
                       help="CPUs reserved per replica (Ray scheduling; default 1)")
    fleet.add_argument("--ray-address", default=None,
                       help="existing Ray cluster (default $RAY_ADDRESS; else a local one)")
    parser.add_argument("--log-level", default="INFO",
                        choices=["DEBUG", "INFO", "WARNING", "ERROR"])


def _server_config(args: argparse.Namespace):
    from hermite_vla_ros.config import StackConfig, load_config

    base = load_config(args.config).server if args.config else StackConfig().server
    overrides = {"host": args.host, "port": args.port, "max_batch": args.max_batch,
                 "max_wait_ms": args.max_wait_ms, "max_frame_bytes": args.max_frame_bytes,
                 "api_key_env": args.api_key_env, "idle_timeout_s": args.idle_timeout,
                 "tls_cert_file": args.tls_cert, "tls_key_file": args.tls_key,
                 "evict_idle_after_s": args.evict_idle_after,
                 "reserved_key_env": args.reserved_key_env,
                 "max_prompt_chars": args.max_prompt_chars,
                 "prompt_cache_entries": args.prompt_cache_entries,
                 "prompt_cache_bytes": args.prompt_cache_bytes,
                 "persist_prompts": (tuple(base.persist_prompts) + tuple(args.persist_prompt)
                                     if args.persist_prompt else None)}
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


def _fail(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: "
                        "%(message)s")
    from hermite_vla_ros.config import ConfigError
    from policy_server.server.tls import server_context

    from policy_server.server.auth import resolve_api_key

    try:
        cfg = _server_config(args)
        if cfg.tls:  # cheap, so checked before the checkpoint (seconds to load)
            server_context(cfg.tls_cert_file, cfg.tls_key_file)
    except (ConfigError, ValueError) as exc:  # TLSFileError is a ValueError
        return _fail(str(exc))
    reserved = resolve_api_key(cfg.reserved_key_env)
    if reserved is not None and reserved == resolve_api_key(cfg.api_key_env):
        return _fail(f"the robot's key ${cfg.reserved_key_env} equals the API key "
                     f"${cfg.api_key_env}; give the robot a key of its own (or unset "
                     f"{cfg.reserved_key_env} for no reserved slot)")
    from policy_server.checkpoint import CheckpointError
    from policy_server.local_policy import LocalPolicy

    if args.ray:
        return _run_fleet(args, cfg)
    if args.replicas is not None or args.autoscale is not None or args.num_gpus_per_replica:
        return _fail("--replicas, --autoscale and --num-gpus-per-replica need --ray")
    from policy_server.models import text, text_cache
    from policy_server.server.prompts import apply_prompt_settings

    text_cache.persist_prompts(cfg.persist_prompts)  # before reading the files: kept
    text_cache.use_checkpoint(args.checkpoint)  # cached prompt embeddings: no text encoder
    text.encode_in_subprocess()  # unseen prompts: a child at lower priority, its own GIL
    try:
        try:
            policy = LocalPolicy.from_checkpoint(args.checkpoint, device=args.device,
                                                 seed=args.seed)
            apply_prompt_settings(policy, cfg)  # cache bounds; embeds the persist_prompts
        except (CheckpointError, ValueError, FileNotFoundError) as exc:
            return _fail(f"cannot load checkpoint {args.checkpoint!r}: {exc}")
        except RuntimeError as exc:  # the text encoder's packages are missing
            return _fail(f"cannot embed server.persist_prompts: {exc}")
        return _serve_policy(args, cfg, policy)
    finally:
        text.encode_in_subprocess(False)  # stops the child, if one was started


def _serve_policy(args: argparse.Namespace, cfg, policy, fleet: str = "") -> int:
    """Serve ``policy`` (a LocalPolicy or a FleetPolicy) until SIGINT / SIGTERM."""
    from policy_server.server.auth import resolve_api_key
    from policy_server.server.errors import SchemaError
    from policy_server.server.server import PolicyServer
    from policy_server.server.tls import TLSFileError

    api_key = resolve_api_key(cfg.api_key_env)
    reserved_key = resolve_api_key(cfg.reserved_key_env)
    try:
        server = PolicyServer(policy, cfg, api_key, reserved_key)
    except (SchemaError, TLSFileError, ValueError) as exc:
        return _fail(f"cannot serve checkpoint {args.checkpoint!r}: {exc}")
    for line in plaintext_warnings(cfg.host, cfg.tls, api_key is not None, cfg.api_key_env):
        print(line, file=sys.stderr)
    meta = policy.metadata
    banner = (f"serving {args.checkpoint} ({meta.get('variant')}, T={meta['action_spec']['T']}, "
              f"D={meta['action_spec']['D']}) on {server.scheme}://{cfg.host}:{{port}} "
              f"(auth {'on' if api_key else 'off'}, "
              f"{'front batching off' if fleet else f'max_batch {cfg.max_batch}'}, "
              f"idle timeout {cfg.idle_timeout_s:g} s, "
              f"{'a reserved robot slot' if reserved_key else 'no reserved slot'}){fleet}")
    try:
        asyncio.run(_serve(server, banner))
    except OSError as exc:
        print(f"error: cannot listen on {cfg.host}:{cfg.port}: {exc}", file=sys.stderr)
        return 1
    return 0


def _run_fleet(args: argparse.Namespace, cfg) -> int:
    """``serve --ray``: deploy the replicas on Ray Serve, then serve them through the front."""
    import os
    from pathlib import Path

    from policy_server.server.ray_fleet import (FleetOptions, FleetPolicy, deploy_fleet,
                                                front_config, parse_autoscale, shutdown_fleet,
                                                start_ray)

    try:
        autoscale = parse_autoscale(args.autoscale) if args.autoscale else None
        opts = FleetOptions(replicas=args.replicas or 1, autoscale=autoscale,
                            num_gpus_per_replica=args.num_gpus_per_replica,
                            num_cpus_per_replica=args.num_cpus_per_replica,
                            max_batch=args.max_batch or 8,
                            max_wait_ms=cfg.max_wait_ms if args.max_wait_ms is None
                            else args.max_wait_ms, device=args.device, seed=args.seed)
    except ValueError as exc:
        return _fail(str(exc))
    from policy_server.checkpoint import CheckpointError, load_checkpoint

    try:  # here first, for the single-process server's error instead of a replica's
        load_checkpoint(args.checkpoint)
    except (CheckpointError, ValueError, FileNotFoundError) as exc:
        return _fail(f"cannot load checkpoint {args.checkpoint!r}: {exc}")
    try:
        import ray  # noqa: F401
    except ImportError:
        return _fail("--ray needs Ray Serve: pip install 'ray[serve]'")
    started_here = not (args.ray_address or os.environ.get("RAY_ADDRESS"))
    start_ray(args.ray_address)
    try:
        try:
            handle = deploy_fleet(str(Path(args.checkpoint).resolve()), opts)
            policy = FleetPolicy(handle, opts)
        except Exception as exc:  # a replica that cannot load the checkpoint, no resources
            return _fail(f"cannot deploy checkpoint {args.checkpoint!r} on Ray Serve: "
                         f"{type(exc).__name__}: {str(exc).splitlines()[0][:300]}")
        sizing = (f"autoscale {autoscale[0]}:{autoscale[1]}" if autoscale
                  else f"{opts.replicas} replicas")
        return _serve_policy(args, front_config(cfg, opts), policy,
                             fleet=f" on Ray Serve ({sizing}, replica max_batch "
                                   f"{opts.max_batch}, {opts.num_gpus_per_replica:g} GPU each)")
    finally:
        shutdown_fleet()
        if started_here:
            import ray

            ray.shutdown()
