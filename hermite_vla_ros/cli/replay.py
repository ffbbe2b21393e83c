"""``hermite-vla replay BAG --blend STRATEGY [--config YAML] [--set KEY=VALUE ...] [--W N]
[--arm NAME] [--json] [--bag-out DIR]``.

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


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 directory or .mcap file with /action_chunk")
    parser.add_argument("--blend", required=True, choices=registry.names(),
                        help="seam strategy to replay with")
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


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.analysis.replay import replay, write_replay_bag

    try:
        cfg = None
        if args.config:
            from hermite_vla_ros.config import load_config

            cfg = load_config(args.config).executor
        result = replay(args.bag, args.blend, arm=args.arm, config=cfg,
                        overrides=_overrides(args.set), W=args.W)
        if args.bag_out:
            write_replay_bag(result, args.bag_out)
    except (BagError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    r = result.report
    if args.json:
        print(json.dumps(r))
        return 0
    rec, dev = r["recorded"], r["deviation"]
    print(f"replay {r['bag']} arm {r['arm']}: T={r['spec']['T']} W={r['spec']['W']} "
          f"@ {r['spec']['rate_hz']:.4g} Hz, {r['n_chunks']} chunks {r['chunks']}, "
          f"{r['ticks_replayed']} ticks")
    print(f"{'':22s}{'recorded (' + rec['strategy'] + ')':>22s}{'replayed (' + r['blend'] + ')':>22s}")
    for name, a, b in (("seam median [m/step]", rec["seam"]["median"], r["seam"]["median"]),
                       ("interior median", rec["interior"]["median"], r["interior"]["median"]),
                       ("rho", rec["rho"], r["rho"]),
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
