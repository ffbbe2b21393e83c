"""Run the sync protocol for one checkpoint over many seeds, optionally in parallel processes,
write the episodes' bag and score them (:class:`~.summary.EpisodeResult` rows).

``EXPERT`` in place of a checkpoint path evaluates the scripted expert (privileged object
poses): the protocol's own reference, it must reach SR on seeds it can solve.
"""
from __future__ import annotations

import dataclasses
import multiprocessing as mp
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hermite_vla_ros.analysis.bag_synth import write_bag
from hermite_vla_ros.config import StackConfig, load_config
from hermite_vla_ros.evaluation.bag_metrics import episode_metrics
from hermite_vla_ros.evaluation.summary import EpisodeResult
from hermite_vla_ros.evaluation.sync_protocol import SyncEpisode, recording, run_sync_episode

__all__ = ["EXPERT", "SyncJob", "run_sync", "score_episodes", "make_source"]

EXPERT = "expert"


@dataclass(frozen=True)
class SyncJob:
    """What to evaluate and how.

    Attributes:
        config: platform YAML (driver, chunk layout, camera map, policy seed / threads).
        checkpoint: checkpoint directory, or :data:`EXPERT`.
        max_steps: control steps per episode before it counts as a failure.
        tasks: replaces ``driver.mujoco.tasks`` (() = the config's).
    """

    config: str
    checkpoint: str
    max_steps: int
    tasks: tuple[str, ...] = ()


def make_source(cfg: StackConfig, checkpoint: str):
    """The chunk source of ``checkpoint`` (a ``PolicySource`` loaded as policy_node loads it,
    local backend) or of the scripted expert (:data:`EXPERT`)."""
    from hermite_vla_ros.evaluation.sources import ExpertSource, PolicySource

    if checkpoint == EXPERT:
        return ExpertSource(cfg.chunk)
    from hermite_vla_ros.policy.backend import create_policy

    pol = dataclasses.replace(cfg.policy, backend="local", checkpoint=checkpoint)
    policy, _ = create_policy(dataclasses.replace(cfg, policy=pol))
    return PolicySource(policy, cfg.chunk, cfg.policy.camera_source)


def _driver(cfg: StackConfig, cameras: bool, tasks: tuple[str, ...] = ()):
    """A connected lock-step stand-in; cameras render on demand (at every chunk query);
    ``tasks`` replaces ``driver.mujoco.tasks`` when given."""
    from robot_drivers.registry import create_driver

    mj = cfg.driver.mujoco
    mj = dataclasses.replace(mj, clock="lockstep", cameras=mj.cameras if cameras else (),
                             camera_hz=max(mj.camera_hz, mj.control_hz),
                             tasks=tuple(tasks) or mj.tasks)
    driver = create_driver(dataclasses.replace(cfg.driver, mujoco=mj), cfg.chunk.arms)
    driver.connect()
    return driver


_WORKER: dict = {}


def _init(job: SyncJob) -> None:
    cfg = load_config(job.config)
    if cfg.driver.backend != "mujoco":
        raise ValueError(f"the sync protocol runs the MuJoCo stand-in; {job.config} has "
                         f"driver.backend = {cfg.driver.backend!r} (use a *_sim config)")
    import torch

    # the same thread count in every worker (local, --jobs, Ray): float results then agree
    torch.set_num_threads(cfg.policy.torch_threads or 1)
    source = make_source(cfg, job.checkpoint)
    _WORKER.update(job=job, source=source,
                   driver=_driver(cfg, source.needs_cameras, job.tasks))


def _episode(seed: int) -> SyncEpisode:
    return run_sync_episode(_WORKER["driver"], _WORKER["source"], int(seed),
                            _WORKER["job"].max_steps)


def run_sync(job: SyncJob, seeds: list[int], bag: str | Path, jobs: int = 1,
             progress: bool = True, label: str = "") -> list[EpisodeResult]:
    """Evaluate ``job`` on ``seeds`` (one episode each), write them to the bag ``bag`` and
    return their results, in seed order, with analyze's metrics of that bag.

    Args:
        jobs: worker processes (1 = in this process); each loads its own policy and
            simulator and runs with ``policy.torch_threads`` threads (1 when 0).
        progress: show a progress bar over episodes on stderr.

    Raises:
        ValueError: a bad config or checkpoint, or ``jobs < 1``.
    """
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    bar = tqdm(total=len(seeds), desc=label or Path(job.checkpoint).name, unit="ep",
               file=sys.stderr, disable=not progress)
    episodes: list[SyncEpisode] = []
    try:
        if jobs == 1 or len(seeds) == 1:
            _init(job)
            try:
                for s in seeds:
                    episodes.append(_episode(s))
                    bar.update()
            finally:
                _WORKER.pop("driver").close()
        else:
            with ProcessPoolExecutor(min(jobs, len(seeds)), mp_context=mp.get_context("spawn"),
                                     initializer=_init, initargs=(job,)) as pool:
                for ep in pool.map(_episode, seeds):
                    episodes.append(ep)
                    bar.update()
    finally:
        bar.close()
    return score_episodes(job, episodes, bag)


def score_episodes(job: SyncJob, episodes: list[SyncEpisode],
                   bag: str | Path) -> list[EpisodeResult]:
    """Write ``episodes`` (in seed order) to the bag ``bag`` and score them with analyze's
    metrics of that bag: the merge step shared by local and Ray runs
    (:mod:`~.ray_runner`)."""
    cfg = load_config(job.config)
    write_bag(bag, recording(episodes, cfg.chunk.arms[0]))
    metrics = episode_metrics(bag, cfg.chunk.arms[0])
    results = []
    for i, ep in enumerate(episodes):
        m = metrics.get(i, {})
        results.append(EpisodeResult(
            seed=ep.seed, success=ep.success, stages=ep.stages, n_stages=ep.n_stages,
            length_s=ep.length_s, chunks=len(ep.seam_ticks), reason=ep.reason,
            jerk_rms_cmd=m.get("jerk_rms_cmd"), jerk_rms_meas=m.get("jerk_rms_meas"),
            sparc=m.get("sparc"), rho=m.get("rho"), bag=str(bag), bag_episode=i, task=ep.task,
            extra={"box_clamps": ep.box_clamps,
                   "infer_ms_median": float(np.median(ep.infer_ms)) if len(ep.infer_ms)
                   else None}))
    return results
