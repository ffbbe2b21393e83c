"""``eval.json`` and ``eval.md``: the evaluation report (schema in :func:`build_report`)."""
from __future__ import annotations

import json
import math
from pathlib import Path

from hermite_vla_ros.analysis.analyze import _clean
from hermite_vla_ros.evaluation.summary import METRICS, EpisodeResult, summarize

__all__ = ["SCHEMA_VERSION", "build_report", "markdown", "write_report"]

SCHEMA_VERSION = 1


def build_report(meta: dict, per_checkpoint: list[tuple[str, list[EpisodeResult]]]) -> dict:
    """The report as strict-JSON-ready data (NaN / inf -> null).

    Args:
        meta: run description (protocol, config, seeds, duration_s, blend, commit, ...),
            copied to the top level.
        per_checkpoint: ``(checkpoint, episode results)`` in the order evaluated.

    Returns:
        ``{"schema_version", **meta, "metrics_units": METRICS, "checkpoints": [{"checkpoint",
        "summary": summarize(...), "episodes": [EpisodeResult.as_dict(), ...]}]}``.
    """
    return _clean({"schema_version": SCHEMA_VERSION, **meta, "metrics_units": METRICS,
                   "checkpoints": [{"checkpoint": c, "summary": summarize(r),
                                    "episodes": [e.as_dict() for e in r]}
                                   for c, r in per_checkpoint]})


def _f(x, fmt: str = ".2f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.0f} %"


def markdown(report: dict) -> str:
    """The report as Markdown: one summary row per checkpoint, then each one's episodes."""
    lines = [f"# hermite-vla eval: {report['protocol']} protocol", "",
             f"config `{report['config']}`, {len(report['seeds'])} scene seeds "
             f"({report['seeds'][0]}..{report['seeds'][-1]}), up to {report['duration_s']:g} s "
             f"per episode, seam strategy `{report['blend']}`"
             + (f", commit `{report['commit']}`" if report.get("commit") else ""), "",
             "| checkpoint | n | success (95 % Wilson CI) | S1 | S2 | SR | length s | "
             "jerk cmd m/s^3 | jerk meas m/s^3 | SPARC | rho | jerk cmd success / failure |",
             "| --- | ---: | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for c in report["checkpoints"]:
        s, m = c["summary"], c["summary"]["metrics"]
        lo, hi = s["success_ci95"]
        bo = s["jerk_by_outcome"]
        lines.append(
            f"| `{c['checkpoint']}` | {s['episodes']} | {s['successes']}/{s['episodes']} = "
            f"{_pct(s['success_rate'])} [{_pct(lo)}, {_pct(hi)}] | "
            f"{_pct(s['stage_rates']['S1'])} | {_pct(s['stage_rates']['S2'])} | "
            f"{_pct(s['stage_rates']['SR'])} | {_f(s['length_s']['median'], '.1f')} | "
            f"{_f(m['jerk_rms_cmd']['median'], '.1f')} | {_f(m['jerk_rms_meas']['median'], '.1f')} | "
            f"{_f(m['sparc']['median'])} | {_f(m['rho']['median'])} | "
            f"{_f(bo['success']['cmd']['median'], '.1f')} / {_f(bo['failure']['cmd']['median'], '.1f')} |")
    rows = [(c["checkpoint"], t, v) for c in report["checkpoints"]
            for t, v in c["summary"].get("per_task", {}).items()]
    if rows:
        lines += ["", "| checkpoint | task | instruction | n | success (95 % Wilson CI) | S1 | S2 |",
                  "| --- | --- | --- | ---: | --- | ---: | ---: |"]
        for ck, t, v in rows:
            lo, hi = v["success_ci95"]
            lines.append(f"| `{ck}` | {t} | {_instruction(t)} | {v['episodes']} | "
                         f"{v['successes']}/{v['episodes']} = {_pct(v['success_rate'])} "
                         f"[{_pct(lo)}, {_pct(hi)}] | {_pct(v['stage_rates']['S1'])} | "
                         f"{_pct(v['stage_rates']['S2'])} |")
    lines += ["", "Stage rates are cumulative (stages done >= 1, >= 2; SR = success; the original "
              "task's stages: S1 lid off, S2 block in); "
              "metric columns are medians over episodes (jerk RMS of the EE translation, SPARC "
              "and seam rho of the commanded stream, from `hermite-vla analyze` on the bags)."]
    for c in report["checkpoints"]:
        lines += ["", f"## `{c['checkpoint']}`", "",
                  "| seed | task | result | stages | length s | chunks | jerk cmd | jerk meas | SPARC | rho | end |",
                  "| ---: | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
        for e in c["episodes"]:
            lines.append(f"| {e['seed']} | {e.get('task') or 'n/a'} | "
                         f"{'success' if e['success'] else 'failure'} | "
                         f"{e['stages']}/{e['n_stages']} | {_f(e['length_s'], '.1f')} | "
                         f"{e['chunks']} | {_f(e['jerk_rms_cmd'], '.1f')} | "
                         f"{_f(e['jerk_rms_meas'], '.1f')} | {_f(e['sparc'])} | {_f(e['rho'])} | "
                         f"{e['reason']} |")
    return "\n".join(lines) + "\n"


def _instruction(task: str) -> str:
    from robot_drivers.mujoco_sim.tasks import TASKS

    return f'"{TASKS[task].instruction}"' if task in TASKS else "n/a"


def write_report(report: dict, out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``eval.json`` (strict JSON) and ``eval.md`` into ``out_dir``; returns both paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js, md = out / "eval.json", out / "eval.md"
    js.write_text(json.dumps(report, indent=1, allow_nan=False) + "\n")
    md.write_text(markdown(report))
    return js, md
