"""``hermite-vla bench-analysis [--minutes 10] [--rate 30] [--repeats 5] [--json]``.

Writes a synthetic bag of the given length (commanded and measured poses at the control rate,
chunks every W steps, seams, episodes, diagnostics and a 5 Hz camera stream the analysis must
skip), then times ``analyze`` end to end (bag reading + metrics, no plots) and prints the
median / p99 wall time and the real-time factor (bag duration / analysis time) measured in
this run.
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=10.0, help="bag length (min)")
    parser.add_argument("--rate", type=float, default=30.0, help="control rate (Hz)")
    parser.add_argument("--W", type=int, default=20, help="steps per chunk")
    parser.add_argument("--repeats", type=int, default=5, help="timed analysis runs")
    parser.add_argument("--target", type=float, default=200.0,
                        help="required real-time factor (exit 1 below it)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def measure(minutes: float = 10.0, rate: float = 30.0, W: int = 20, repeats: int = 5,
            target: float = 200.0) -> dict:
    """Write the synthetic bag, time ``analyze_bag`` ``repeats`` times; the result dict
    (``realtime_factor_median`` = bag duration / median analysis time)."""
    from hermite_vla_ros.analysis.analyze import analyze_bag
    from hermite_vla_ros.analysis.bag_synth import seam_stream, write_bag

    if minutes <= 0 or rate <= 0 or repeats < 1 or W < 1:
        raise ValueError("--minutes, --rate must be > 0, --repeats and --W >= 1")
    n_ticks = int(round(minutes * 60 * rate))
    n_chunks = max(1, n_ticks // W)
    tmp = Path(tempfile.mkdtemp(prefix="bench_analysis_"))
    try:
        rec = seam_stream(n_chunks, W, 1e-4, 5.0, dt=1.0 / rate,
                          n_episodes=max(1, int(minutes)), measured_lag=1, image_hz=5.0)
        t = time.perf_counter()
        write_bag(tmp / "bag", rec)
        write_s = time.perf_counter() - t
        size_mb = sum(f.stat().st_size for f in (tmp / "bag").iterdir()) / 1e6
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            a = analyze_bag(tmp / "bag")
            times.append(time.perf_counter() - t)
        duration = a.metrics["duration_s"]
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    med, p99 = float(np.median(times)), float(np.percentile(times, 99))
    return {"bag_duration_s": duration, "ticks": n_ticks, "bag_mb": size_mb, "write_s": write_s,
            "analysis_s_median": med, "analysis_s_p99": p99, "repeats": repeats,
            "realtime_factor_median": duration / med, "realtime_factor_p99": duration / p99,
            "target": target, "rho": a.metrics["rho"]}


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
