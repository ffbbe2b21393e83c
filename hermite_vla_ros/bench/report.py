"""The one report of ``hermite-vla bench``: terminal table, JSON object, Markdown with plots.

Every figure is printed with its unit, its anchor where one exists and its target with
``ok`` / ``MISSED`` where the figure has one; figures that could not be measured say why.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from hermite_vla_ros.bench.common import Figure


def _value(f: Figure) -> str:
    if f.value is None or not math.isfinite(f.value):
        return "n/a"
    v = f.value
    return f"{v:.3g}" if abs(v) < 10 else f"{v:.1f}" if abs(v) < 1000 else f"{v:,.0f}"


def _status(f: Figure) -> str:
    return "" if f.met is None else "ok" if f.met else "MISSED"


def table(figures: Sequence[Figure]) -> str:
    """Fixed-width text table, one line per figure, grouped by section."""
    cols = ("section", "figure", "value", "unit", "target", "", "anchor / note")
    rows = [(f.section, f.name, _value(f), f.unit, f.target, _status(f),
             "; ".join(x for x in (f.anchor, f.note) if x)) for f in figures]
    widths = [max(len(c), *(len(r[i]) for r in rows)) if rows else len(c)
              for i, c in enumerate(cols)]
    widths[-1] = len(cols[-1])
    fmt = "  ".join(f"{{:{'>' if i == 2 else '<'}{w}}}" for i, w in enumerate(widths))
    lines = [fmt.format(*cols), "  ".join("-" * w for w in widths)]
    last = None
    for r in rows:
        r = (r[0] if r[0] != last else "",) + r[1:]
        last = r[0] or last
        lines.append(fmt.format(*r).rstrip())
    return "\n".join(lines)


def markdown_table(figures: Sequence[Figure]) -> str:
    """The same table in Markdown (docs/performance.md copies it)."""
    lines = ["| section | figure | value | unit | target | | anchor / note |",
             "|---|---|---:|---|---|---|---|"]
    for f in figures:
        note = "; ".join(x for x in (f.anchor, f.note) if x).replace("|", "/")
        lines.append(f"| {f.section} | {f.name} | {_value(f)} | {f.unit} | {f.target} | "
                     f"{_status(f)} | {note} |")
    return "\n".join(lines)


def _plots(raw: dict[str, Any], out: Path) -> list[str]:
    """PNG plots of the report's distributions; returns their file names."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    made = []
    inf = raw.get("inference", {}).get("devices", {})
    if inf:
        fig, ax = plt.subplots(figsize=(6, 3))
        for i, (dev, rows) in enumerate(inf.items()):
            names = list(rows)
            ax.bar([n + f" [{dev}]" for n in names], [rows[n]["p50_ms"] for n in names],
                   yerr=[[0] * len(names), [rows[n]["p99_ms"] - rows[n]["p50_ms"]
                                            for n in names]], capsize=3)
        ax.set_ylabel("ms (bar p50, whisker p99)")
        ax.set_title("inference per variant")
        fig.tight_layout()
        fig.savefig(out / "inference.png", dpi=100)
        plt.close(fig)
        made.append("inference.png")
    stack = raw.get("stack", {})
    if stack:
        fig, ax = plt.subplots(figsize=(6, 3))
        for backend, r in stack.items():
            over = [x["e2e_ms"] - x["infer_ms"] for x in r.get("rows", [])]
            if over:
                ax.hist(over, bins=30, alpha=0.6, label=backend)
        ax.set_xlabel("request-to-publish minus inference (ms)")
        ax.legend()
        ax.set_title("ROS stack overhead per chunk")
        fig.tight_layout()
        fig.savefig(out / "stack_overhead.png", dpi=100)
        plt.close(fig)
        made.append("stack_overhead.png")
    side = raw.get("server", {}).get("vs_openpi")
    cases = [(c, r["ours"]) for c, r in side.items()
             if isinstance(r, dict) and "ours" in r] if isinstance(side, dict) else []
    if cases:
        fig, ax = plt.subplots(figsize=(6, 3))
        labels = [f"{c}\n{q}" for c, _ in cases for q in ("p50", "p99")]
        x = np.arange(len(labels))
        ax.bar(x - 0.2, [r[f"ref_{q}_ms"] for _, r in cases for q in ("p50", "p99")], 0.4,
               label="openpi reference")
        ax.bar(x + 0.2, [r[f"ours_{q}_ms"] for _, r in cases for q in ("p50", "p99")], 0.4,
               label="ours")
        ax.set_xticks(x, labels)
        ax.set_ylabel("client wall - server infer_ms (ms)")
        ax.legend()
        ax.set_title("serving path, side by side (official openpi-client)")
        fig.tight_layout()
        fig.savefig(out / "server_vs_openpi.png", dpi=100)
        plt.close(fig)
        made.append("server_vs_openpi.png")
    late = raw.get("executor", {}).get("lateness", {})
    if late:
        fig, ax = plt.subplots(figsize=(6, 3))
        hz = list(late)
        ax.bar([f"{h} Hz" for h in hz], [late[h]["p50"] for h in hz], label="p50")
        ax.bar([f"{h} Hz" for h in hz], [late[h]["p99"] for h in hz], alpha=0.4, label="p99")
        ax.set_ylabel("tick lateness (us)")
        ax.set_yscale("log")
        ax.legend()
        ax.set_title("executor tick lateness, inference running")
        fig.tight_layout()
        fig.savefig(out / "tick_lateness.png", dpi=100)
        plt.close(fig)
        made.append("tick_lateness.png")
    return made


def write(out_dir: str | Path, figures: Sequence[Figure], raw: dict[str, Any],
          meta: dict[str, Any]) -> dict[str, Path]:
    """Write ``report.json``, ``report.md`` and the plots into ``out_dir``; their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    obj = as_json(figures, raw, meta)
    (out / "report.json").write_text(json.dumps(obj, indent=1, default=float) + "\n")
    plots = _plots(raw, out)
    m = meta["machine"]
    md = [f"# hermite-vla bench{' --quick' if meta.get('quick') else ''}", "",
          f"Machine: {m.get('cpu')}, {m.get('cores')} cores, CUDA: {m.get('cuda') or 'none'}; "
          f"torch {m.get('torch')} ({m.get('torch_threads')} threads); load average at start "
          f"{', '.join(f'{x:.2f}' for x in m.get('load_at_start', ()))}, at end "
          f"{', '.join(f'{x:.2f}' for x in meta.get('load_at_end', ()))}; "
          f"{m.get('utc')} UTC; {meta.get('seconds', 0):.0f} s.", "",
          markdown_table(figures), ""]
    md += [f"![{p}]({p})" for p in plots]
    (out / "report.md").write_text("\n".join(md) + "\n")
    return {"json": out / "report.json", "markdown": out / "report.md",
            **{p: out / p for p in plots}}


def as_json(figures: Sequence[Figure], raw: dict[str, Any], meta: dict[str, Any]) -> dict:
    """The report as one JSON-able object: ``meta``, ``figures`` (a list), ``raw``."""
    return {"meta": meta, "figures": [f.as_dict() for f in figures], "raw": _clean(raw)}


def _clean(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
