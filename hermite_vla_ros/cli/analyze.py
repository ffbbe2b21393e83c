"""``hermite-vla bag analyze BAG [--arm NAME] [--json] [--out DIR]``: seam and smoothness metrics.

Prints per-episode and overall metrics of commanded (``/<arm>/ee_command``) and measured
(``/<arm>/ee_pose``) EE translation; ``--json`` prints one JSON object instead; ``--out``
also writes PNG plots, ``metrics.json`` and ``index.html``.
"""
from __future__ import annotations

import argparse
import json

from vla_contracts.bags.source import BagError
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 directory or .mcap file")
    parser.add_argument("--arm", default=None, help="arm prefix (default: first in the bag)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", default=None, help="directory for PNG plots and index.html")
    parser.add_argument("--window", type=int, default=None, metavar="TICKS",
                        help="window of the windowed seam metrics (ticks after each handover; "
                             "default: the executor's default blend_steps, one tick per chunk "
                             "step: give it for a control rate above the chunk rate)")


def _fmt(x, spec: str = ".4g") -> str:
    return "n/a" if x is None else format(x, spec)


def print_text(m: dict) -> None:
    """Human-readable summary of an analysis' metrics."""
    print(f"bag {m['bag']}  arm {m['arm']}  strategy {m['strategy']}  "
          f"{m['n_steps']} ticks @ {m['rate_hz']:.4g} Hz  {m['duration_s']:.1f} s  "
          f"{m['n_episodes']} episode(s)")
    for stream, d in (("commanded", m), ("measured", m.get("measured"))):
        if not d:
            continue
        print(f"\n[{stream}] episode  steps seams  seam med (IQR) [m/step]   "
              "interior med (IQR)      rho   jerk rms [m/s^3]  acc rms [m/s^2]  SPARC")
        for e in d["episodes"] + [dict(d, index="all")]:
            print(f"  {str(e['index']):>15} {e['n_steps']:6d} {e['n_seams']:5d}  "
                  f"{_fmt(e['seam']['median'], '.3e')} ({_fmt(e['seam']['iqr'], '.2e')})  "
                  f"{_fmt(e['interior']['median'], '.3e')} ({_fmt(e['interior']['iqr'], '.2e')})"
                  f"  {_fmt(e['rho'], '7.3f')}  {_fmt(e['jerk_si']['rms'], '10.4g')}  "
                  f"{_fmt(e['acc_rms_si'], '10.4g')}  {_fmt(e['sparc'], '.3f')}")
    if m["seams"]:
        print("\nlargest seams: t [s]  |a_t-a_(t-1)| [m/step]  x interior  strategy")
        for s in sorted(m["seams"], key=lambda s: -s["magnitude"])[:5]:
            print(f"  {s['t_s']:10.3f}  {s['magnitude']:.3e}  {_fmt(s['ratio_to_interior'], '7.2f')}"
                  f"  {s['strategy']}")
    print_window(m)
    for n in m["notes"]:
        print(f"note: {n}")


def print_window(m: dict) -> None:
    """The windowed seam metrics (commanded, per episode and pooled)."""
    w = m.get("window") or {}
    print(f"\nwindowed seams (largest ||a_t - a_(t-1)|| within k = {w.get('k')} ticks after each "
          "handover, median over handovers; x = / interior median outside windows):")
    print(f"  {'episode':>7} {'win seam [m/step]':>18} {'x int':>7} {'floor x':>7} "
          f"{'win jerk rms [m/s^3]':>20}")
    for e in m["episodes"] + [dict(m, index="all")]:
        w = e.get("window") or {}
        print(f"  {str(e['index']):>7} {_fmt(w.get('windowed_seam'), '18.3e')} "
              f"{_fmt(w.get('windowed_rho'), '7.2f')} {_fmt(w.get('noise_floor_rho'), '7.2f')} "
              f"{_fmt(w.get('window_jerk_rms_si'), '20.4g')}")


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.analysis.analyze import analyze_bag

    try:
        analysis = analyze_bag(args.bag, args.arm, args.window)
    except (BagError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    if args.out:
        from hermite_vla_ros.analysis.plots import write_report

        written = write_report(analysis, args.out)
        if not args.json:
            print(f"wrote {len(written)} files to {args.out} (open index.html)")
    if args.json:
        print_json(analysis.metrics)
    else:
        print_text(analysis.metrics)
    return 0
