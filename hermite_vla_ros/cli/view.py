"""``hermite-vla bag view BAG [--out FILE.rrd] [--arm NAME] [--spawn]``: log a bag to Rerun.

Writes a ``.rrd`` recording (open it with ``rerun FILE.rrd``) holding EE paths, every chunk's
planned path at its arrival time, seams and jerk. ``--spawn`` starts a live viewer instead
(needs a display).
"""
from __future__ import annotations

import argparse

from vla_contracts.bags.source import BagError


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 directory or .mcap file")
    parser.add_argument("--out", default=None, help="output .rrd file (default ./<bag>.rrd)")
    parser.add_argument("--arm", default=None, help="only this arm (default: every arm)")
    parser.add_argument("--spawn", action="store_true", help="stream to a live viewer instead")


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.analysis.rerun_view import write_rrd

    if args.out and not args.out.endswith(".rrd"):
        print(f"error: --out must name a .rrd file, got {args.out!r}")
        return 2
    try:
        path, counts = write_rrd(args.bag, args.out, args.arm, spawn=args.spawn)
    except (BagError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    except RuntimeError as exc:  # rerun could not spawn/connect a viewer
        print(f"error: rerun: {exc}; use --out FILE.rrd instead of --spawn")
        return 2
    for arm, c in counts.items():
        print(f"{arm}: {c['ticks']} command ticks, {c['measured']} measured poses, "
              f"{c['chunks']} chunks, {c['seams']} seams")
    print(f"wrote {path}" if path else "streamed to the viewer")
    return 0
