"""``hermite-vla bench [--quick] [--json] [--out DIR] [--sections ...]``: the one report.

Runs every section of :mod:`hermite_vla_ros.bench` in this process, one after the other
(never two at once, so they do not load each other), and prints one table: every figure with
its unit, its anchor where one exists, and ``ok`` / ``MISSED`` against its target.
``--out DIR`` writes ``report.json``, ``report.md`` and the plots there; ``--json`` prints
the report as one JSON object instead of the table. ``--quick`` (under 5 minutes on a
2-core machine) takes fewer samples per section; the figures are the same.

Exit code 0 when the report was made (a missed target is a figure, not a failure), 2 on a
bad argument.
"""
from __future__ import annotations

import argparse
import time
import traceback

from hermite_vla_ros.cli.json_output import print_json

SECTIONS = ("inference", "server", "stack", "executor", "recorder", "analysis", "startup")
OPTIONAL = ("lockstep",)  # only when named in --sections (not part of the <5 min --quick)

# per section: (quick, full) keyword arguments of its measure()
_SIZES = {
    "inference": ({"iters": 15, "warmup": 2}, {"iters": 100, "warmup": 5}),
    "server": ({"requests": 40}, {"requests": 200}),
    # one policy_node start here (no start-up figures); the startup section times both starts
    "stack": ({"requests": 40, "local_startups": 0}, {"requests": 200, "local_startups": 0}),
    "executor": ({"seconds": 3.0, "seam_seconds": 10.0}, {"seconds": 15.0, "seam_seconds": 30.0}),
    "recorder": ({"seconds": 4.0, "burst_messages": 1500},
                 {"seconds": 20.0, "burst_messages": 6000}),
    "startup": ({"startups": 2, "repeats": 1}, {"startups": 2, "repeats": 3}),
    "lockstep": ({"seconds": 4.0}, {"seconds": 10.0}),
    "analysis": ({"minutes": 3.0, "repeats": 3}, {"minutes": 10.0, "repeats": 5}),
}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--quick", action="store_true",
                        help="fewer samples per section (under 5 minutes on 2 cores)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="write report.json, report.md and plots into DIR")
    parser.add_argument("--config", default="franka_sim", help="platform YAML or bundled name")
    parser.add_argument("--sections", default=",".join(SECTIONS),
                        help=f"comma-separated subset of {','.join(SECTIONS)} (default: all), "
                             f"or also {','.join(OPTIONAL)}")


def _measure(name: str, config: str, quick: bool):
    from importlib import import_module

    mod = import_module(f"hermite_vla_ros.bench.{name}")
    kwargs = dict(_SIZES[name][0 if quick else 1])
    if name in ("inference", "server", "stack", "executor", "startup", "lockstep"):
        kwargs["config"] = config
    return mod.measure(**kwargs)


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.bench import report
    from hermite_vla_ros.bench.common import Figure, load_average, machine

    wanted = [s.strip() for s in args.sections.split(",") if s.strip()]
    bad = [s for s in wanted if s not in SECTIONS + OPTIONAL]
    if bad or not wanted:
        print(f"error: unknown section(s) {bad}; choose from {list(SECTIONS + OPTIONAL)}")
        return 2
    t0 = time.perf_counter()
    meta = {"quick": bool(args.quick), "config": args.config, "machine": machine(),
            "sections": {}}
    raw, figures = {}, []
    for name in wanted:
        ts = time.perf_counter()
        print(f"[bench] {name} ...", flush=True)
        try:
            raw[name], figs = _measure(name, args.config, args.quick)
        except Exception as exc:  # one broken section must not lose the others' figures
            traceback.print_exc()
            figs = [Figure(name, "section failed", float("nan"), "",
                           note=f"{type(exc).__name__}: {exc}"[:200])]
        figures += figs
        meta["sections"][name] = {"seconds": time.perf_counter() - ts, "load": load_average()}
    meta["seconds"] = time.perf_counter() - t0
    meta["load_at_end"] = load_average()
    written = report.write(args.out, figures, raw, meta) if args.out else {}
    if args.json:
        print_json(report.as_json(figures, raw, meta), default=float)
        return 0
    m = meta["machine"]
    print(f"\nhermite-vla bench{' --quick' if args.quick else ''}: {m['cpu']}, {m['cores']} "
          f"cores, CUDA {m.get('cuda') or 'none'}, load {m['load_at_start'][0]:.2f} -> "
          f"{meta['load_at_end'][0]:.2f}, {meta['seconds']:.0f} s\n")
    print(report.table(figures))
    if written:
        print(f"\nwritten: {', '.join(str(p) for p in written.values())}")
    return 0
