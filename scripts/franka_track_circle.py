#!/usr/bin/env python3
"""Franka backend: circle tracking and jerk of each stream form against franky-sim.

    .venv/bin/python scripts/franka_track_circle.py [--forms replace,timed,...] [--repeats 3]
        [--radius 0.08] [--period 2.0] [--rate 30] [--duration 4.0] [--dynamics 0.4] [--json]

Each run starts a fresh franky-sim (MuJoCo FR3 serving libfranka's protocol on loopback) in
this process, connects the Franka driver with ``driver.franka.stream_form`` set to the form
and streams the circle (robot_drivers/franka_track.py explains pacing and metrics). Forms
are interleaved round by round, so background load hits them alike. Printed per run, then
per form the median over runs of: franky's command stream RMS / max error to the circle
(mm) and its jerk RMS / max (m/s^3), the simulated arm's RMS error and jerk RMS, and the
EE pose franky reports at the ticks (on franky-sim: its commanded pose).
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from robot_drivers.backend_configs import FrankaConfig  # noqa: E402
from robot_drivers.franka_streaming import STREAM_FORMS  # noqa: E402
from robot_drivers.franka_track import FrankySim, TrackResult, track_circle  # noqa: E402


def _forms(text: str) -> list[str]:
    forms = [f.strip() for f in text.split(",") if f.strip()]
    bad = [f for f in forms if f not in STREAM_FORMS]
    if bad or not forms:
        raise argparse.ArgumentTypeError(
            f"unknown stream form(s) {bad or text!r}; known forms: {list(STREAM_FORMS)}")
    return forms


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--forms", type=_forms, default=list(STREAM_FORMS),
                    help=f"comma-separated stream forms (default: all of {list(STREAM_FORMS)})")
    ap.add_argument("--repeats", type=int, default=3, help="runs per form (default 3)")
    ap.add_argument("--radius", type=float, default=0.08, help="circle radius, m")
    ap.add_argument("--period", type=float, default=2.0, help="circle period, s")
    ap.add_argument("--rate", type=float, default=30.0, help="stream rate, Hz")
    ap.add_argument("--duration", type=float, default=4.0, help="robot seconds per run")
    ap.add_argument("--dynamics", type=float, default=0.4, help="relative_dynamics_factor")
    ap.add_argument("--cutoff", type=float, default=None,
                    help="libfranka low-pass cutoff, Hz (default: the driver's, 100; 1000 = off)")
    ap.add_argument("--json", action="store_true", help="print the runs as JSON lines too")
    args = ap.parse_args(argv)
    if args.repeats < 1 or args.radius <= 0 or args.period <= 0 or args.rate <= 0:
        ap.error("--repeats, --radius, --period and --rate must be positive")
    config = None if args.cutoff is None else FrankaConfig(cutoff_frequency=args.cutoff)
    runs: dict[str, list[TrackResult]] = {f: [] for f in args.forms}
    for _ in range(args.repeats):
        for form in args.forms:
            fsim = FrankySim()
            try:
                r = track_circle(fsim, form, radius=args.radius, period_s=args.period,
                                 rate_hz=args.rate, duration_s=args.duration,
                                 dynamics=args.dynamics, config=config)
            finally:
                fsim.close()
            runs[form].append(r)
            print(r.line(), flush=True)
            if args.json:
                print(json.dumps(asdict(r)), flush=True)
    print(f"\nmedian over {args.repeats} run(s): {args.radius * 100:g} cm circle, period "
          f"{args.period:g} s, streamed at {args.rate:g} Hz")
    print(f"{'form':12s} {'cmd rms':>8s} {'cmd max':>8s} {'cmd jerk':>9s} {'jerk max':>9s} "
          f"{'lag ms':>7s} {'off':>6s} {'at t':>6s} {'arm rms':>8s} {'arm jerk':>9s} "
          f"{'reported':>9s}  faults")
    for form, rs in runs.items():
        def med(values: list[float]) -> float:
            return float(np.median(values))
        faults = sum(bool(r.fault) for r in rs)
        print(f"{form:12s} {med([r.cmd[0] for r in rs]):8.2f} {med([r.cmd[1] for r in rs]):8.2f} "
              f"{med([r.cmd[2] for r in rs]):9.1f} {med([r.cmd[3] for r in rs]):9.1f} "
              f"{med([r.lag_ms for r in rs]):7.2f} {med([r.off_mm for r in rs]):6.2f} "
              f"{med([r.cmd_unshifted_mm for r in rs]):6.2f} "
              f"{med([r.arm[0] for r in rs]):8.2f} {med([r.arm[2] for r in rs]):9.1f} "
              f"{med([r.tick_rms_mm for r in rs]):9.2f}  {faults}/{len(rs)}")
    print("(mm for errors, m/s^3 for jerk; the command against the circle 1 ms on, its "
          "planned time; 'lag' = mean along-path\nerror / speed, 'off' = RMS across the path, "
          "'at t' = RMS against the circle at the step's own time; 'reported' = franky's EE "
          "pose at the ticks)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
