"""``hermite-vla bench executor``: per-tick compute time of each seam strategy, and seam ratios.

Runs the real executor core on a fake clock against the synthetic flat-policy stream
(:mod:`hermite_vla_ros.bench.synthetic`: chunks whose seams jump) for every strategy at
every control rate, timing each ``tick`` (all ticks, and the seam ticks alone, where a
transition is planned) and ``submit`` call with ``time.perf_counter`` (wall clock) and
``time.thread_time`` (the thread's CPU time: compute without the waits for a core)
(all strategies in one run, so the ratios compare like with like). At the chunk rate it
also reports the seam ratio rho (median seam step / median interior step of the commanded
translation deltas) and the mean distance from the un-blended path.

Examples::

    hermite-vla bench executor                       # T=50 W=20 30 Hz, control 30 and 1000 Hz
    hermite-vla bench executor --config franka_sim --seconds 60 --json
    hermite-vla bench executor --seams               # seam report only (chunk rate)
    hermite-vla bench executor --seams --sweep --plot sweep.png   # blend_steps trade-off
    hermite-vla bench executor --rates 1000 --wall-mm 30           # braking before a wall

The seam report also gives the windowed seam metrics
(:mod:`hermite_vla_ros.analysis.seam_window`: the largest step change within the blend
length after each handover, / interior median, its noise floor, and the jerk RMS there) and
the RMS deviation from the un-blended path.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os

import numpy as np

from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.seams import registry
from hermite_vla_ros.bench.synthetic import (HOME, FlatPolicy, mean_deviation, run_stream,
                                                seam_ratio)
from vla_contracts.chunk_spec import ChunkSpec
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None,
                        help="platform YAML (path or name in config/) for chunk + executor "
                             "settings; default: T=50 W=20 at 30 Hz and executor defaults")
    parser.add_argument("--T", type=int, default=None, help="chunk length (overrides config)")
    parser.add_argument("--W", type=int, default=None, help="execution window (overrides config)")
    parser.add_argument("--rates", type=float, nargs="+", default=[0.0, 1000.0],
                        help="control rates in Hz (0 = chunk rate); default: 0 1000")
    parser.add_argument("--strategies", nargs="+", default=list(registry.names()),
                        choices=list(registry.names()),
                        help="seam strategies to run (default: all registered)")
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--latency", type=float, default=0.1,
                        help="request -> chunk latency of the synthetic policy (s)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the synthetic chunks")
    parser.add_argument("--seams", action="store_true",
                        help="only the seam report (rho, deviation) at the chunk rate")
    parser.add_argument("--sweep", action="store_true",
                        help="with --seams: every strategy over --steps blend_steps, windowed "
                             "seam vs deviation from the un-blended path")
    parser.add_argument("--steps", type=int, nargs="+", default=None,
                        help="blend_steps values of --sweep (default 1 2 3 4 5 6 8 10)")
    parser.add_argument("--plot", default=None, metavar="PNG",
                        help="with --sweep: write the trade-off curve as a PNG")
    parser.add_argument("--wall-mm", type=float, default=None, metavar="MM",
                        help="move the workspace box's +y wall to MM mm beyond the start pose, "
                             "so the stream's circle presses against it (the braking ticks "
                             "are timed apart)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _setup(args: argparse.Namespace) -> tuple[ChunkSpec, ExecutorConfig]:
    if args.config:
        from hermite_vla_ros.config import load_config

        cfg = load_config(args.config)
        spec, ex = cfg.chunk, cfg.executor
    else:
        spec, ex = ChunkSpec(T=50, W=20, rate_hz=30.0), ExecutorConfig()
    spec = dataclasses.replace(spec, T=args.T or spec.T, W=args.W or spec.W)
    if args.wall_mm is not None:
        if not args.wall_mm > 0:
            raise ValueError(f"--wall-mm must be > 0 mm (the wall beyond the start pose), got "
                             f"{args.wall_mm}")
        hi = list(ex.workspace_max)
        hi[1] = float(HOME.position[1]) + args.wall_mm * 1e-3
        ex = dataclasses.replace(ex, workspace_max=tuple(hi))
    return spec, ex


def _load_average() -> list[float]:
    """The 1/5/15-minute load average (the timings' context on a shared machine)."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # not available on this platform
        return []


def _us(x: np.ndarray, q: float) -> float:
    return float(np.quantile(x, q) * 1e6) if x.size else float("nan")


def _sweep(args: argparse.Namespace, spec: ChunkSpec, base: ExecutorConfig) -> int:
    from hermite_vla_ros.analysis.sweep import DEFAULT_STEPS, plot_sweep, print_sweep, \
        synthetic_sweep

    rows = synthetic_sweep(spec, base, args.strategies, args.steps or DEFAULT_STEPS,
                           seconds=args.seconds, latency_s=args.latency, seed=args.seed)
    title = (f"synthetic jumping-seam stream T={spec.T} W={spec.W} {spec.rate_hz:g} Hz, "
             f"{args.seconds:g} s, seed {args.seed}")
    if args.plot:
        plot_sweep({title: rows}, args.plot)
    if args.json:
        print_json({"setup": {"T": spec.T, "W": spec.W, "chunk_rate_hz": spec.rate_hz,
                              "seconds": args.seconds, "seed": args.seed}, "sweep": rows},
                   default=float)
        return 0
    print_sweep(rows, f"sweep on the {title}: windowed seam (k = blend length, / interior "
                      f"median) vs deviation from the un-blended path")
    if args.plot:
        print(f"wrote {args.plot}")
    return 0


def _seam_row(blend: str, r, k: int) -> dict:
    """Seam report of one chunk-rate run: rho, windowed metrics (window ``k`` ticks),
    deviation from the un-blended path."""
    from hermite_vla_ros.analysis.sweep import _stream_window

    rho, ms, mi = seam_ratio(r.positions, r.seams, r.running)
    w = _stream_window(r, k)
    dev = np.linalg.norm(r.positions - r.unblended, axis=-1)[r.running].reshape(-1)
    return {"blend": blend, "rho": rho, "seam_median_mm": ms * 1e3,
            "interior_median_mm": mi * 1e3,
            "windowed_rho": w["windowed_rho"], "noise_floor_rho": w["noise_floor_rho"],
            "window_jerk_rms_si": w["window_jerk_rms_si"], "window_k": k,
            "mean_deviation_mm": mean_deviation(r.positions, r.unblended, r.running) * 1e3,
            "rms_deviation_mm": float(np.sqrt(np.nanmean(dev ** 2)) * 1e3),
            "n_seams": r.executor.stats.seams}


def run(args: argparse.Namespace) -> int:
    try:
        spec, base = _setup(args)
        if args.sweep:
            if not args.seams:
                raise ValueError("--sweep needs --seams (the sweep runs at the chunk rate)")
            return _sweep(args, spec, base)
        rates = [0.0] if args.seams else args.rates
        cfgs = {(b, r): dataclasses.replace(base, blend=b, control_rate_hz=r)
                for b in args.strategies for r in rates}
        for (b, r), c in cfgs.items():
            c.control_rate(spec.rate_hz)  # validate before running anything
    except ValueError as exc:
        print(f"error: {exc}")
        return 2
    policy = FlatPolicy(seed=args.seed)
    load = _load_average()
    for cfg in list(cfgs.values())[:1]:  # warm-up (imports, caches) outside the timings
        run_stream(spec, cfg, 1.0, policy=policy, latency_s=args.latency)
    timing, seams = [], []
    for (blend, rate), cfg in cfgs.items():
        r = run_stream(spec, cfg, args.seconds, policy=policy, latency_s=args.latency)
        hz = r.executor.control_rate_hz
        st = r.executor.stats
        # a chunk after rest takes over at the next tick: its integration and plan are on it
        start = r.seams & ~np.concatenate([[False], r.running[:-1]])
        run_seam = r.seams & ~start
        timing.append({"blend": blend, "control_hz": hz, "ticks": int(r.tick_s.size),
                       "tick_p50_us": _us(r.tick_s, 0.5), "tick_p99_us": _us(r.tick_s, 0.99),
                       "tick_max_us": _us(r.tick_s, 1.0),
                       "seam_tick_p50_us": _us(r.tick_s[run_seam], 0.5),
                       "seam_tick_p99_us": _us(r.tick_s[run_seam], 0.99),
                       "start_seam_max_us": _us(r.tick_s[start], 1.0), "start_seams": int(start.sum()),
                       "submit_p50_us": _us(r.submit_s, 0.5),
                       "submit_p99_us": _us(r.submit_s, 0.99),
                       "cpu_tick_p50_us": _us(r.tick_cpu_s, 0.5),
                       "cpu_tick_p99_us": _us(r.tick_cpu_s, 0.99),
                       "cpu_seam_tick_p50_us": _us(r.tick_cpu_s[run_seam], 0.5),
                       "cpu_seam_tick_p99_us": _us(r.tick_cpu_s[run_seam], 0.99),
                       "cpu_submit_p50_us": _us(r.submit_cpu_s, 0.5),
                       "cpu_submit_p99_us": _us(r.submit_cpu_s, 0.99),
                       "after_p50_us": _us(r.after_s, 0.5), "after_p99_us": _us(r.after_s, 0.99),
                       "after_max_us": _us(r.after_s, 1.0),
                       "period_p99_us": _us(r.tick_s + r.after_s, 0.99),
                       "period_max_us": _us(r.tick_s + r.after_s, 1.0), "seams": st.seams,
                       "brake_ticks": int(r.braked.sum()),
                       "brake_tick_p50_us": _us(r.tick_s[r.braked], 0.5),
                       "brake_tick_p99_us": _us(r.tick_s[r.braked], 0.99),
                       "limit_hits": sum(st.limit_hits.values()),
                       "rejected": sum(st.rejections.values()), "watchdog_stops": st.watchdog_stops})
        if abs(hz - spec.rate_hz) < 1e-9:
            seams.append(_seam_row(blend, r, max(base.blend_steps, 1)))
    by_rate: dict[float, float] = {}
    for t in timing:
        if t["blend"] == "none":
            by_rate[t["control_hz"]] = t["tick_p50_us"]
    for t in timing:
        ref = by_rate.get(t["control_hz"])
        t["p50_vs_none"] = t["tick_p50_us"] / ref if ref else None
    header = {"T": spec.T, "W": spec.W, "chunk_rate_hz": spec.rate_hz, "arms": list(spec.arms),
              "seconds": args.seconds, "latency_s": args.latency, "seed": args.seed,
              "blend_steps": base.blend_steps, "load_average": load}
    if args.json:
        print_json({"setup": header, "timing": [] if args.seams else timing,
                    "seams": seams}, default=float)
        return 0
    print(f"chunk executor on a synthetic jumping-seam stream: T={spec.T} W={spec.W} "
          f"{spec.rate_hz:g} Hz, arms {list(spec.arms)}, {args.seconds:g} s per run, "
          f"latency {args.latency:g} s, blend_steps {base.blend_steps}; load average "
          f"{'/'.join(f'{x:.2f}' for x in load)} (1/5/15 min, at the start)")
    if not args.seams:
        print(f"\n{'strategy':<10} {'ctrl Hz':>7} {'ticks':>6} {'tick p50 us':>11} "
              f"{'p99 us':>8} {'max us':>8} {'vs none':>7} {'seam p50':>8} {'p99':>7} "
              f"{'submit p50':>10} {'p99':>7} {'seams':>5} {'limit':>5} {'start seam':>10}")
        for t in timing:
            ratio = f"{t['p50_vs_none']:.2f}x" if t["p50_vs_none"] else "-"
            print(f"{t['blend']:<10} {t['control_hz']:>7g} {t['ticks']:>6} "
                  f"{t['tick_p50_us']:>11.1f} {t['tick_p99_us']:>8.1f} {t['tick_max_us']:>8.1f} "
                  f"{ratio:>7} {t['seam_tick_p50_us']:>8.1f} {t['seam_tick_p99_us']:>7.1f} "
                  f"{t['submit_p50_us']:>10.1f} {t['submit_p99_us']:>7.1f} "
                  f"{t['seams']:>5} {t['limit_hits']:>5} {t['start_seam_max_us']:>10.1f}")
        print("seam p50 / p99: handovers while running; start seam: the largest tick that took a "
              "chunk over from rest (its integration and plan fall on that tick)")
        if args.wall_mm is not None:
            print(f"\nbraking before the +y wall {args.wall_mm:g} mm beyond the start pose")
            print(f"{'strategy':<10} {'ctrl Hz':>7} {'braking ticks':>13} {'p50 us':>8} "
                  f"{'p99 us':>8}")
            for t in timing:
                print(f"{t['blend']:<10} {t['control_hz']:>7g} {t['brake_ticks']:>13} "
                      f"{t['brake_tick_p50_us']:>8.1f} {t['brake_tick_p99_us']:>8.1f}")
        print("\nthe same as thread CPU time (time.thread_time: without the waits for a core "
              "that dominate wall-clock tails on a loaded machine)")
        print(f"{'strategy':<10} {'ctrl Hz':>7} {'tick p50 us':>11} {'p99 us':>8} "
              f"{'seam p50':>8} {'p99':>7} {'submit p50':>10} {'p99':>7}")
        for t in timing:
            print(f"{t['blend']:<10} {t['control_hz']:>7g} {t['cpu_tick_p50_us']:>11.1f} "
                  f"{t['cpu_tick_p99_us']:>8.1f} {t['cpu_seam_tick_p50_us']:>8.1f} "
                  f"{t['cpu_seam_tick_p99_us']:>7.1f} {t['cpu_submit_p50_us']:>10.1f} "
                  f"{t['cpu_submit_p99_us']:>7.1f}")
        print("\nafter_tick (work for later ticks once the command is out: chunk integration, "
              "the next seam's plan) and the whole period's compute (tick + after_tick), wall us")
        print(f"{'strategy':<10} {'ctrl Hz':>7} {'after p50':>9} {'p99':>7} {'max':>7} "
              f"{'tick+after p99':>14} {'max':>7}")
        for t in timing:
            print(f"{t['blend']:<10} {t['control_hz']:>7g} {t['after_p50_us']:>9.1f} "
                  f"{t['after_p99_us']:>7.1f} {t['after_max_us']:>7.1f} "
                  f"{t['period_p99_us']:>14.1f} {t['period_max_us']:>7.1f}")
    print(f"\nseams at the chunk rate ({spec.rate_hz:g} Hz): rho = median seam / median interior "
          f"step of the commanded translation deltas")
    print(f"windowed: largest step change within k = {base.blend_steps} ticks after each "
          f"handover / interior median (floor: the same before handovers), jerk RMS there")
    print(f"{'strategy':<10} {'rho':>6} {'seam mm':>8} {'interior mm':>11} {'win/int':>7} "
          f"{'floor':>6} {'win jerk':>8} {'mean dev mm':>11} {'RMS dev mm':>10} {'seams':>5}")
    for s in seams:
        print(f"{s['blend']:<10} {s['rho']:>6.2f} {s['seam_median_mm']:>8.3f} "
              f"{s['interior_median_mm']:>11.3f} {s['windowed_rho']:>7.2f} "
              f"{s['noise_floor_rho']:>6.2f} {s['window_jerk_rms_si']:>8.1f} "
              f"{s['mean_deviation_mm']:>11.3f} {s['rms_deviation_mm']:>10.3f} {s['n_seams']:>5}")
    return 0
