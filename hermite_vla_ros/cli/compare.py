"""``hermite-vla bag compare BAG_A BAG_B ... [--arm NAME] [--json] [--out DIR]``.

The same metrics as ``analyze`` side by side, ratios to the first bag, and two-sided
Mann-Whitney U tests on per-episode jerk RMS and on seam steps (each bag against the first).
``--out`` writes a CDF of per-episode jerk RMS for all bags.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from vla_contracts.bags.source import BagError
from hermite_vla_ros.cli.json_output import print_json


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bags", nargs="+", help="two or more bags; the first is the baseline")
    parser.add_argument("--arm", default=None, help="arm prefix (default: first in each bag)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--out", default=None, help="directory for the jerk-RMS CDF plot")
    parser.add_argument("--window", type=int, default=None, metavar="TICKS",
                        help="window of the windowed seam metrics for every bag (ticks; "
                             "default: the executor's default blend_steps in ticks)")


def _cell(v) -> str:
    if v is None:
        return "n/a"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def _print_rows(title: str, rows: list[dict], n: int) -> None:
    print(f"\n{title}")
    print(f"  {'metric':26s}" + "".join(f"{'bag ' + str(i):>24s}" for i in range(n)))
    for r in rows:
        cells = [f"{_cell(v)}" + ("" if i == 0 else f" (x{_cell(q)})")
                 for i, (v, q) in enumerate(zip(r["values"], r["ratios"]))]
        print(f"  {r['metric']:26s}" + "".join(f"{c:>24s}" for c in cells))


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.analysis.compare import compare_bags

    if len(args.bags) < 2:
        print(f"error: compare needs at least 2 bags, got {len(args.bags)}")
        return 2
    try:
        result, analyses = compare_bags(args.bags, args.arm, args.window)
    except (BagError, ValueError) as exc:
        print(f"error: {exc}")
        return 2
    if args.out:
        from hermite_vla_ros.analysis.plots import cdf_plot

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        cdf_plot({f"{i}: {a.metrics['strategy']}": [e["jerk_si"]["rms"]
                                                     for e in a.metrics["episodes"]]
                  for i, a in enumerate(analyses)}, out / "jerk_rms_cdf.png")
        (out / "compare.json").write_text(json.dumps(result, indent=1))
    if args.json:
        print_json(result)
        return 0
    for i, b in enumerate(result["bags"]):
        print(f"bag {i}: {b['bag']} (arm {b['arm']}, strategy {b['strategy']})"
              + ("  [truncated]" if b["truncated"] else ""))
    n = len(result["bags"])
    _print_rows("commanded translation (ratio to bag 0)", result["rows"], n)
    if result["measured_rows"]:
        _print_rows("measured translation (ratio to bag 0)", result["measured_rows"], n)
    print(f"\n{result['test']}")
    for t in result["tests"]:
        j, s = t["episode_jerk_rms"], t["seam_steps"]
        print(f"  {t['other']} vs {t['baseline']}: episode jerk RMS U={_cell(j['u'])} "
              f"p={_cell(j['p'])} (n={j['n_a']},{j['n_b']}); seam steps U={_cell(s['u'])} "
              f"p={_cell(s['p'])} (n={s['n_a']},{s['n_b']})")
    return 0
