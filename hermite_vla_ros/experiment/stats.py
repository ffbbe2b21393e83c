"""Tables of the experiment: per-variant summaries over training seeds, Mann-Whitney U tests
against ``flow``, the sweeps and the lambda = 0 paired control.

Episodes are pooled over a variant's training seeds (every seed evaluated on the same scene
seeds) and summarised with :func:`hermite_vla_ros.evaluation.summary.summarize` (success with
its Wilson 95 % interval, cumulative stage rates, motion metrics); the tests are two-sided
Mann-Whitney U (:func:`hermite_vla_ros.analysis.metrics.mann_whitney`, scipy.stats.mannwhitneyu)
of the pooled per-episode values of a variant against flow's.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hermite_vla_ros.analysis.metrics import mann_whitney
from hermite_vla_ros.evaluation.summary import EpisodeResult, summarize

__all__ = ["TESTED", "episodes_of", "variant_table", "sweep_table", "weights_identical",
           "paired_control"]

# metric key of EpisodeResult -> what the test is about
TESTED = {"jerk_rms_cmd": "commanded jerk RMS (m/s^3)",
          "rho": "seam discontinuity rho (median seam / median interior step)"}


def episodes_of(report: dict) -> list[EpisodeResult]:
    """The episodes of a one-checkpoint ``eval.json`` report.

    Raises:
        ValueError: the report does not hold exactly one checkpoint.
    """
    cks = report.get("checkpoints", [])
    if len(cks) != 1:
        raise ValueError(f"expected an eval report of one checkpoint, got {len(cks)}")
    return [EpisodeResult(**e) for e in cks[0]["episodes"]]


def _values(episodes: list[EpisodeResult], key: str) -> np.ndarray:
    v = np.array([getattr(e, key) for e in episodes if getattr(e, key) is not None], float)
    return v[np.isfinite(v)]


def _row(variant: str, runs: dict[int, list[EpisodeResult]]) -> dict:
    pooled = [e for eps in runs.values() for e in eps]
    infer = [e.extra.get("infer_ms_median") for e in pooled]
    infer = [x for x in infer if x is not None]
    return {"variant": variant, "seeds": sorted(runs),
            "per_seed_success": {str(s): float(np.mean([e.success for e in eps]))
                                 for s, eps in sorted(runs.items())},
            "summary": summarize(pooled),
            "infer_ms_median": float(np.median(infer)) if infer else None}


def variant_table(per_variant: dict[str, dict[int, list[EpisodeResult]]],
                  reference: str = "flow") -> list[dict]:
    """One row per variant (pooled over its seeds) with Mann-Whitney U tests of
    :data:`TESTED` against ``reference`` (absent on the reference's own row).

    Args:
        per_variant: ``{variant: {training seed: episodes}}``, the reference included.

    Returns:
        ``[{"variant", "seeds", "per_seed_success", "summary", "infer_ms_median",
        "tests": {metric: {"u", "p", "n_a", "n_b", "median", "median_ref", "lower"}}}]``
        where ``lower`` says whether the variant's median is below the reference's.

    Raises:
        ValueError: the reference is missing or a variant has no episodes.
    """
    if reference not in per_variant:
        raise ValueError(f"the reference variant {reference!r} is missing; have "
                         f"{sorted(per_variant)}")
    ref = [e for eps in per_variant[reference].values() for e in eps]
    rows = []
    for variant, runs in per_variant.items():
        if not any(runs.values()):
            raise ValueError(f"variant {variant!r} has no evaluated episodes")
        row = _row(variant, runs)
        if variant != reference:
            pooled = [e for eps in runs.values() for e in eps]
            row["tests"] = {}
            for key in TESTED:
                a, b = _values(pooled, key), _values(ref, key)
                test = mann_whitney(a, b)
                med_a = float(np.median(a)) if a.size else None
                med_b = float(np.median(b)) if b.size else None
                test.update(median=med_a, median_ref=med_b,
                            lower=None if med_a is None or med_b is None else med_a < med_b)
                row["tests"][key] = test
        rows.append(row)
    return rows


def sweep_table(points: list[tuple[object, list[EpisodeResult]]], name: str) -> list[dict]:
    """One row per sweep point ``(value, episodes)``: ``{name: value, "summary"}``."""
    return [{name: value, "summary": summarize(eps)} for value, eps in points]


def weights_identical(a: str | Path, b: str | Path) -> dict:
    """Compare two checkpoints' network weights bit for bit (``model.safetensors``).

    Returns:
        ``{"identical": bool, "tensors": n compared, "differing": [names]}``; tensors present
        in only one checkpoint count as differing.
    """
    from safetensors.numpy import load_file

    wa, wb = load_file(str(Path(a) / "model.safetensors")), load_file(
        str(Path(b) / "model.safetensors"))
    differing = sorted(k for k in set(wa) | set(wb)
                       if k not in wa or k not in wb or wa[k].shape != wb[k].shape
                       or wa[k].tobytes() != wb[k].tobytes())
    return {"identical": not differing, "tensors": len(set(wa) | set(wb)),
            "differing": differing}


def paired_control(flow_ckpt: str | Path, reg0_ckpt: str | Path,
                   flow_eps: list[EpisodeResult], reg0_eps: list[EpisodeResult]) -> dict:
    """The lambda = 0 control: reg without its auxiliary loss must be flow, bit for bit.

    Returns:
        ``{"weights": weights_identical(...), "episodes_identical": bool, "episodes": n}``:
        episodes are identical when every seed's outcome, stages, length and motion metrics
        are equal.
    """
    keys = ("seed", "success", "stages", "length_s", "chunks", "jerk_rms_cmd", "jerk_rms_meas",
            "sparc", "rho")
    same = len(flow_eps) == len(reg0_eps) and all(
        all(getattr(x, k) == getattr(y, k) for k in keys) for x, y in zip(flow_eps, reg0_eps))
    return {"weights": weights_identical(flow_ckpt, reg0_ckpt), "episodes_identical": same,
            "episodes": len(flow_eps)}
