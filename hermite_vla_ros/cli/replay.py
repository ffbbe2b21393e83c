"""``hermite-vla bag replay BAG --blend STRATEGY [--config YAML] [--set KEY=VALUE ...] [--W N]
[--arm NAME] [--json] [--bag-out DIR]`` (or ``--sweep``, or ``--bound``).

Re-runs the bag's recorded ``/action_chunk`` stream (recorded stamps, arrival times and arm
state) through the executor core with another seam strategy or parameters and reports the
same metrics as ``analyze`` plus the deviation from the recorded path. ``--bag-out`` writes
the replayed commands and seams as a new bag (analysable with ``analyze``/``compare``).
"""
from __future__ import annotations

import argparse
import json

from vla_contracts.bags.source import BagError
from hermite_vla_ros.executor.seams import registry
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 directory or .mcap file with /action_chunk")
    parser.add_argument("--blend", default=None, choices=registry.names(),
                        help="seam strategy to replay with (required without --sweep)")
    parser.add_argument("--sweep", action="store_true",
                        help="replay every strategy of --strategies over --steps blend_steps "
                             "and print (and with --plot draw) windowed seam vs deviation "
                             "from the un-blended (none) path, beside each row's --bound "
                             "figure (windows as early as the chunk arrivals allow)")
    parser.add_argument("--strategies", nargs="+", default=list(registry.names()),
                        choices=list(registry.names()), help="strategies of --sweep")
    parser.add_argument("--steps", type=int, nargs="+", default=None,
                        help="blend_steps values of --sweep (default 1 2 3 4 5 6 8 10)")
    parser.add_argument("--bound", action="store_true",
                        help="print the least RMS deviation from the none replay over all "
                             "ticks that any blend of each --steps length can have with "
                             "per-seam rho <= 1.1 and a windowed seam <= 1/3 of none's where "
                             "those are feasible, and the least windowed seam the executor "
                             "limits allow where not (analysis/seam_bound.py); windows at the "
                             "handover, as early as the chunk arrivals allow, and centred")
    parser.add_argument("--plot", default=None, metavar="PNG",
                        help="with --sweep: write the trade-off curve as a PNG")
    parser.add_argument("--config", default=None,
                        help="platform YAML whose executor section the run used (default: "
                             "executor defaults)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override an executor parameter, e.g. --set blend_steps=8")
    parser.add_argument("--W", type=int, default=None,
                        help="execution window (default: inferred from recorded seams)")
    parser.add_argument("--arm", default=None, help="arm to report (default: first)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--bag-out", default=None, help="write the replayed stream as a bag")


