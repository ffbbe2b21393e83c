"""Collect the four (or five) closed-loop settings into one table (markdown + JSON)."""
import glob, json, subprocess, sys
from pathlib import Path
import numpy as np

def med(xs):
    xs = [np.nan if x is None else x for x in xs]
    return float(np.nanmedian(xs)) if any(np.isfinite(xs)) else float("nan")
sys.path.insert(0, "scripts/rtc_eval")
from diag import diag
from agree import agreement, chunks

RUNS = [("none", "off"), ("ruckig", "off"), ("none", "guided"), ("ruckig", "guided"),
        ("ruckig", "hard"), ("ruckig", "guided_b1"), ("ruckig", "off2"), ("centred", "off"),
        ("centred", "guided")]
rows, out = [], {}
for blend, rtc in RUNS:
    d = Path(f"runs/rtc_eval/{blend}_{rtc}")
    if not (d / "eval.json").exists():
        continue
    ev = json.load(open(d / "eval.json"))
    eps = ev["checkpoints"][0]["episodes"]
    bag = eps[0]["bag"]
    an = json.loads(subprocess.run([".venv/bin/hermite-vla", "analyze", "--json", bag],
                                   capture_output=True, text=True, check=True).stdout)
    win = [e["window"] for e in an["episodes"]]
    rec = {
        "n": len(eps), "success": sum(e["success"] for e in eps),
        "stages_mean": float(np.mean([e["stages"] for e in eps])),
        "length_s_median": float(np.median([e["length_s"] for e in eps])),
        "rho_median": med([e["rho"] for e in eps]),
        "windowed_seam_rho_median": med([w["windowed_rho"] for w in win]),
        "window_jerk_rms_si_median": med([w["window_jerk_rms_si"] for w in win]),
        "jerk_cmd_median": float(np.median([e["jerk_rms_cmd"] for e in eps])),
        "jerk_meas_median": float(np.median([e["jerk_rms_meas"] for e in eps])),
        "sparc_median": float(np.median([e["sparc"] for e in eps])),
        "wall_s": ev.get("wall_s"), "commit": ev.get("commit"),
        "seeds": [e["seed"] for e in eps],
        "per_episode": [{k: e[k] for k in ("seed", "success", "stages", "length_s", "rho",
                                           "jerk_rms_cmd")} for e in eps],
    }
    rec.update(diag(bag))
    rec.update(agreement(bag))
    a = np.stack([c[1] for c in chunks(bag)])
    rec["chunk_speed_mm_s_p50"] = float(np.median(np.linalg.norm(a[:, 7:28, :3], axis=-1)) * 1e3 * 30)
    out[f"{blend}/{rtc}"] = rec
    rows.append(
        f"| {blend} | {rtc} | {rec['n']} | {rec['success']}/{rec['n']} | {rec['stages_mean']:.1f} | "
        f"{rec['rho_median']:.2f} | {rec['windowed_seam_rho_median']:.2f} | "
        f"{rec['window_jerk_rms_si_median']:.1f} | {rec['jerk_cmd_median']:.1f} | "
        f"{rec['jerk_meas_median']:.1f} | {rec['sparc_median']:.2f} | "
        f"{rec['infer_ms_p50']:.0f} / {rec['infer_ms_p90']:.0f} | "
        f"{rec.get('frozen_p50', float('nan')):.0f} / {rec.get('prefix_len_p50', float('nan')):.0f} | "
        f"{rec['first7_rms_mm_p50']:.2f} / {rec['overlap_rms_mm_p50']:.2f} | {rec['chunk_speed_mm_s_p50']:.0f} | "
        f"{rec['length_s_median']:.1f} | `{rec['commit'][:7]}` |")
head = ("| blend | rtc | seeds | success | stages (mean of 3) | rho (median) | windowed seam x interior (median) | "
        "window jerk RMS m/s^3 | jerk cmd m/s^3 | jerk meas m/s^3 | SPARC | infer ms p50 / p90 | "
        "frozen / prefix steps (p50) | chunk disagreement first 7 / overlap, mm/step (p50) | chunk speed mm/s (p50) | length s (median) | commit |\n|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|")
print(head); print("\n".join(rows))
json.dump(out, open("runs/rtc_eval/summary.json", "w"), indent=1)
