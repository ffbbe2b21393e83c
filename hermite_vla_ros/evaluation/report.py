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


def sr_cell(s: dict) -> str:
    """``<successes>/<episodes> = <SR> % [<lo> %, <hi> %]`` of a summary (or anything with
    ``successes``, ``episodes``, ``success_rate`` and ``success_ci95``, the Wilson 95 %
    interval)."""
    lo, hi = s["success_ci95"]
    return (f"{s['successes']}/{s['episodes']} = {_pct(s['success_rate'])} "
            f"[{_pct(lo)}, {_pct(hi)}]")


LATENCY_COLUMNS = (("latency_sim_ms", "latency sim ms p50/p99"),
                   ("latency_wall_ms", "latency wall ms p50/p99"),
                   ("chunk_age_ms", "chunk age ms p50/p99"))


def _p(d: dict | None) -> str:
    """``p50/p99`` of a latency entry (ms, no decimals) or n/a."""
    if not d or d.get("p50") is None:
        return "n/a"
    return f"{d['p50']:.0f}/{d['p99']:.0f}"


def markdown(report: dict) -> str:
    """The report as Markdown: one summary row per checkpoint, then each one's episodes; with
    latency (stack protocol) its p50/p99 columns beside SR."""
    lat = any(c["summary"].get("latency") for c in report["checkpoints"])
    delay = report.get("delay")
    lines = [f"# hermite-vla eval: {report['protocol']} protocol", "",
             f"config `{report['config']}`, {len(report['seeds'])} scene seeds "
             f"({report['seeds'][0]}..{report['seeds'][-1]}), up to {report['duration_s']:g} s "
             f"per episode, seam strategy `{report['blend']}`"
             + (f", injected delay {delay} ms ({report.get('delay_mode', 'floor')}, sim time)"
                if delay not in (None, "0") else "")
             + (f", commit `{report['commit']}`" if report.get("commit") else ""), "",
             "| checkpoint | n | success (95 % Wilson CI) | S1 | S2 | SR | "
             + "".join(f"{t} | " for _, t in LATENCY_COLUMNS if lat) + "length s | "
             "jerk cmd m/s^3 | jerk meas m/s^3 | SPARC | rho | jerk cmd success / failure |",
             "| --- | ---: | --- | ---: | ---: | ---: | " + "---: | " * (3 * lat)
             + "---: | ---: | ---: | ---: | ---: | --- |"]
    for c in report["checkpoints"]:
        s, m = c["summary"], c["summary"]["metrics"]
        bo = s["jerk_by_outcome"]
        lines.append(
            f"| `{c['checkpoint']}` | {s['episodes']} | {sr_cell(s)} | "
            f"{_pct(s['stage_rates']['S1'])} | {_pct(s['stage_rates']['S2'])} | "
            f"{_pct(s['stage_rates']['SR'])} | "
            + "".join(f"{_p(s.get('latency', {}).get(k))} | " for k, _ in LATENCY_COLUMNS if lat)
            + f"{_f(s['length_s']['median'], '.1f')} | "
            f"{_f(m['jerk_rms_cmd']['median'], '.1f')} | {_f(m['jerk_rms_meas']['median'], '.1f')} | "
            f"{_f(m['sparc']['median'])} | {_f(m['rho']['median'])} | "
            f"{_f(bo['success']['cmd']['median'], '.1f')} / {_f(bo['failure']['cmd']['median'], '.1f')} |")
    rows = [(c["checkpoint"], t, v) for c in report["checkpoints"]
            for t, v in c["summary"].get("per_task", {}).items()]
    if rows:
        lines += ["", "| checkpoint | task | instruction | n | success (95 % Wilson CI) | S1 | S2 |",
                  "| --- | --- | --- | ---: | --- | ---: | ---: |"]
        for ck, t, v in rows:
            lines.append(f"| `{ck}` | {t} | {_instruction(t)} | {v['episodes']} | "
                         f"{sr_cell(v)} | {_pct(v['stage_rates']['S1'])} | "
                         f"{_pct(v['stage_rates']['S2'])} |")
    lines += ["", "Stage rates are cumulative (stages done >= 1, >= 2; SR = success; the original "
              "task's stages: S1 lid off, S2 block in); "
              "metric columns are medians over episodes (jerk RMS of the EE translation, SPARC "
              "and seam rho of the commanded stream, from `hermite-vla analyze` on the bags)."
              + (" Latency columns (from the bags): observation -> chunk received (sim "
                 "time) and request -> chunk published (wall), chunk age = observation -> "
                 "first tick executed from it (sim time); medians over episodes of each "
                 "episode's p50 / p99." if lat else "")]
    for c in report["checkpoints"]:
        lines += ["", f"## `{c['checkpoint']}`", "",
                  "| seed | task | result | stages | "
                  + "".join(f"{t} | " for _, t in LATENCY_COLUMNS if lat)
                  + "length s | chunks | jerk cmd | jerk meas | SPARC | rho | end |",
                  "| ---: | --- | --- | ---: | " + "---: | " * (3 * lat)
                  + "---: | ---: | ---: | ---: | ---: | ---: | --- |"]
        for e in c["episodes"]:
            lines.append(f"| {e['seed']} | {e.get('task') or 'n/a'} | "
                         f"{'success' if e['success'] else 'failure'} | "
                         f"{e['stages']}/{e['n_stages']} | "
                         + "".join(f"{_p((e.get('latency') or {}).get(k))} | "
                                   for k, _ in LATENCY_COLUMNS if lat)
                         + f"{_f(e['length_s'], '.1f')} | "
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
