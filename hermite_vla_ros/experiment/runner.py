"""Run the plan's stages as ``hermite-vla`` subprocesses, resumably.

A stage whose record ``<out>/stages/<name>.json`` exists with the same command is skipped
(a record of another command, e.g. after changing ``--steps``, is redone). Otherwise its output
directory is cleared (a half-written demos or eval directory is not trusted) and the command
runs with its stdout / stderr in ``<out>/logs/<name>.log``; a training stage interrupted
after writing training checkpoints (same command) resumes from the newest complete one
(``train --resume``) instead. On success the
record (command, exit status, wall time, UTC end time) is written; on failure the runner stops
with an error that names the stage and its log.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

from tqdm import tqdm

from hermite_vla_ros.experiment.plan import Stage

__all__ = ["StageError", "record_path", "run_stages", "read_record"]


class StageError(RuntimeError):
    """A stage's command failed."""


def record_path(out: str | Path, stage: Stage) -> Path:
    return Path(out) / "stages" / f"{stage.name}.json"


def read_record(out: str | Path, stage: Stage) -> dict | None:
    """The stage's record, or None when it has not finished with this command."""
    p = record_path(out, stage)
    rec = json.loads(p.read_text()) if p.is_file() else None
    return rec if rec is not None and rec.get("command") == stage.command() else None


STARTED = ".stage_command"  # in a stage's output directory: the command that writes it


def _resume_point(stage: Stage) -> Path | None:
    """The newest complete training checkpoint of an interrupted run of this very command."""
    started = Path(stage.output) / STARTED
    if not started.is_file() or started.read_text() != stage.command():
        return None
    ckpts = sorted((Path(stage.output) / "checkpoints").glob("step_*"))
    done = [c for c in ckpts if all((c / f).is_file() for f in (
        "model.safetensors", "train_state.json", "train_state.safetensors"))]
    return done[-1] if done else None


def _env(num_threads: int) -> dict[str, str]:
    env = dict(os.environ)
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        env[var] = str(num_threads)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def _run_one(stage: Stage, out: Path, num_threads: int) -> dict:
    """Run one stage (or read its record back); returns the record with ``skipped``."""
    rec = read_record(out, stage)
    if rec is not None:
        return {**rec, "skipped": True}
    record_path(out, stage).unlink(missing_ok=True)  # a record of another command
    argv = list(stage.argv)
    resume = _resume_point(stage) if stage.kind == "train" else None
    if resume is not None:
        argv += ["--resume", str(resume)]
    elif Path(stage.output).exists():
        shutil.rmtree(stage.output)
    Path(stage.output).mkdir(parents=True, exist_ok=True)
    (Path(stage.output) / STARTED).write_text(stage.command())
    log = out / "logs" / f"{stage.name}.log"
    t0 = time.monotonic()
    with open(log, "w") as f:
        f.write(f"$ hermite-vla {' '.join(argv)}\n")
        f.flush()
        rc = subprocess.call([sys.executable, "-m", "hermite_vla_ros.cli.main", *argv],
                             stdout=f, stderr=subprocess.STDOUT, env=_env(num_threads))
    wall = time.monotonic() - t0
    if rc != 0:
        raise StageError(f"stage {stage.name} failed (exit {rc}) after {wall:.0f} s: "
                         f"{stage.command()}; see {log}")
    rec = {"name": stage.name, "kind": stage.kind, "command": stage.command(),
           "resumed_from": str(resume) if resume else None, "rc": rc,
           "wall_s": round(wall, 1), "info": stage.info,
           "finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
    record_path(out, stage).write_text(json.dumps(rec, indent=1) + "\n")
    return {**rec, "skipped": False}


def run_stages(stages: list[Stage], out: str | Path, num_threads: int = 1,
               progress: bool = True, parallel: int = 1) -> list[dict]:
    """Run every unfinished stage; returns every stage's record (finished ones read back,
    ``skipped`` true), in plan order.

    Args:
        parallel: stages of the same kind run up to this many at a time (demos, then the
            training runs, then the evaluations: each kind only needs the kinds before it).

    Raises:
        StageError: a command exited non-zero (names the stage, the command and its log).
    """
    if parallel < 1:
        raise ValueError(f"parallel must be >= 1, got {parallel}")
    out = Path(out)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    (out / "stages").mkdir(parents=True, exist_ok=True)
    records: dict[str, dict] = {}
    waves = [[st for st in stages if st.kind == k] for k in dict.fromkeys(s.kind for s in stages)]
    with tqdm(total=len(stages), desc="experiment", unit="stage", file=sys.stderr,
              disable=not progress) as bar, ThreadPoolExecutor(parallel) as pool:
        for wave in waves:
            futures = {pool.submit(_run_one, st, out, num_threads): st for st in wave}
            for fut in as_completed(futures):
                rec = fut.result()  # StageError propagates (the pool finishes running ones)
                records[rec["name"]] = rec
                bar.set_postfix_str(rec["name"], refresh=False)
                bar.update()
    return [records[st.name] for st in stages]
