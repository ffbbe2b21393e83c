"""``hermite-vla eval --protocol stack --delay-ms 0,50,100`` / ``--delay-sweep``: success,
jerk and seam rho against the injected inference delay, as rows, a Markdown table and a
matplotlib PNG (``delay_sweep.json``, ``delay_sweep.md``, ``delay_sweep.png``).

One row per (delay, checkpoint) from that delay's ``eval.json`` report
(:func:`~.report.build_report`): the delay setting and its nominal value, success rate with
its Wilson interval, the measured latency (observation -> chunk, sim ms, p50 / p99) and chunk
age at execution (p50), and the medians over episodes of commanded jerk RMS and seam rho.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from hermite_vla_ros.analysis.analyze import _clean
from hermite_vla_ros.evaluation.report import _f, sr_cell

__all__ = ["sweep_rows", "sweep_markdown", "plot_delay_sweep", "write_sweep",
           "SWEEP_MULTIPLES"]

SWEEP_MULTIPLES = (1.0, 2.0, 4.0)
"""``--delay-sweep`` without ``--delay-ms``: 0, then these multiples of the latency measured
at 0 (p50 of observation -> chunk, sim time)."""


def sweep_rows(runs: list[tuple[str, float, dict]]) -> list[dict]:
    """Rows of the sweep from ``(delay label, nominal delay ms, eval report)`` per delay, in
    the order run: one row per checkpoint of each report."""
    rows = []
    for label, ms, report in runs:
        for c in report["checkpoints"]:
            s = c["summary"]
            lat = s.get("latency", {})
            rows.append({
                "delay": label, "delay_ms": ms, "checkpoint": c["checkpoint"],
                "episodes": s["episodes"], "successes": s["successes"],
                "success_rate": s["success_rate"], "success_ci95": s["success_ci95"],
                "latency_sim_p50_ms": lat.get("latency_sim_ms", {}).get("p50"),
                "latency_sim_p99_ms": lat.get("latency_sim_ms", {}).get("p99"),
                "chunk_age_p50_ms": lat.get("chunk_age_ms", {}).get("p50"),
                "jerk_rms_cmd": s["metrics"]["jerk_rms_cmd"]["median"],
                "rho": s["metrics"]["rho"]["median"], "out": report.get("out", "")})
    return rows


def sweep_markdown(rows: list[dict]) -> str:
    """The sweep as a Markdown table (one line per row)."""
    lines = ["| delay ms | checkpoint | n | SR (95 % Wilson CI) | latency sim ms p50/p99 | "
             "chunk age ms p50 | jerk cmd m/s^3 | rho |",
             "| --- | --- | ---: | --- | ---: | ---: | ---: | ---: |"]
    for r in rows:
        lines.append(
            f"| {r['delay']} | `{Path(r['checkpoint']).name}` | {r['episodes']} | "
            f"{sr_cell(r)} | {_f(r['latency_sim_p50_ms'], '.0f')}/"
            f"{_f(r['latency_sim_p99_ms'], '.0f')} | {_f(r['chunk_age_p50_ms'], '.0f')} | "
            f"{_f(r['jerk_rms_cmd'], '.1f')} | {_f(r['rho'], '.2f')} |")
    return "\n".join(lines) + "\n"


def plot_delay_sweep(rows: list[dict], out: str | Path) -> Path:
    """Three panels against the nominal delay (ms): SR with its Wilson interval, commanded
    jerk RMS, seam rho; one line per checkpoint. Written as a PNG to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ck in dict.fromkeys(r["checkpoint"] for r in rows):
        sel = sorted((r for r in rows if r["checkpoint"] == ck), key=lambda r: r["delay_ms"])
        x = [r["delay_ms"] for r in sel]
        sr = [100 * r["success_rate"] for r in sel]
        err = [[100 * (r["success_rate"] - r["success_ci95"][0]) for r in sel],
               [100 * (r["success_ci95"][1] - r["success_rate"]) for r in sel]]
        name = Path(ck).name
        axes[0].errorbar(x, sr, yerr=err, marker="o", capsize=3, label=name)
        for ax, key in ((axes[1], "jerk_rms_cmd"), (axes[2], "rho")):
            ax.plot(x, [math.nan if r[key] is None else r[key] for r in sel], marker="o",
                    label=name)
    for ax, title in zip(axes, ("SR %", "jerk RMS cmd, m/s^3 (median)", "seam rho (median)")):
        ax.set_xlabel("injected delay, ms (sim time)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-5, 105)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def write_sweep(rows: list[dict], meta: dict, out_dir: str | Path) -> tuple[Path, Path, Path]:
    """``delay_sweep.json`` (``{**meta, "rows": rows}``), ``delay_sweep.md`` and
    ``delay_sweep.png`` in ``out_dir``; returns the three paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    js, md, png = out / "delay_sweep.json", out / "delay_sweep.md", out / "delay_sweep.png"
    js.write_text(json.dumps(_clean({**meta, "rows": rows}), indent=1, allow_nan=False) + "\n")
    md.write_text("# hermite-vla eval: success against injected delay\n\n" + sweep_markdown(rows))
    plot_delay_sweep(rows, png)
    return js, md, png
