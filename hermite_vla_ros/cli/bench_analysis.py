"""``hermite-vla bench analysis [--minutes 10] [--rate 30] [--repeats 5] [--json]``.

Writes a synthetic bag of the given length (commanded and measured poses at the control rate,
chunks every W steps, seams, episodes, diagnostics and a 5 Hz camera stream the analysis must
skip), then times ``analyze`` end to end (bag reading + metrics, no plots) and prints the
median / p99 wall time and the real-time factor (bag duration / analysis time) measured in
this run.
"""
from __future__ import annotations

import argparse

from hermite_vla_ros.bench.analysis_timing import measure
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=10.0, help="bag length (min)")
    parser.add_argument("--rate", type=float, default=30.0, help="control rate (Hz)")
    parser.add_argument("--W", type=int, default=20, help="steps per chunk")
    parser.add_argument("--repeats", type=int, default=5, help="timed analysis runs")
    parser.add_argument("--target", type=float, default=200.0,
                        help="required real-time factor (exit 1 below it)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    try:
        out = measure(args.minutes, args.rate, args.W, args.repeats, args.target)
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    duration, med, p99 = out["bag_duration_s"], out["analysis_s_median"], out["analysis_s_p99"]
    if args.json:
        print_json(out)
    else:
        print(f"bag: {duration:.0f} s at {args.rate:g} Hz ({out['ticks']} ticks, "
              f"{out['bag_mb']:.1f} MB incl. camera), written in {out['write_s']:.2f} s")
        print(f"analyze: median {med * 1e3:.0f} ms, p99 {p99 * 1e3:.0f} ms over {args.repeats} runs")
        print(f"real-time factor: median {duration / med:.0f}x, p99 {duration / p99:.0f}x "
              f"(target >= {args.target:g}x)")
    return 0 if duration / med >= args.target else 1
