"""The sync protocol on Ray (``hermite-vla eval --ray``): one Ray task per episode.

Each task runs :func:`~.sync_run._episode` for one seed in a Ray worker process; a worker
builds its simulator and chunk source once (:func:`~.sync_run._init`) and keeps them for
every later episode of the same job (one simulator per worker, as ``--jobs`` worker
processes do). The episodes come back to the driver in seed order and are merged there by
the same code as a local run (:func:`~.sync_run.score_episodes`: one bag, analyze's metrics),
so the report is the local report: the lock-step simulator and a source reset per seed make
every episode's numbers a function of its seed alone.

Every worker node needs the project installed (same Python environment), the checkpoint at
the same path (shared filesystem or a copy) and EGL for camera policies (``MUJOCO_GL`` is
forwarded). Ray is imported lazily.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

from tqdm import tqdm

from hermite_vla_ros.evaluation.summary import EpisodeResult
from hermite_vla_ros.evaluation.sync_run import SyncJob, score_episodes

__all__ = ["run_sync_ray"]

_FORWARDED_ENV = ("MUJOCO_GL", "PYOPENGL_PLATFORM")


def _episode_task(job: SyncJob, seed: int):
    """Ray task body: one episode in this worker's simulator (built on the first call)."""
    from hermite_vla_ros.evaluation import sync_run

    worker = sync_run._WORKER
    if worker.get("job") != job:
        if "driver" in worker:
            worker.pop("driver").close()
        sync_run._init(job)
    return sync_run._episode(seed)


def run_sync_ray(job: SyncJob, seeds: list[int], bag: str | Path, progress: bool = True,
                 label: str = "", num_cpus: float = 1.0) -> list[EpisodeResult]:
    """Evaluate ``job`` on ``seeds`` as Ray tasks on the connected cluster (``ray.init``
    already called, e.g. :func:`policy_server.server.ray_fleet.start_ray`), then write and
    score them as :func:`~.sync_run.run_sync` does.

    Args:
        num_cpus: CPUs each episode task reserves (Ray scheduling).

    Raises:
        RuntimeError: Ray is not initialised.
        ray.exceptions.RayTaskError: an episode failed in its worker (its traceback).
    """
    import ray

    if not ray.is_initialized():
        raise RuntimeError("run_sync_ray needs a connected Ray instance (ray.init)")
    env = {k: os.environ[k] for k in _FORWARDED_ENV if k in os.environ}
    task = ray.remote(_episode_task).options(num_cpus=num_cpus, max_retries=1,
                                             runtime_env={"env_vars": env} if env else None)
    refs = [task.remote(job, int(s)) for s in seeds]
    bar = tqdm(total=len(seeds), desc=label or Path(job.checkpoint).name, unit="ep",
               file=sys.stderr, disable=not progress)
    try:
        pending = list(refs)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            bar.update(len(done))
        episodes = ray.get(refs)  # seed order
    finally:
        bar.close()
    return score_episodes(job, episodes, bag)
