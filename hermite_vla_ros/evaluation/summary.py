"""Per-episode evaluation results and their per-checkpoint summary (pure numpy).

Stage rates are cumulative: ``S1`` = stages done >= 1, ``S2`` = >= 2, ``SR`` = the whole task
(success), each over all episodes, so S1 >= S2 >= SR (the original task: S1 lid off, S2 block
in; each task's stages: :mod:`robot_drivers.mujoco_sim.tasks`). With several tasks the
success rate, its Wilson interval and the stage rates are also given per task (each
episode's own task, :attr:`EpisodeResult.task`). Motion
metrics are taken per episode from ``hermite-vla analyze`` on the recorded bag and
summarised over episodes (median, quartiles, mean); jerk is also split by outcome.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from hermite_vla_ros.analysis import metrics as M
from hermite_vla_ros.evaluation.wilson import wilson_interval

__all__ = ["EpisodeResult", "METRICS", "STAGES", "stage_rates", "success_summary",
           "per_task", "latency_summary", "summarize"]

STAGES = ("S1", "S2", "SR")  # stages done >= 1, >= 2, task success
# per-episode motion metrics: key -> what it is (units)
METRICS = {
    "jerk_rms_cmd": "RMS jerk of the commanded EE translation, m/s^3",
    "jerk_rms_meas": "RMS jerk of the measured EE translation, m/s^3",
    "sparc": "SPARC of the commanded EE speed (dimensionless, <= 0; nearer 0 is smoother)",
    "rho": "seam rho of the commanded translation deltas (median seam / median interior step)",
}


@dataclass
class EpisodeResult:
    """One evaluated episode.

    Attributes:
        seed: scene seed.
        success: the task finished (all stages).
        stages: stages done (0..n_stages).
        n_stages: stages of the task.
        length_s: episode length, s of sim time.
        chunks: chunks executed (sync) or received (stack).
        reason: why the episode ended (task success, time limit, ...).
        jerk_rms_cmd / jerk_rms_meas / sparc / rho: see :data:`METRICS` (None = not
            measurable, e.g. no seams).
        bag: the bag holding the episode; ``bag_episode`` its ``/episode`` index there.
        extra: protocol-specific counters (e.g. sync ``box_clamps``, ``infer_ms``).
        task: the episode's task (``driver.mujoco.tasks`` name; "" = not recorded).
        latency: stack protocol: inference latency and chunk age of the episode, key ->
            ``{"p50", "p99", "max", "n"}`` ms (:mod:`~.latency`; empty for sync).
    """

    seed: int
    success: bool
    stages: int
    n_stages: int
    length_s: float
    chunks: int
    reason: str = ""
    jerk_rms_cmd: float | None = None
    jerk_rms_meas: float | None = None
    sparc: float | None = None
    rho: float | None = None
    bag: str = ""
    bag_episode: int = 0
    extra: dict = field(default_factory=dict)
    task: str = ""
    latency: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return asdict(self)


def stage_rates(results: list[EpisodeResult]) -> dict[str, float]:
    """Cumulative stage pass rates ``{"S1", "S2", "SR"}`` over ``results`` (fractions).

    Raises:
        ValueError: no results.
    """
    if not results:
        raise ValueError("stage_rates needs at least one episode result")
    stages = np.array([r.stages for r in results])
    n = len(results)
    return {"S1": float(np.sum(stages >= 1) / n), "S2": float(np.sum(stages >= 2) / n),
            "SR": float(sum(r.success for r in results) / n)}


def success_summary(results: list[EpisodeResult]) -> dict:
    """``{"episodes", "successes", "success_rate", "success_ci95": [lo, hi], "stage_rates"}``
    of ``results`` (Wilson 95 % interval).

    Raises:
        ValueError: no results.
    """
    rates = stage_rates(results)
    k, n = sum(r.success for r in results), len(results)
    lo, hi = wilson_interval(k, n)
    return {"episodes": n, "successes": int(k), "success_rate": k / n,
            "success_ci95": [lo, hi], "stage_rates": rates}


def per_task(results: list[EpisodeResult]) -> dict[str, dict]:
    """:func:`success_summary` of each task's episodes, tasks in the stand-in's order
    (:data:`robot_drivers.mujoco_sim.tasks.TASKS`; others after them, as they appear); empty
    when no episode names its task."""
    from robot_drivers.mujoco_sim.tasks import TASKS

    seen = list(dict.fromkeys(r.task for r in results if r.task))
    names = [t for t in TASKS if t in seen] + [t for t in seen if t not in TASKS]
    return {t: success_summary([r for r in results if r.task == t]) for t in names}


def latency_summary(results: list[EpisodeResult]) -> dict[str, dict]:
    """Per latency key (:data:`~.latency.LATENCY_KEYS`) over the episodes that have it:
    ``{"p50": median of the episodes' p50, "p99": median of their p99, "max": the largest
    value of any episode, "episodes": n}`` (ms); empty when no episode has latency."""
    keys = list(dict.fromkeys(k for r in results for k in r.latency))
    out = {}
    for k in keys:
        per = [r.latency[k] for r in results if r.latency.get(k, {}).get("n")]
        out[k] = {"p50": float(np.median([p["p50"] for p in per])) if per else None,
                  "p99": float(np.median([p["p99"] for p in per])) if per else None,
                  "max": float(max(p["max"] for p in per)) if per else None,
                  "episodes": len(per)}
    return out


def _stats(values: list[float | None]) -> dict[str, float | int]:
    v = np.array([x for x in values if x is not None and np.isfinite(x)], dtype=np.float64)
    s = M.summary(v)
    return {k: s[k] for k in ("median", "q25", "q75", "mean", "n")}


def summarize(results: list[EpisodeResult]) -> dict:
    """Summary of one checkpoint's episodes (JSON-ready; NaN where nothing was measurable).

    Returns:
        ``{"episodes", "successes", "success_rate", "success_ci95": [lo, hi], "stage_rates",
        "per_task": {task: {episodes, successes, success_rate, success_ci95, stage_rates}},
        "length_s": {...}, "metrics": {name: {median, q25, q75, mean, n}},
        "jerk_by_outcome": {"success"|"failure": {"cmd": {...}, "meas": {...}}},
        "latency": latency_summary(...)}`` (``latency`` only when an episode has some).

    Raises:
        ValueError: no results.
    """
    overall = success_summary(results)
    by_outcome = {}
    for outcome, want in (("success", True), ("failure", False)):
        sel = [r for r in results if r.success == want]
        by_outcome[outcome] = {"cmd": _stats([r.jerk_rms_cmd for r in sel]),
                               "meas": _stats([r.jerk_rms_meas for r in sel])}
    out = {
        **overall, "per_task": per_task(results),
        "length_s": _stats([r.length_s for r in results]),
        "metrics": {m: _stats([getattr(r, m) for r in results]) for m in METRICS},
        "jerk_by_outcome": by_outcome,
    }
    latency = latency_summary(results)
    if latency:  # the stack protocol's episodes carry it; a sync report stays as it was
        out["latency"] = latency
    return out
