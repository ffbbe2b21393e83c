"""``hermite-vla experiment``: the seeded comparison of the four heads, end to end.

Demonstrations (``hermite-vla demos``, DART noise injection) -> ``hermite-vla train`` of
``flow``, ``reg``, ``ch``, ``dh`` on the same data, budget and training seeds, plus reg's
lambda sweep and the K sweep at the first seed -> ``hermite-vla eval`` (``sync`` for every
run, ``stack`` for the first seed(s) when ``--stack-episodes > 0``) -> ``<results>.md`` and
``<results>.json``: the table per protocol with Mann-Whitney U tests of each variant against
flow on jerk and seam rho, the sweeps, the lambda = 0 paired control (reg without its
auxiliary loss must equal flow bit for bit), every command, the commit and the wall time.

Every stage is a ``hermite-vla`` subprocess logged under ``<out>/logs``; finished stages are
skipped, so the same command continues an interrupted run (training resumes from its newest
checkpoint). ``--device cuda`` trains on the GPU; evaluation stays on the CPU simulator.
``--dry-run`` prints the stages' commands and exits.
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import time
from pathlib import Path

__all__ = ["configure", "run", "spec_from_args"]


def _csv(kind):
    def parse(text: str):
        if text.strip().lower() == "none":
            return ()
        try:
            return tuple(kind(x) for x in text.split(",") if x.strip())
        except ValueError as exc:
            raise argparse.ArgumentTypeError(f"expected comma-separated {kind.__name__}s or "
                                             f"'none', got {text!r}") from exc
    return parse


def configure(parser: argparse.ArgumentParser) -> None:
    from hermite_vla_ros.experiment.plan import ExperimentSpec as D

    d = D()
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = __doc__.split("\n\n", 1)[1] if __doc__ else None
    a = parser.add_argument
    a("--config", default=d.config, help="platform YAML (default %(default)s)")
    a("--out", default=d.out, help="working directory (default %(default)s)")
    a("--results", default="docs/results",
      help="results path without suffix: writes .md and .json (default %(default)s)")
    a("--demos", type=int, default=d.demos, help="demonstrations (default %(default)s)")
    a("--demo-seed", type=int, default=d.demo_seed, help="first demo scene seed")
    a("--dart-noise", type=float, default=d.dart_noise, help="DART noise std, m (default "
                                                              "%(default)s)")
    a("--no-human", dest="human", action="store_false",
      help="no teleoperation-like variability in the demonstrations")
    a("--observation", choices=["state", "images"], default=d.observation)
    a("--variants", type=_csv(str), default=d.variants, help="comma-separated, flow first")
    a("--seeds", type=_csv(int), default=d.seeds, help="training seeds (default 0,1,2)")
    a("--steps", type=int, default=d.steps)
    a("--batch-size", type=int, default=d.batch_size)
    a("--lr", type=float, default=d.lr)
    a("--d-model", type=int, default=d.d_model)
    a("--expert-layers", type=int, default=d.expert_layers)
    a("--lambdas", type=_csv(float), default=d.lambdas, help="reg lambda sweep ('none': off)")
    a("--ks", type=_csv(int), default=d.ks, help="K sweep ('none': off)")
    a("--k-variant", choices=["reg", "ch", "dh"], default=d.k_variant)
    a("--eval-seeds", default=d.eval_seeds, help="held-out scene seeds (eval --seeds syntax)")
    a("--duration", type=float, default=d.duration, help="sim s per episode")
    a("--stack-episodes", type=int, default=d.stack_episodes,
      help="stack-protocol episodes per run (0: no stack protocol)")
    a("--stack-train-seeds", type=int, default=d.stack_train_seeds,
      help="stack protocol for the first N training seeds of each variant")
    a("--jobs", type=int, default=d.jobs, help="eval --jobs")
    a("--parallel", type=int, default=d.parallel,
      help="stages of one kind (training runs, evaluations) run at a time (default 1)")
    a("--device", default=d.device, help="train --device (cpu or cuda)")
    a("--num-threads", type=int, default=d.num_threads, help="torch threads per stage")
    a("--notes", default="", help="Markdown file appended after the verdicts")
    a("--dry-run", action="store_true", help="print the stages and exit")
    a("--no-progress", action="store_true", help="no progress bar")


def spec_from_args(args: argparse.Namespace):
    from hermite_vla_ros.experiment.plan import ExperimentSpec

    return ExperimentSpec(
        config=args.config, out=args.out, demos=args.demos, demo_seed=args.demo_seed,
        dart_noise=args.dart_noise, human=args.human, observation=args.observation,
        variants=tuple(args.variants), seeds=tuple(args.seeds), steps=args.steps,
        batch_size=args.batch_size, lr=args.lr, d_model=args.d_model,
        expert_layers=args.expert_layers, lambdas=tuple(args.lambdas), ks=tuple(args.ks),
        k_variant=args.k_variant, eval_seeds=args.eval_seeds, duration=args.duration,
        stack_episodes=args.stack_episodes, stack_train_seeds=args.stack_train_seeds,
        jobs=args.jobs, parallel=args.parallel, device=args.device, num_threads=args.num_threads)


def _git(*cmd: str) -> str:
    try:
        out = subprocess.run(["git", *cmd], capture_output=True, text=True, timeout=10,
                             cwd=Path(__file__).resolve().parents[2])
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip()


def _k_note(config: str, ks: tuple[int, ...]) -> str:
    from hermite_vla_ros.config import load_config
    from policy_server.hermite import knot_grid

    T = load_config(config).chunk.T
    parts = [f"K={k}: {'identifiable' if knot_grid(T, k).identifiable else 'NOT identifiable (rank deficient)'}"
             for k in ks]
    return f"K sweep at T={T}: " + ", ".join(parts) + "."


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.config import ConfigError, load_config
    from hermite_vla_ros.experiment.collect import collect
    from hermite_vla_ros.experiment.plan import build_plan
    from hermite_vla_ros.experiment.results_md import markdown
    from hermite_vla_ros.experiment.runner import StageError, run_stages

    t0 = time.monotonic()
    try:
        spec = spec_from_args(args)
        cfg = load_config(spec.config)
    except (ConfigError, ValueError) as exc:
        print(f"hermite-vla experiment: error: {exc}", file=sys.stderr)
        return 2
    default_lambda, default_k = cfg.model.lambda_hermite, cfg.chunk.K
    stages = build_plan(spec, default_lambda, default_k)
    if args.dry_run:
        for st in stages:
            print(st.command())
        return 0
    try:
        records = run_stages(stages, spec.out, spec.num_threads, not args.no_progress,
                             spec.parallel)
    except StageError as exc:
        print(f"hermite-vla experiment: error: {exc}", file=sys.stderr)
        return 1
    stage_wall = sum(r.get("wall_s", 0.0) for r in records)
    ran = sum(r.get("wall_s", 0.0) for r in records if not r["skipped"])
    meta = {"commit": _git("rev-parse", "--short=12", "HEAD"),
            "dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
            "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "wall_s": round(stage_wall + (time.monotonic() - t0 - ran), 1),
            "stages_wall_s": round(stage_wall, 1),
            "machine": f"{platform.machine()}, {__import__('os').cpu_count()} CPU(s), "
                       f"device {spec.device}"}
    res = collect(spec, stages, records, meta, default_lambda, default_k)
    notes = _k_note(spec.config, spec.ks) if spec.ks else ""
    if args.notes:
        notes += "\n\n" + Path(args.notes).read_text()
    res["notes"] = notes
    base = Path(args.results)
    base.parent.mkdir(parents=True, exist_ok=True)
    base.with_suffix(".json").write_text(json.dumps(res, indent=1, allow_nan=False) + "\n")
    base.with_suffix(".md").write_text(markdown(res, notes))
    print(f"results: {base.with_suffix('.md')} and {base.with_suffix('.json')} "
          f"({meta['wall_s']:.0f} s)")
    return 0
