"""``hermite-vla stack --config config/franka_sim.yaml [--duration S] [--episodes N] [--bag DIR]``

Starts driver, policy, executor and recorder nodes as processes, waits until they are ready,
runs the episodes, stops everything (Ctrl-C ends the running episode first) and prints a
per-episode summary (stages reached, success, seam rho) and, when a bag was recorded, the
seam report of ``hermite-vla analyze``. Exit code 0 only if every node exited 0.

Before any node starts, the arguments, the platform YAML (also through the ROS parameter
parser) and the checkpoint (loaded, chunk layout compared with the config) are checked; a
problem is one line on stderr and exit code 2. A node that fails to start anyway stops the
others; its one-line reason is the last stderr line (exit code 1).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from hermite_vla_ros.config_schema import error_line
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default="config/franka_sim.yaml",
                        help="platform YAML (or a bundled platform name, e.g. franka_sim)")
    parser.add_argument("--duration", type=float, default=None,
                        help="sim-time budget per episode, s (default: run.episode_timeout_s)")
    parser.add_argument("--episodes", type=int, default=None, help="episodes (default: run.episodes)")
    parser.add_argument("--bag", default="", help="bag directory to create "
                        "(default: <recorder.bag_dir>/run_<UTC time>)")
    parser.add_argument("--no-record", action="store_true", help="do not start the recorder")
    parser.add_argument("--checkpoint", default="", help="policy checkpoint (overrides policy.checkpoint)")
    parser.add_argument("--untrained", action="store_true",
                        help="create an untrained checkpoint (random seeded weights) for this run")
    parser.add_argument("--no-stop-on-success", action="store_true",
                        help="run every episode for its full duration")
    parser.add_argument("--domain-id", default=None,
                        help="ROS_DOMAIN_ID for the stack (1..100), or 'auto' to probe for a free "
                             "one (default: $ROS_DOMAIN_ID, else derived from the pid)")
    parser.add_argument("--log-dir", default="", help="node logs (default: next to the bag)")
    parser.add_argument("--json", action="store_true", help="print the result as one JSON object")
    parser.add_argument("--no-report", action="store_true", help="skip the seam report")
    parser.add_argument("--foxglove", nargs="?", type=int, const=8765, default=None, metavar="PORT",
                        help="serve the live topics to Foxglove on ws://<--foxglove-host>:PORT "
                             "(default port 8765; 0 = any free port)")
    parser.add_argument("--foxglove-host", default="127.0.0.1",
                        help="interface of the Foxglove live view (default 127.0.0.1)")


def _fail(message: object, code: int = 2) -> int:
    """Print ``message`` as one ``error:`` line on stderr; returns ``code``."""
    print(f"hermite-vla stack: error: {error_line(message)}", file=sys.stderr, flush=True)
    return code


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.config import load_config, resolve_config_path
    from hermite_vla_ros.stack.episode import format_summary
    from hermite_vla_ros.stack.launcher import StackOptions, preflight, run_stack

    if args.episodes is not None and args.episodes < 1:
        return _fail(f"--episodes must be >= 1, got {args.episodes}")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        return _fail(f"--duration must be a positive number of seconds, got {args.duration}")
    if args.foxglove is not None and not 0 <= args.foxglove <= 65535:
        return _fail(f"--foxglove PORT must be in 0..65535, got {args.foxglove}")
    domain_id = None
    if args.domain_id is not None:
        if args.domain_id == "auto":
            from hermite_vla_ros.stack.domain import find_free_domain

            domain_id = find_free_domain()
            print(f"[stack] using free ROS_DOMAIN_ID={domain_id}")
        elif args.domain_id.isdigit() and 0 <= int(args.domain_id) <= 101:
            domain_id = int(args.domain_id)
        else:
            return _fail(f"--domain-id must be an integer in 0..101 or 'auto', got {args.domain_id!r}")
    try:  # ConfigError, CheckpointError and the layout check are ValueErrors naming the problem
        path = resolve_config_path(args.config)
        cfg = load_config(path)
        checkpoint = args.checkpoint
        if args.untrained or (cfg.policy.backend == "local" and not checkpoint
                              and not cfg.policy.checkpoint):
            from hermite_vla_ros.policy.backend import untrained_checkpoint

            checkpoint = str(untrained_checkpoint(cfg, Path("runs") / "checkpoints"))
            print(f"[stack] NOTE: no trained checkpoint configured; using an UNTRAINED one "
                  f"(random weights, seed {cfg.policy.seed}): {checkpoint}")
        opts = StackOptions(config_path=str(path), episodes=args.episodes, duration_s=args.duration,
                            bag=args.bag, record=not args.no_record, log_dir=args.log_dir,
                            checkpoint=checkpoint,
                            stop_on_success=False if args.no_stop_on_success else None,
                            domain_id=domain_id, foxglove_port=args.foxglove,
                            foxglove_host=args.foxglove_host)
        preflight(cfg, opts)
    except ValueError as exc:
        return _fail(exc)
    result = run_stack(cfg, opts, log=print)
    if args.json:
        print_json(result.as_dict())
    else:
        print("\n" + format_summary(result.episodes))
        print(f"exit codes: {result.exit_codes}")
        if result.bag:
            print(f"bag: {result.bag}")
    if result.bag and not args.no_report and result.episodes and not args.json:
        _seam_report(result.bag)
    if result.error:
        return _fail(result.error, 1)
    return 0 if result.clean_exit else 1


def _seam_report(bag: str) -> None:
    from hermite_vla_ros.analysis.analyze import analyze_bag
    from vla_contracts.bags.source import BagError
    from hermite_vla_ros.cli.analyze import print_text

    print("\nseam report (hermite-vla analyze):")
    try:
        print_text(analyze_bag(bag).metrics)
    except (BagError, ValueError) as exc:
        print(f"seam report unavailable: {exc}")
