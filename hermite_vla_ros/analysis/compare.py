"""Side-by-side metrics of several bags: ratios to the first bag and two-sided Mann-Whitney U
tests (per-episode jerk RMS, seam steps) of every bag against the first."""
from __future__ import annotations

from pathlib import Path

from hermite_vla_ros.analysis import metrics as M
from hermite_vla_ros.analysis.analyze import Analysis, analyze_bag

# (label, dotted key into the metrics dict); ratios are taken for every row
ROWS: list[tuple[str, str]] = [
    ("seam median [m/step]", "seam.median"), ("seam IQR [m/step]", "seam.iqr"),
    ("interior median [m/step]", "interior.median"), ("interior IQR [m/step]", "interior.iqr"),
    ("rho", "rho"), ("windowed seam [m/step]", "window.windowed_seam"),
    ("windowed seam / interior", "window.windowed_rho"),
    ("window noise floor", "window.noise_floor_rho"),
    ("window jerk RMS [m/s^3]", "window.window_jerk_rms_si"),
    ("window k [ticks]", "window.k"), ("jerk mean [m/s^3]", "jerk_si.mean"),
    ("jerk median [m/s^3]", "jerk_si.median"), ("jerk RMS [m/s^3]", "jerk_si.rms"),
    ("acc RMS [m/s^2]", "acc_rms_si"), ("SPARC", "sparc"), ("seams", "n_seams"),
    ("steps", "n_steps"), ("episodes", "n_episodes"),
]


def _get(d: dict | None, dotted: str):
    for part in dotted.split("."):
        d = d.get(part) if isinstance(d, dict) else None
    return d


def _ratio(x, base):
    if x is None or base is None or base == 0:
        return None
    return float(x) / float(base)


def compare_analyses(analyses: list[Analysis], labels: list[str] | None = None) -> dict:
    """Compare analysed bags; the first is the baseline.

    Returns:
        ``{"bags": [...], "rows": [{"metric", "key", "values", "ratios"}], "tests": [...],
        "measured_rows": [...]}``; ratios are value / baseline value (None where undefined).
    """
    if len(analyses) < 2:
        raise ValueError(f"compare needs at least 2 bags, got {len(analyses)}")
    labels = labels or [a.metrics["bag"] for a in analyses]
    ms = [a.metrics for a in analyses]

    def rows(stream: str | None) -> list[dict]:
        out = []
        for name, key in ROWS:
            src = [m if stream is None else m.get(stream) for m in ms]
            if stream is not None and key == "n_episodes":
                continue
            vals = [_get(s, key) for s in src]
            out.append({"metric": name, "key": key, "values": vals,
                        "ratios": [_ratio(v, vals[0]) for v in vals]})
        return out

    base = ms[0]
    tests = []
    for label, m in zip(labels[1:], ms[1:]):
        jr = M.mann_whitney([e["jerk_si"]["rms"] for e in base["episodes"]],
                            [e["jerk_si"]["rms"] for e in m["episodes"]])
        ss = M.mann_whitney([s["magnitude"] for s in base["seams"]],
                            [s["magnitude"] for s in m["seams"]])
        tests.append({"baseline": labels[0], "other": label,
                      "episode_jerk_rms": jr, "seam_steps": ss})
    has_meas = all(m.get("measured") for m in ms)
    return {
        "bags": [{"label": lab, "bag": m["bag"], "arm": m["arm"], "strategy": m["strategy"],
                  "truncated": m["truncated"], "notes": m["notes"]} for lab, m in zip(labels, ms)],
        "rows": rows(None),
        "measured_rows": rows("measured") if has_meas else None,
        "tests": tests,
        "test": "two-sided Mann-Whitney U (scipy.stats.mannwhitneyu) against the first bag",
    }


def compare_bags(paths: list[str | Path], arm: str | None = None,
                 window_ticks: int | None = None) -> tuple[dict, list[Analysis]]:
    """Analyse and compare bags (first = baseline); the windowed seam metrics use one window
    for all (``window_ticks``, default the first bag's default window)."""
    first = analyze_bag(paths[0], arm, window_ticks) if paths else None
    k = first.metrics["window"]["k"] if first is not None else window_ticks
    analyses = ([first] if first is not None else []) + [analyze_bag(p, arm, k)
                                                          for p in paths[1:]]
    return compare_analyses(analyses, [str(p) for p in paths]), analyses
