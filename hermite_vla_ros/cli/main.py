"""``hermite-vla``: the project's command line.

Commands are grouped: ``bench {all,policy,server,executor,analysis}`` (a bare ``bench`` is
``bench all``), ``bag {analyze,compare,replay,view}`` (recorded bags), ``data
{demos,record,export}`` (demonstrations and datasets), and the top-level ``train``, ``serve``,
``stack``, ``eval``, ``experiment`` and ``spectrum``. The old flat names (``bench-policy``,
``analyze``, ``record-demos``, ...) are aliases (:data:`ALIASES`): they print, on stderr, one
line saying where the command moved, then run it unchanged.

Each command lives in ``hermite_vla_ros/cli/<module>.py`` exposing
``configure(parser: argparse.ArgumentParser) -> None`` and ``run(args) -> int``. Modules are
imported only when their command runs (``--help`` stays fast and does not import torch).
"""
from __future__ import annotations

import argparse
import importlib
import sys

# name -> (module under hermite_vla_ros.cli, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("train", "train a flow / reg / ch / dh policy on recorded episodes"),
    "serve": ("serve", "serve a checkpoint over the openpi-compatible websocket protocol"),
    "stack": ("stack", "run the full ROS 2 stack (driver, policy, executor, recorder)"),
    "eval": ("eval", "closed-loop evaluation of checkpoints on held-out scene seeds (sync | stack)"),
    "experiment": ("experiment", "demos -> train flow/reg/ch/dh -> eval -> docs/results.md"),
    "spectrum": ("spectrum", "singular values / identifiability of the Hermite operator H"),
}

# group -> (one-line help, {command -> (module, one-line help)})
GROUPS: dict[str, tuple[str, dict[str, tuple[str, str]]]] = {
    "bench": ("benchmarks: the one report (all) or a single measurement", {
        "all": ("bench", "the one performance report (inference, server, ROS stack, executor, "
                         "recorder, analysis, start-up)"),
        "policy": ("bench_policy", "per-variant inference latency benchmark"),
        "server": ("bench_server", "policy server round-trip latency and throughput benchmark"),
        "executor": ("bench_executor", "per-tick compute time of each seam strategy"),
        "analysis": ("bench_analysis", "analysis throughput benchmark on a long synthetic bag"),
    }),
    "bag": ("recorded bags: metrics, comparison, counterfactual replay, viewer", {
        "analyze": ("analyze", "seam and smoothness metrics of a recorded bag"),
        "compare": ("compare", "compare bags side by side (ratios, Mann-Whitney U)"),
        "replay": ("replay", "counterfactual replay of a bag's chunks with another seam strategy"),
        "view": ("view", "log a bag to a Rerun recording"),
    }),
    "data": ("demonstrations and datasets: scripted, teleoperated, LeRobot export", {
        "demos": ("demos", "record scripted demonstrations in the MuJoCo stand-in"),
        "record": ("record_demos",
                   "teleoperated demonstrations (SpaceMouse, gamepad, keyboard) -> bag"),
        "export": ("export_lerobot", "bags / episode dirs -> LeRobot v3.0 dataset"),
    }),
}

DEFAULTS = {"bench": "all"}
"""Groups that run a command when given none: ``hermite-vla bench --quick`` is ``bench all
--quick``."""

ALIASES: dict[str, tuple[str, str]] = {
    "bench-policy": ("bench", "policy"),
    "bench-server": ("bench", "server"),
    "bench-executor": ("bench", "executor"),
    "bench-analysis": ("bench", "analysis"),
    "analyze": ("bag", "analyze"),
    "compare": ("bag", "compare"),
    "replay": ("bag", "replay"),
    "view": ("bag", "view"),
    "demos": ("data", "demos"),
    "record-demos": ("data", "record"),
    "export-lerobot": ("data", "export"),
}
"""Old flat name -> (group, command): still accepted; a one-line notice goes to stderr."""


SUBCOMMANDS: dict[str, tuple[str, str]] = {
    **COMMANDS,
    **{old: GROUPS[group][1][command] for old, (group, command) in ALIASES.items()},
    **{group: GROUPS[group][1][command] for group, command in DEFAULTS.items()},
}
"""Every command one word runs (top-level commands, old flat names, defaulting groups) ->
(module, one-line help)."""


def _available(module: str) -> bool:
    return importlib.util.find_spec(f"hermite_vla_ros.cli.{module}") is not None


def resolve_aliases(argv: list[str]) -> list[str]:
    """``argv`` with an old flat command name (:data:`ALIASES`) replaced by its group and
    command, saying so on stderr; a bare defaulting group (:data:`DEFAULTS`) gets its command."""
    if not argv:
        return argv
    if argv[0] in ALIASES:
        group, command = ALIASES[argv[0]]
        print(f"hermite-vla: '{argv[0]}' moved to 'hermite-vla {group} {command}' "
              f"(the old name still works)", file=sys.stderr, flush=True)
        return [group, command, *argv[1:]]
    if argv[0] in DEFAULTS and (len(argv) == 1 or argv[1] not in GROUPS[argv[0]][1]
                                and argv[1] not in ("-h", "--help")):
        return [argv[0], DEFAULTS[argv[0]], *argv[1:]]
    return argv


def _add(sub, name: str, module: str, help_text: str, configure: bool) -> None:
    p = sub.add_parser(name, help=help_text, description=help_text)
    p.set_defaults(_module=module)
    if configure:
        importlib.import_module(f"hermite_vla_ros.cli.{module}").configure(p)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; only the command named in ``argv`` (after :func:`resolve_aliases`) gets
    its options configured (imports its module)."""
    argv = argv or []
    parser = argparse.ArgumentParser(
        prog="hermite-vla",
        description="Chunked VLA policies with Hermite trajectory priors on ROS 2 arms.",
        epilog="old names (" + ", ".join(ALIASES) + ") still work and say where they moved",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = argv[0] if argv else None
    for name, (module, help_text) in COMMANDS.items():
        if _available(module):
            _add(sub, name, module, help_text, name == wanted)
    for group, (help_text, commands) in GROUPS.items():
        extra = f" (bare '{group}' runs '{group} {DEFAULTS[group]}')" if group in DEFAULTS else ""
        g = sub.add_parser(group, help=help_text, description=help_text + extra)
        g.set_defaults(_group_parser=g)
        gsub = g.add_subparsers(dest="group_command", metavar="COMMAND")
        leaf = argv[1] if group == wanted and len(argv) > 1 else None
        for name, (module, cmd_help) in commands.items():
            if _available(module):
                _add(gsub, name, module, cmd_help, name == leaf)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = resolve_aliases(sys.argv[1:] if argv is None else list(argv))
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_module", None):
        (getattr(args, "_group_parser", None) or parser).print_help()
        return 2
    from hermite_vla_ros.cli.json_output import json_mode

    module = importlib.import_module(f"hermite_vla_ros.cli.{args._module}")
    with json_mode(bool(getattr(args, "json", False))):  # stdout: the JSON object only
        return int(module.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
