"""The deployment evaluation protocol: the real ROS stack, as ``hermite-vla stack`` runs it.

Driver (MuJoCo stand-in, lock-step ``/clock``), policy, executor and recorder run as
processes (:func:`hermite_vla_ros.stack.launcher.run_stack`): asynchronous inference, latency
alignment, the configured seam strategy and limiter, one bag per stack run. Consecutive seeds
go into one stack run (a batch); ``jobs > 1`` runs batches in parallel processes, each on its
own free ROS domain (:func:`hermite_vla_ros.stack.domain.find_free_domain`).

Scene seeds: the stand-in driver uses ``driver.mujoco.seed`` for the reset at connect and
``seed + n`` for the n-th ``/driver/reset_episode`` after it, so a batch whose first scene
seed is ``s`` runs a copy of the platform YAML with ``driver.mujoco.seed = s - 1``
(:func:`stack_base_seed`; the copy also carries ``--blend``, ``--tasks``, ``--delay-ms``
(``policy.inject_delay_*``) and ``--rtc`` when given).
Each episode's task is the one its scene seed draws (``driver.mujoco.tasks``,
:func:`robot_drivers.mujoco_sim.tasks.task_for_seed`); the instruction the runner published
must be that task's. Every episode also gets its inference latency and chunk age from the
bag (:func:`~.latency.episode_latency`).
"""
from __future__ import annotations

import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import yaml
from tqdm import tqdm

from hermite_vla_ros.config import load_config, resolve_config_path
from hermite_vla_ros.evaluation.bag_metrics import episode_metrics
from hermite_vla_ros.evaluation.latency import episode_latency
from vla_contracts.bags.source import ReadNotes
from hermite_vla_ros.evaluation.summary import EpisodeResult
from hermite_vla_ros.policy.delay import DelaySpec

__all__ = ["StackEvalError", "StackJob", "stack_base_seed", "derived_config", "batches",
           "run_stack_eval"]


class StackEvalError(RuntimeError):
    """A stack run failed (its error and log directory are named)."""


@dataclass(frozen=True)
class StackJob:
    """What to evaluate through the stack.

    Attributes:
        config: platform YAML (``driver.backend: mujoco``).
        checkpoint: checkpoint directory (policy.backend local).
        duration_s: sim-time budget per episode, s.
        blend: seam strategy override ("" = the config's ``executor.blend``).
        tasks: ``driver.mujoco.tasks`` override (() = the config's).
        delay: injected inference delay (None = the config's ``policy.inject_delay_*``).
        rtc: real-time chunking override, ``policy.rtc`` ("" = the config's).
    """

    config: str
    checkpoint: str
    duration_s: float
    blend: str = ""
    tasks: tuple[str, ...] = ()
    delay: DelaySpec | None = None
    rtc: str = ""


def stack_base_seed(first_seed: int) -> int:
    """``driver.mujoco.seed`` that makes a stack run's episode 0 use scene ``first_seed``.

    Raises:
        ValueError: ``first_seed < 1`` (the connect-time reset would need seed -1).
    """
    if first_seed < 1:
        raise ValueError(f"the stack protocol needs scene seeds >= 1 (the driver's connect-time "
                         f"reset takes seed - 1), got {first_seed}")
    return int(first_seed) - 1


def derived_config(base: str | Path, out: str | Path, first_seed: int, blend: str = "",
                   tasks: tuple[str, ...] = (), delay: DelaySpec | None = None,
                   rtc: str = "") -> Path:
    """Write a copy of the platform YAML ``base`` to ``out`` with ``driver.mujoco.seed`` set
    for ``first_seed`` and, if given, ``executor.blend``, ``driver.mujoco.tasks``, the
    injected delay (``policy.inject_delay_ms`` / ``_dist`` / ``_spread_ms``) and
    ``policy.rtc``; checked with ``load_config``.

    Raises:
        ConfigError: the result is not a valid config (e.g. an unknown ``blend``; the message
            lists the valid ones).
    """
    doc = yaml.safe_load(resolve_config_path(base).read_text())
    params = doc["/**"]["ros__parameters"]
    mujoco = params.setdefault("driver", {}).setdefault("mujoco", {})
    mujoco["seed"] = stack_base_seed(first_seed)
    if tasks:
        mujoco["tasks"] = list(tasks)
    if blend:
        params.setdefault("executor", {})["blend"] = blend
    if delay is not None:
        params.setdefault("policy", {}).update(delay.params())
    if rtc:
        params.setdefault("policy", {})["rtc"] = rtc
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    load_config(out)
    return out