def _overrides(items: list[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects KEY=VALUE, got {item!r}")
        out[key.strip().removeprefix("executor.")] = value.strip()
    return out


def _fmt(x, spec=".4g") -> str:
    return "n/a" if x is None else format(x, spec)


def _sweep(args: argparse.Namespace, cfg) -> int:
    from hermite_vla_ros.analysis.sweep import DEFAULT_STEPS, plot_sweep, print_sweep, \
        replay_sweep

    rows = replay_sweep(args.bag, args.strategies, args.steps or DEFAULT_STEPS, config=cfg,
                        overrides=_overrides(args.set), W=args.W, arm=args.arm)
    if args.plot:
        plot_sweep({f"replay {args.bag}": rows}, args.plot)
    if args.json:
        print_json({"bag": args.bag, "sweep": rows})
        return 0
    print_sweep(rows, f"replay sweep of {args.bag}: windowed seam (k = blend length in ticks, "
                      f"/ interior median) vs deviation from the none replay")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _bound(args: argparse.Namespace, cfg) -> int:
    from hermite_vla_ros.analysis.seam_bound import replay_bounds

    rows = replay_bounds(args.bag, tuple(args.steps or (4, 5, 6, 8)), config=cfg,
                         overrides=_overrides(args.set), W=args.W, arm=args.arm)
    if args.json:
        print_json({"bag": args.bag, "bound": rows})
        return 0
    print(f"least RMS deviation from the none replay of {args.bag} over all ticks: per-seam "
          f"rho <= 1.1 and windowed seam <= 1/3 of none's where feasible, the least windowed "
          f"seam the limits allow elsewhere (lead: median window ticks before the handover)")
    print(f"{'steps':>5s} {'k':>3s} {'window':>7s} {'lead':>4s} {'bound mm':>9s} "
          f"{'seams':>6s} {'feasible':>8s} {'least win':>9s}  binding limits (infeasible)")
    for r in rows:
        least = r["least_windowed_infeasible_median"]
        binding = ", ".join(f"{b} {n}" for b, n in r["binding"].items()) or "-"
        print(f"{r['blend_steps']:5d} {r['k']:3d} {r['lead_mode']:>7s} {r['lead']:4.0f} "
              f"{r['bound_rms_mm']:9.3f} {r['n_seams']:6d} {r['feasible_seams']:8d} "
              f"{'-' if least is None else format(least, '9.2f'):>9s}  {binding}")
    print("least win: median largest dd in the bound's window at infeasible seams, in "
          "interior medians")
    return 0


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.analysis.replay import replay, write_replay_bag

    if not args.sweep and not args.bound and args.blend is None:
        print("error: replay needs --blend STRATEGY (one of "
              f"{list(registry.names())}), --sweep or --bound")
        return 2
    try:
        cfg = None
        if args.config:
            from hermite_vla_ros.config import load_config

            cfg = load_config(args.config).executor
        if args.sweep:
            return _sweep(args, cfg)
        if args.bound:
            return _bound(args, cfg)
        result = replay(args.bag, args.blend, arm=args.arm, config=cfg,
                        overrides=_overrides(args.set), W=args.W)
        if args.bag_out:
            write_replay_bag(result, args.bag_out)
    except (BagError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    r = result.report
    if args.json:
        print_json(r)
        return 0
    rec, dev = r["recorded"], r["deviation"]
    print(f"replay {r['bag']} arm {r['arm']}: T={r['spec']['T']} W={r['spec']['W']} "
          f"@ {r['spec']['rate_hz']:.4g} Hz, {r['n_chunks']} chunks {r['chunks']}, "
          f"{r['ticks_replayed']} ticks")
    print(f"{'':22s}{'recorded (' + rec['strategy'] + ')':>22s}{'replayed (' + r['blend'] + ')':>22s}")
    for name, a, b in (("seam median [m/step]", rec["seam"]["median"], r["seam"]["median"]),
                       ("interior median", rec["interior"]["median"], r["interior"]["median"]),
                       ("rho", rec["rho"], r["rho"]),
                       (f"windowed seam k={r['window']['k']}", rec["window"]["windowed_seam"],
                        r["window"]["windowed_seam"]),
                       ("windowed / interior", rec["window"]["windowed_rho"],
                        r["window"]["windowed_rho"]),
                       ("window floor", rec["window"]["noise_floor_rho"],
                        r["window"]["noise_floor_rho"]),
                       ("window jerk RMS", rec["window"]["window_jerk_rms_si"],
                        r["window"]["window_jerk_rms_si"]),
                       ("jerk RMS [m/s^3]", rec["jerk_si"]["rms"], r["jerk_si"]["rms"]),
                       ("SPARC", rec["sparc"], r["sparc"]),
                       ("seams", rec["n_seams"], r["n_seams"])):
        print(f"  {name:20s}{_fmt(a):>22s}{_fmt(b):>22s}")
    print(f"deviation from the recorded path: max {_fmt(dev['max_m'])} m, median "
          f"{_fmt(dev['median_m'])} m, RMS {_fmt(dev['rms_m'])} m, rotation max "
          f"{_fmt(dev['max_rot_rad'])} rad; first tick off by > 1 um at "
          f"{_fmt(dev['first_tick_over_1um_s'])} s")
    if args.bag_out:
        print(f"wrote {args.bag_out}")
    for n in r["notes"]:
        print(f"note: {n}")
    return 0
