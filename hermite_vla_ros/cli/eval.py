"""``hermite-vla eval --checkpoint A [--checkpoint B ...] [--protocol sync|stack]``:
closed-loop evaluation on held-out scene seeds of the MuJoCo stand-in.

Per checkpoint: success rate with its Wilson 95 % interval, cumulative stage pass rates
(S1, S2, SR = success), the same per task (each episode's own task: the scene seed s does
driver.mujoco.tasks[s mod N], or --tasks), episode length, and from the recorded
bags (``hermite-vla analyze``) commanded and measured jerk RMS, SPARC and seam rho, jerk also
split by outcome. Printed as a table and written to ``<out>/eval.json`` + ``<out>/eval.md``
with every episode; ``--json`` prints only the JSON report on stdout (progress bars go to
stderr).

Protocols:
  sync   the paper's protocol, for comparing heads (no ROS): simulation paused while the
         policy runs, every chunk executed from step 0 for W steps, no seam blending, no
         limiter (targets outside the workspace box are clamped onto it and counted); one
         bag per checkpoint under <out>/bags/. --blend other than none is refused.
  stack  deployment: the real ROS stack as `hermite-vla stack` runs it (async inference,
         latency alignment, the configured seam strategy or --blend, the limiter); runs of
         consecutive seeds, bags and node logs under <out>/stack/.

Seeds: --seeds (e.g. 10000-10019 or 3,5,8; default from 10000 upward, disjoint from the
seeds `hermite-vla demos` uses), the first --episodes of them (default 20 per task, or all
given; consecutive seeds cycle through the tasks). --tasks a,b,c replaces driver.mujoco.tasks:
the same seeds with the list rotated keep every scene and give each another task.
--checkpoint expert evaluates the scripted expert on privileged simulator state (sync only):
a reference that should reach SR on every seed.

Latency (stack): every episode's inference latency (observation -> chunk, sim time; request
-> chunk, wall time; p50/p99) and chunk age at execution are read from its bag and printed
beside SR (docs/evaluation.md). --delay-ms injects a delay into every inference at the policy
node, counted in sim time, so a run's latency does not depend on the machine's load: '60'
(fixed), 'uniform:40:80' (low:high), 'normal:60:10' (mean:std, clipped at 0), seeded by
policy.seed; by default each chunk is published no earlier than the delay after its request
(policy.inject_delay_mode floor; 'add' adds it after inference). A comma-separated list
('0,50,100') runs one evaluation per delay under <out>/delay_<value>/ and prints SR, latency,
jerk and seam rho against delay (<out>/delay_sweep.json, .md, .png); --delay-sweep without
--delay-ms runs 0, then 1x, 2x and 4x the latency measured at 0. --rtc off|hard|guided sets
the policy node's real-time chunking for the run (policy.rtc).

--ray (sync only) runs every episode as a Ray task, one simulator per Ray worker, on the
cluster at --ray-address (default $RAY_ADDRESS; else a local instance, stopped afterwards);
the episodes are merged into the same report as a local run (same numbers for the same
seeds). Every worker needs the project installed and the checkpoint at the same path.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import time
from pathlib import Path

from hermite_vla_ros.config_schema import error_line
from hermite_vla_ros.cli.json_output import print_json

PROTOCOLS = ("sync", "stack")
DEFAULT_EPISODES = 20


def configure(parser: argparse.ArgumentParser) -> None:
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.description = __doc__.split("\n\n", 1)[1] if __doc__ else None
    parser.add_argument("--checkpoint", action="append", default=[],
                        help="checkpoint directory (repeat for several; 'expert' = the scripted "
                             "expert, sync only; default: the config's policy.checkpoint)")
    parser.add_argument("--config", default="config/franka_sim.yaml",
                        help="platform YAML with driver.backend: mujoco (default %(default)s)")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="sync",
                        help="sync (paused simulation, heads compared on their output) or stack "
                             "(the deployed ROS stack); default %(default)s")
    parser.add_argument("--seeds", default="",
                        help="held-out scene seeds: 'lo-hi' and/or comma-separated (default "
                             "10000 upward)")
    parser.add_argument("--episodes", type=int, default=None,
                        help=f"episodes per checkpoint: the first N seeds (default "
                             f"{DEFAULT_EPISODES}, or every seed of --seeds)")
    parser.add_argument("--tasks", default="",
                        help="comma-separated tasks replacing driver.mujoco.tasks, e.g. "
                             "open_pot,block_on_lid,block_in_pot (default: the config's)")
    parser.add_argument("--duration", type=float, default=None,
                        help="sim-time budget per episode, s (default run.episode_timeout_s)")
    parser.add_argument("--blend", default="",
                        help="seam strategy: sync accepts only 'none' (its default); stack "
                             "defaults to the config's executor.blend")
    parser.add_argument("--delay-ms", default="",
                        help="stack protocol: injected inference delay, ms of sim time: '60', "
                             "'uniform:40:80', 'normal:60:10', or a comma-separated list of "
                             "them (one evaluation each, printed as a sweep)")
    parser.add_argument("--rtc", default="",
                        help="stack protocol: real-time chunking, policy.rtc = off, hard or "
                             "guided (default: the config's)")
    parser.add_argument("--delay-sweep", action="store_true",
                        help="stack protocol: SR, jerk and seam rho against delay (table and "
                             "plot); without --delay-ms: 0, 1x, 2x, 4x the latency measured at 0")
    parser.add_argument("--jobs", type=int, default=1,
                        help="episodes (sync) or stack runs (stack, each on its own ROS domain) "
                             "in parallel processes (default 1)")
    parser.add_argument("--ray", action="store_true",
                        help="sync protocol: episodes as Ray tasks on a Ray cluster")
    parser.add_argument("--ray-address", default=None,
                        help="existing Ray cluster for --ray (default $RAY_ADDRESS; else a "
                             "local instance)")
    parser.add_argument("--out", default="",
                        help="report directory (default runs/eval/<protocol>_<UTC time>)")
    parser.add_argument("--json", action="store_true",
                        help="print only the JSON report on stdout")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _fail(message: object, code: int = 2) -> int:
    print(f"hermite-vla eval: error: {error_line(message)}", file=sys.stderr, flush=True)
    return code


def _commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=5, cwd=Path(__file__).resolve().parents[2])
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _select_seeds(args: argparse.Namespace, n_tasks: int = 1) -> list[int]:
    from hermite_vla_ros.evaluation.seeds import default_seeds, parse_seeds

    if args.episodes is not None and args.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
    if not args.seeds:
        return default_seeds(args.episodes or DEFAULT_EPISODES * n_tasks)
    seeds = parse_seeds(args.seeds)
    n = args.episodes or len(seeds)
    if n > len(seeds):
        raise ValueError(f"--episodes {n} needs {n} seeds; --seeds {args.seeds!r} gives "
                         f"{len(seeds)}")
    return seeds[:n]


def run(args: argparse.Namespace) -> int:
    from hermite_vla_ros.config import load_config, resolve_config_path
    from hermite_vla_ros.executor.seams.registry import names as blend_names

    try:
        path = str(resolve_config_path(args.config))
        cfg = load_config(path)
        tasks = tuple(t.strip() for t in args.tasks.split(",")) if args.tasks else ()
        if tasks:  # the config's own check of the names: known, at least one, no repeats
            try:
                dataclasses.replace(cfg.driver.mujoco, tasks=tasks)
            except ValueError as exc:
                return _fail(f"--tasks: {exc}")
        seeds = _select_seeds(args, len(tasks or cfg.driver.mujoco.tasks))
    except ValueError as exc:
        return _fail(exc)
    args.task_list = tasks
    if args.protocol == "sync" and args.blend not in ("", "none"):
        return _fail(f"--protocol sync executes every chunk as output, without seam blending; "
                     f"--blend {args.blend!r} is refused (use --blend none, or --protocol stack "
                     f"to evaluate a seam strategy)")
    if args.blend and args.blend not in blend_names():
        return _fail(f"--blend {args.blend!r}: must be one of {list(blend_names())}")
    if cfg.driver.backend != "mujoco":
        return _fail(f"eval runs the MuJoCo stand-in; {path} has driver.backend = "
                     f"{cfg.driver.backend!r} (use a *_sim config)")
    duration = args.duration if args.duration is not None else cfg.run.episode_timeout_s
    if not duration > 0:
        return _fail(f"--duration must be a positive number of seconds, got {duration}")
    if args.jobs < 1:
        return _fail(f"--jobs must be >= 1, got {args.jobs}")
    try:
        delays = _parse_delays(args.delay_ms)
    except ValueError as exc:
        return _fail(exc)
    from vla_contracts.action_prefix import RTC_SETTINGS

    if args.rtc and args.rtc not in RTC_SETTINGS:
        return _fail(f"--rtc {args.rtc!r}: must be one of {list(RTC_SETTINGS)}")
    if args.rtc and args.protocol != "stack":
        return _fail("--rtc sets the stack's policy node (use --protocol stack)")
    if (delays or args.delay_sweep) and args.protocol != "stack":
        return _fail("--delay-ms / --delay-sweep inject a delay at the stack's policy node; "
                     "the sync protocol pauses the simulation while the policy runs (use "
                     "--protocol stack)")
    if args.ray and args.protocol != "sync":
        return _fail("--ray runs the sync protocol only (the stack protocol launches ROS "
                     "stacks on this machine; use --jobs)")
    checkpoints = args.checkpoint or ([cfg.policy.checkpoint] if cfg.policy.checkpoint else [])
    if not checkpoints:
        return _fail(f"no --checkpoint given and {path} has no policy.checkpoint")
    from hermite_vla_ros.evaluation.sync_run import EXPERT

    if args.protocol == "stack" and EXPERT in checkpoints:
        return _fail("--checkpoint expert runs only under --protocol sync (the stack has no "
                     "expert node)")
    blend = "none" if args.protocol == "sync" else (args.blend or cfg.executor.blend)
    out = Path(args.out or Path("runs") / "eval" /
               f"{args.protocol}_{time.strftime('%Y%m%d_%H%M%S', time.gmtime())}")
    sweep = args.delay_sweep or len(delays) > 1
    if not sweep:
        runs_out = [out]
    elif delays:
        runs_out = [out / _delay_dir(d) for d in delays]
    else:  # --delay-sweep alone: delay 0, then delays only known once 0 has run: any of them
        from hermite_vla_ros.policy.delay import DelaySpec

        runs_out = [out / _delay_dir(DelaySpec(0.0))] + sorted(out.glob("delay_*"))
    taken = [t for o in runs_out for t in
             (_target(o, args.protocol, c, i) for i, c in enumerate(checkpoints)) if t.exists()]
    if sweep and (out / "delay_sweep.json").exists():
        taken.append(out / "delay_sweep.json")
    if taken:  # refused before any episode runs: the bag writer would refuse at the end
        return _fail(f"--out {out} already holds this evaluation's output ({taken[0]}); give "
                     "a new --out directory or remove that one")
    if sweep:
        return _sweep(args, path, cfg, seeds, duration, checkpoints, out, delays, blend)
    report = _run_one(args, path, cfg, seeds, duration, checkpoints, out, blend,
                      delays[0] if delays else None)
    if isinstance(report, int):
        return report
    if args.json:
        print_json(report, allow_nan=False)
    else:
        _print_report(report, out)
    return 0


def _run_one(args, path: str, cfg, seeds: list[int], duration: float, checkpoints: list[str],
             out: Path, blend: str, delay) -> dict | int:
    """Evaluate every checkpoint into ``out`` (one delay); the written report, or the exit
    code of a failure (already printed)."""
    tasks = args.task_list
    t0 = time.monotonic()
    try:
        ray_started = _start_ray(args) if args.ray else False
    except ImportError:
        return _fail("--ray needs Ray: pip install 'ray[serve]'")
    try:
        per = [(c, _evaluate(args, path, c, seeds, duration, out, i, delay))
               for i, c in enumerate(checkpoints)]
    except (ValueError, RuntimeError) as exc:  # ConfigError, CheckpointError, StackEvalError
        return _fail(exc, 1)
    finally:
        if ray_started:
            import ray

            ray.shutdown()
    from hermite_vla_ros.evaluation.report import build_report, write_report

    meta = {"protocol": args.protocol, "config": path, "seeds": seeds,
            "tasks": list(tasks or cfg.driver.mujoco.tasks), "duration_s": duration,
            "blend": blend, "jobs": args.jobs, "commit": _commit(),
            "wall_s": round(time.monotonic() - t0, 1), "out": str(out)}
    if args.ray:
        meta["ray"] = True
    if args.protocol == "stack":
        spec = delay if delay is not None else cfg.policy.delay_spec()
        meta.update(delay=spec.label, delay_ms=spec.mean_ms,
                    delay_mode=cfg.policy.inject_delay_mode, rtc=args.rtc or cfg.policy.rtc)
    report = build_report(meta, per)
    write_report(report, out)
    return report


def _print_report(report: dict, out: Path) -> None:
    from hermite_vla_ros.evaluation.report import markdown

    print(markdown(report).split("\n## ")[0].rstrip())
    print(f"\nreport: {out / 'eval.json'} and {out / 'eval.md'}")


def _parse_delays(text: str) -> list:
    """``--delay-ms`` -> DelaySpec list ([] = not given).

    Raises:
        ValueError: an item of another form (names it and the valid forms) or a repeated one.
    """
    from hermite_vla_ros.policy.delay import parse_delay

    if not text.strip():
        return []
    out = [parse_delay(item) for item in text.split(",")]
    labels = [d.label for d in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise ValueError(f"--delay-ms lists delays more than once: {dup}")
    return out


def _delay_dir(delay) -> str:
    """``delay_<label>`` with ':' and '.' replaced (a directory name)."""
    return "delay_" + delay.label.replace(":", "_").replace(".", "p")


def _sweep(args, path: str, cfg, seeds: list[int], duration: float, checkpoints: list[str],
           out: Path, delays: list, blend: str) -> int:
    """One evaluation per delay under ``out/delay_<label>/``, then the sweep table and plot
    (``--delay-sweep`` without ``--delay-ms``: 0, then multiples of the latency at 0)."""
    from hermite_vla_ros.evaluation.delay_sweep import (SWEEP_MULTIPLES, sweep_markdown,
                                                        sweep_rows, write_sweep)
    from hermite_vla_ros.policy.delay import DelaySpec

    todo = list(delays) or [DelaySpec(0.0)]
    runs: list[tuple[str, float, dict]] = []
    nominal = None
    while todo:
        d = todo.pop(0)
        sub = out / _delay_dir(d)
        if not args.json:
            print(f"[eval] injected delay {d.label} ms -> {sub}", file=sys.stderr, flush=True)
        report = _run_one(args, path, cfg, seeds, duration, checkpoints, sub, blend, d)
        if isinstance(report, int):
            return report
        runs.append((d.label, d.mean_ms, report))
        if not delays and nominal is None:  # --delay-sweep alone: multiples of the latency at 0
            lat = report["checkpoints"][0]["summary"].get("latency", {})
            nominal = (lat.get("latency_sim_ms") or {}).get("p50")
            if not nominal:
                return _fail("--delay-sweep: no latency measured at delay 0 (no chunk in the "
                             "bag); give --delay-ms explicitly", 1)
            todo = [DelaySpec(float(max(1, round(m * nominal)))) for m in SWEEP_MULTIPLES]
    rows = sweep_rows(runs)
    meta = {"protocol": "stack", "config": path, "seeds": seeds, "duration_s": duration,
            "blend": blend, "rtc": args.rtc or cfg.policy.rtc,
            "delay_mode": cfg.policy.inject_delay_mode,
            "nominal_latency_ms": nominal, "commit": _commit()}
    js, md, png = write_sweep(rows, meta, out)
    if args.json:
        print_json(json.loads(js.read_text()), allow_nan=False)
    else:
        print(sweep_markdown(rows).rstrip())
        print(f"\nsweep: {js}, {md} and {png}")
    return 0


def _evaluate(args, config: str, checkpoint: str, seeds: list[int], duration: float, out: Path,
              index: int, delay=None):
    from hermite_vla_ros.evaluation.sync_run import EXPERT, SyncJob, run_sync
    from hermite_vla_ros.policy.backend import resolve_checkpoint

    ckpt = checkpoint if checkpoint == EXPERT else str(resolve_checkpoint(checkpoint).resolve())
    target = _target(out, args.protocol, checkpoint, index)
    if args.protocol == "sync":
        from hermite_vla_ros.config import load_config

        steps = int(round(duration * load_config(config).chunk.rate_hz))
        if args.ray:
            from hermite_vla_ros.evaluation.ray_runner import run_sync_ray

            return run_sync_ray(SyncJob(config, ckpt, steps, args.task_list), seeds, target,
                                progress=not args.no_progress, label=checkpoint)
        return run_sync(SyncJob(config, ckpt, steps, args.task_list), seeds, target,
                        jobs=args.jobs, progress=not args.no_progress, label=checkpoint)
    from hermite_vla_ros.evaluation.stack_protocol import StackJob, run_stack_eval

    return run_stack_eval(StackJob(config, ckpt, duration, args.blend, args.task_list, delay,
                                   args.rtc), seeds,
                          target, jobs=args.jobs, progress=not args.no_progress, label=checkpoint)


def _target(out: Path, protocol: str, checkpoint: str, index: int) -> Path:
    """Where the ``index``-th checkpoint's episodes go under ``out``: the sync protocol's bag,
    or the stack protocol's run directory."""
    name = f"{index}_{Path(checkpoint).name}"
    return out / "bags" / f"{name}_sync" if protocol == "sync" else out / "stack" / name


def _start_ray(args: argparse.Namespace) -> bool:
    """Connect to (or start) Ray for --ray; True when a local instance was started here."""
    import os

    from policy_server.server.ray_fleet import start_ray

    local = not (args.ray_address or os.environ.get("RAY_ADDRESS"))
    start_ray(args.ray_address)
    return local