def batches(seeds: list[int], jobs: int) -> list[list[int]]:
    """Split ``seeds`` into runs of consecutive seeds, then (``jobs > 1``) cut the longest
    runs until there are at least ``jobs`` batches or every batch is one seed."""
    out: list[list[int]] = []
    for s in seeds:
        if out and s == out[-1][-1] + 1:
            out[-1].append(s)
        else:
            out.append([s])
    while len(out) < jobs and max(len(b) for b in out) > 1:
        i = max(range(len(out)), key=lambda k: len(out[k]))
        b = out.pop(i)
        out[i:i] = [b[:len(b) // 2], b[len(b) // 2:]]
    return out


def _run_batch(job: StackJob, seeds: list[int], work: str, domain_id: int | None,
               bar: tqdm | None = None) -> list[EpisodeResult]:
    """One stack run over consecutive ``seeds``; results with analyze's metrics of its bag."""
    from hermite_vla_ros.stack.launcher import StackOptions, preflight, run_stack

    work_dir = Path(work)
    name = f"seeds_{seeds[0]}-{seeds[-1]}"
    path = derived_config(job.config, work_dir / f"{name}.yaml", seeds[0], job.blend, job.tasks,
                          job.delay, job.rtc)
    cfg = load_config(path)
    opts = StackOptions(config_path=str(path), episodes=len(seeds), duration_s=job.duration_s,
                        bag=str(work_dir / f"{name}_bag"), log_dir=str(work_dir / f"{name}_logs"),
                        checkpoint=job.checkpoint, stop_on_success=True, domain_id=domain_id)
    preflight(cfg, opts)

    def log(line: str) -> None:
        if bar is not None and line.startswith("[stack] episode "):
            bar.update()
        if "error" in line:
            print(line, file=sys.stderr, flush=True)

    result = run_stack(cfg, opts, log=log)
    if result.error or len(result.episodes) != len(seeds):
        raise StackEvalError(f"stack run for seeds {seeds[0]}..{seeds[-1]} failed: "
                             f"{result.error or f'{len(result.episodes)} of {len(seeds)} episodes'}"
                             f" (logs in {opts.log_dir})")
    from robot_drivers.mujoco_sim.tasks import task_for_seed

    metrics = episode_metrics(result.bag, cfg.chunk.arms[0])
    read = ReadNotes()
    latency = episode_latency(result.bag, read)
    for line in read.messages:  # damage or unpaired /episode events: said, not hidden
        print(f"[eval] {result.bag}: {line}", file=sys.stderr, flush=True)
    out = []
    for seed, rec in zip(seeds, result.episodes):
        task = task_for_seed(cfg.driver.mujoco.tasks, seed)
        if rec.instruction != task.instruction and not cfg.run.instruction:
            raise StackEvalError(f"episode of seed {seed}: the stack published instruction "
                                 f"{rec.instruction!r}, its task {task.name!r} reads "
                                 f"{task.instruction!r} (logs in {opts.log_dir})")
        m = metrics.get(rec.index, {})
        out.append(EpisodeResult(
            seed=seed, success=rec.success, stages=rec.stages, n_stages=rec.n_stages,
            length_s=rec.duration_s, chunks=rec.chunks, reason=rec.reason,
            jerk_rms_cmd=m.get("jerk_rms_cmd"), jerk_rms_meas=m.get("jerk_rms_meas"),
            sparc=m.get("sparc"), rho=m.get("rho"), bag=str(result.bag), bag_episode=rec.index,
            task=task.name, extra={"live_seam_rho": rec.seam_rho().get(cfg.chunk.arms[0])},
            latency=latency.get(rec.index, {})))
    return out


def run_stack_eval(job: StackJob, seeds: list[int], work_dir: str | Path, jobs: int = 1,
                   progress: bool = True, label: str = "",
                   domain_id: int | None = None) -> list[EpisodeResult]:
    """Evaluate ``job`` on ``seeds`` through the stack; results in seed order.

    Args:
        work_dir: where the derived configs, bags and node logs go.
        jobs: stack runs in parallel (each a process on its own free ROS domain).
        domain_id: ROS domain of a single batch (None = the environment's / probed free ones).

    Raises:
        StackEvalError: a stack run failed; ValueError / ConfigError: bad config, checkpoint,
            seeds or ``jobs``.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    cfg = load_config(job.config)
    if cfg.driver.backend != "mujoco":
        raise ValueError(f"the stack protocol evaluates on the MuJoCo stand-in; {job.config} "
                         f"has driver.backend = {cfg.driver.backend!r} (use a *_sim config)")
    for s in seeds:
        stack_base_seed(s)
    groups = batches(list(seeds), jobs)
    bar = tqdm(total=len(seeds), desc=label or Path(job.checkpoint).name, unit="ep",
               file=sys.stderr, disable=not progress)
    results: dict[int, list[EpisodeResult]] = {}
    try:
        if jobs == 1 or len(groups) == 1:
            for i, g in enumerate(groups):
                results[i] = _run_batch(job, g, str(work_dir), domain_id, bar)
        else:
            from hermite_vla_ros.stack.domain import find_free_domain, release_domain

            domains: list[int] = []
            try:
                for _ in groups:
                    domains.append(find_free_domain(exclude=tuple(domains)))
                with ProcessPoolExecutor(min(jobs, len(groups)),
                                         mp_context=mp.get_context("spawn")) as pool:
                    futures = {pool.submit(_run_batch, job, g, str(work_dir), d): i
                               for i, (g, d) in enumerate(zip(groups, domains))}
                    for f in as_completed(futures):
                        results[futures[f]] = f.result()
                        bar.update(len(groups[futures[f]]))
            finally:
                for d in domains:
                    release_domain(d)
    finally:
        bar.close()
    return [r for i in sorted(results) for r in results[i]]
