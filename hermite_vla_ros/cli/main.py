"""``hermite-vla``: the project's command line.

Each subcommand lives in ``hermite_vla_ros/cli/<module>.py`` exposing
``configure(parser: argparse.ArgumentParser) -> None`` and ``run(args) -> int``. Modules are
imported only when their subcommand runs (``--help`` stays fast and does not import torch).
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module under hermite_vla_ros.cli, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "spectrum": ("spectrum", "singular values / identifiability of the Hermite operator H"),
    "train": ("train", "train a flow / reg / ch / dh policy on recorded episodes"),
    "bench-policy": ("bench_policy", "per-variant inference latency benchmark"),
    "serve": ("serve", "serve a checkpoint over the openpi-compatible websocket protocol"),
    "bench-server": ("bench_server", "policy server round-trip latency and throughput benchmark"),
    "bench-executor": ("bench_executor", "per-tick compute time of each seam strategy"),
    "stack": ("stack", "run the full ROS 2 stack (driver, policy, executor, recorder)"),
    "demos": ("demos", "record scripted demonstrations in the MuJoCo stand-in"),
    "record-demos": ("record_demos", "teleoperated demonstrations (SpaceMouse, gamepad, keyboard) -> bag"),
    "export-lerobot": ("export_lerobot", "bags / episode dirs -> LeRobot v3.0 dataset"),
    "analyze": ("analyze", "seam and smoothness metrics of a recorded bag"),
    "eval": ("eval", "closed-loop evaluation of checkpoints on held-out scene seeds (sync | stack)"),
    "experiment": ("experiment", "demos -> train flow/reg/ch/dh -> eval -> docs/results.md"),
    "compare": ("compare", "compare bags side by side (ratios, Mann-Whitney U)"),
    "replay": ("replay", "counterfactual replay of a bag's chunks with another seam strategy"),
    "view": ("view", "log a bag to a Rerun recording"),
    "bench-analysis": ("bench_analysis", "analysis throughput benchmark on a long synthetic bag"),
    "bench": ("bench", "the one performance report (inference, server, ROS stack, executor, "
                       "recorder, analysis, start-up)"),
}


def _available(module: str) -> bool:
    return importlib.util.find_spec(f"hermite_vla_ros.cli.{module}") is not None


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="hermite-vla",
        description="Chunked VLA policies with Hermite trajectory priors on ROS 2 arms.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = next((a for a in (argv or []) if not a.startswith("-")), None)
    for name, (module, help_text) in SUBCOMMANDS.items():
        if not _available(module):
            continue
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if name == wanted:
            importlib.import_module(f"hermite_vla_ros.cli.{module}").configure(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        parser.print_help()
        return 2
    from hermite_vla_ros.cli.json_output import json_mode

    module = importlib.import_module(f"hermite_vla_ros.cli.{args._module}")
    with json_mode(bool(getattr(args, "json", False))):  # stdout: the JSON object only
        return int(module.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
