#!/usr/bin/env python3
"""The seam trade-off figure of docs/executor.md (docs/seam_sweep.png) and its rows
(docs/seam_sweep.json).

Two panels, every seam strategy over ``--steps`` blend_steps (``replay --sweep``):
- the shipped stack bag ``bags/sample_none`` (recorded with ``none``: its chunks arrive just
  before each horizon end, so ``centred`` falls back to ``ruckig`` there);
- a recorded executor stream with larger chunk disagreement, recorded with the default seam
  strategy (so its chunks are requested as the default requests them):
  ``hermite_vla_ros.analysis.sim_record.record_bag(out/sim_<blend>, <blend>, T=50, W=20,
  duration_s=30, seed=1)``.

Usage: .venv/bin/python scripts/seam_sweep_plot.py [--out docs] [--steps 4 5 6 8]
"""
from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from hermite_vla_ros.analysis.sim_record import record_bag
from hermite_vla_ros.analysis.sweep import plot_sweep, print_sweep, replay_sweep
from hermite_vla_ros.config import load_config
from hermite_vla_ros.executor.config import ExecutorConfig
from hermite_vla_ros.executor.seams import registry

ROOT = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default=str(ROOT / "docs"))
    ap.add_argument("--steps", type=int, nargs="+", default=[4, 5, 6, 8])
    args = ap.parse_args()
    default = ExecutorConfig().blend
    sim = ROOT / "out" / f"sim_{default}"
    shutil.rmtree(sim, ignore_errors=True)
    record_bag(sim, default, T=50, W=20, duration_s=30.0, seed=1)
    stack_bag = ROOT / "bags" / "sample_none"
    stack_cfg = load_config(str(ROOT / "bags" / "sample_none.config.yaml")).executor
    names = list(registry.names())
    panels = {
        "stack bag bags/sample_none (recorded with none)":
            replay_sweep(stack_bag, names, args.steps, config=stack_cfg),
        f"sim stream recorded with {default} (T=50 W=20, seed 1)":
            replay_sweep(sim, names, args.steps),
    }
    for title, rows in panels.items():
        print_sweep(rows, title)
    out = Path(args.out)
    plot_sweep(panels, out / "seam_sweep.png")
    (out / "seam_sweep.json").write_text(json.dumps(panels, indent=1, default=float))
    print(f"wrote {out / 'seam_sweep.png'} and {out / 'seam_sweep.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
