"""``docs/results.md`` from the results data of :func:`~.collect.collect`.

Everything in it is generated, the verdicts too: for each variant against flow, the paper's
direction (lower jerk and seam discontinuity at no loss of success) is stated as holding,
not holding, or not resolved at p < 0.05 by these numbers.
"""
from __future__ import annotations

import math
from dataclasses import asdict, fields

from hermite_vla_ros.experiment.plan import ExperimentSpec, spec_argv

__all__ = ["markdown", "ALPHA"]

ALPHA = 0.05  # significance level of the verdicts


def _f(x, fmt: str = ".2f") -> str:
    return "n/a" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.0f} %"


def _p(test: dict | None) -> str:
    if not test or test.get("p") is None or not math.isfinite(test["p"]):
        return "n/a"
    arrow = "lower" if test["lower"] else "higher"
    return f"{test['p']:.3g} ({arrow})"


def _reduced(spec: dict) -> list[str]:
    full = asdict(ExperimentSpec())
    skip = {"out", "jobs", "parallel", "device", "num_threads"}
    def plain(v):  # JSON gives lists where the spec has tuples
        return list(v) if isinstance(v, (list, tuple)) else v

    return [f"`{f.name}`: {plain(spec[f.name])!r} here, {plain(full[f.name])!r} in the full "
            f"design" for f in fields(ExperimentSpec)
            if f.name not in skip and plain(spec[f.name]) != plain(full[f.name])]


def _verdict(row: dict, ref: dict) -> str:
    v, out = row["variant"], []
    for key, what in (("jerk_rms_cmd", "commanded jerk"), ("rho", "seam rho")):
        t = row["tests"][key]
        if t.get("p") is None or not math.isfinite(t["p"]):
            out.append(f"{what}: not measurable")
            continue
        sig = t["p"] < ALPHA
        direction = "lower" if t["lower"] else "higher"
        verdict = ("holds" if t["lower"] else "is reversed") if sig else "is not resolved"
        out.append(f"{what} {_f(t['median'])} vs {_f(t['median_ref'])} ({direction}, "
                   f"p = {t['p']:.3g}): the paper's direction {verdict}")
    s, r = row["summary"], ref["summary"]
    lo, hi = s["success_ci95"]
    rlo, rhi = r["success_ci95"]
    overlap = lo <= rhi and rlo <= hi
    out.append(f"success {s['successes']}/{s['episodes']} vs {r['successes']}/{r['episodes']}: "
               + ("no loss of success resolved (95 % intervals overlap)" if overlap else
                  ("higher than flow" if s["success_rate"] > r["success_rate"] else
                   "a loss of success (95 % intervals disjoint)")))
    return f"- **{v}** vs flow: " + "; ".join(out) + "."


def _table(rows: list[dict]) -> list[str]:
    lines = ["| variant | seeds | episodes | success (95 % Wilson CI) | success per seed | S1 | "
             "S2 | jerk cmd m/s^3 median [q25, q75] | jerk meas | SPARC | rho | infer ms | "
             "MW p jerk vs flow | MW p rho vs flow |",
             "| --- | --- | ---: | --- | --- | ---: | ---: | --- | ---: | ---: | ---: | ---: | "
             "--- | --- |"]
    for row in rows:
        s, m = row["summary"], row["summary"]["metrics"]
        lo, hi = s["success_ci95"]
        j = m["jerk_rms_cmd"]
        tests = row.get("tests", {})
        lines.append(
            f"| {row['variant']} | {','.join(map(str, row['seeds']))} | {s['episodes']} | "
            f"{s['successes']}/{s['episodes']} = {_pct(s['success_rate'])} [{_pct(lo)}, "
            f"{_pct(hi)}] | {' / '.join(_pct(x) for x in row['per_seed_success'].values())} | "
            f"{_pct(s['stage_rates']['S1'])} | {_pct(s['stage_rates']['S2'])} | "
            f"{_f(j['median'], '.1f')} [{_f(j['q25'], '.1f')}, {_f(j['q75'], '.1f')}] | "
            f"{_f(m['jerk_rms_meas']['median'], '.1f')} | {_f(m['sparc']['median'])} | "
            f"{_f(m['rho']['median'])} | {_f(row['infer_ms_median'], '.1f')} | "
            f"{_p(tests.get('jerk_rms_cmd')) if tests else '(reference)'} | "
            f"{_p(tests.get('rho')) if tests else '(reference)'} |")
    return lines


def _sweep(rows: list[dict], key: str) -> list[str]:
    lines = [f"| {key} | episodes | success | S1 | S2 | jerk cmd m/s^3 | SPARC | rho |",
             "| ---: | ---: | --- | ---: | ---: | ---: | ---: | ---: |"]
    for row in rows:
        s, m = row["summary"], row["summary"]["metrics"]
        lines.append(f"| {row[key]:g} | {s['episodes']} | {s['successes']}/{s['episodes']} = "
                     f"{_pct(s['success_rate'])} | {_pct(s['stage_rates']['S1'])} | "
                     f"{_pct(s['stage_rates']['S2'])} | {_f(m['jerk_rms_cmd']['median'], '.1f')}"
                     f" | {_f(m['sparc']['median'])} | {_f(m['rho']['median'])} |")
    return lines


def markdown(res: dict, notes: str = "") -> str:
    """The results page (module docstring); ``notes``: extra Markdown put after the
    verdicts (e.g. the K identifiability statement)."""
    spec, run = res["spec"], res["run"]
    lines = ["# Results: what the Hermite prior buys on this stack", "",
             "Generated by `hermite-vla experiment` (hermite_vla_ros/experiment/); do not edit "
             "by hand. Command:", "", "```", res["command"], "```", "",
             f"Wall time {run.get('wall_s', 0):.0f} s: the stages' wall times summed over "
             f"every resumed run (stages of one kind ran up to "
             f"{spec['parallel']} at a time, so less time elapsed) on {run.get('machine', '')}, "
             "shared with other jobs.", "",
             "## Design", "",
             f"- Demonstrations: {spec['demos']} scripted-expert episodes from scene seed "
             f"{spec['demo_seed']} on, DART noise injection {spec['dart_noise']:g} m per axis and "
             f"step (executed actions perturbed, the expert's clean chunks as labels)"
             + (", teleoperation-like variability (`--human`)" if spec["human"] else "") + ".",
             f"- Observation `{spec['observation']}`"
             + (" (proprioception + the objects' poses from the simulator: privileged "
                "simulator state, stand-in only)" if spec["observation"] == "state" else "")
             + f"; model d_model {spec['d_model']}, {spec['expert_layers']} expert layers; "
             f"{spec['steps']} steps, batch {spec['batch_size']}, lr {spec['lr']:g}; the same "
             f"data, budget and training seeds {spec['seeds']} for every variant.",
             f"- Evaluation: held-out scene seeds {spec['eval_seeds']}, up to "
             f"{spec['duration']:g} s per episode; `sync` for every run"
             + (f", `stack` on {spec['stack_episodes']} episodes for the first "
                f"{spec['stack_train_seeds']} training seed(s)" if spec["stack_episodes"] else
                ", `stack` not run") + ".",
             "- Tests: two-sided Mann-Whitney U (scipy.stats.mannwhitneyu) of each variant's "
             "per-episode values against flow's, episodes pooled over training seeds (so the "
             "training-seed variance is inside the pooled sample, not modelled separately).", ""]
    reduced = _reduced(spec)
    if reduced:
        lines += ["**Reduced design** (this machine's budget); what differs from the full "
                  "design:", ""] + [f"- {r}" for r in reduced] + [
            "", "The full design's command (a longer or GPU run):", "", "```",
            "hermite-vla " + " ".join(spec_argv(ExperimentSpec(out=spec["out"],
                                                               device="cuda", jobs=8,
                                                               parallel=2))),
            "```", "",
            "What a GPU run adds (`--device cuda`): the training stages (most of the wall "
            "time) run on the GPU, so the full budget (4000 steps, 100 demonstrations, 20 "
            "held-out seeds, the stack protocol) fits in the time this reduced run took, and "
            "the `images` observation mode (cameras only, what a real arm has) becomes "
            "affordable; evaluation still steps the MuJoCo simulator on the CPU (`--jobs` "
            "parallelises it over cores).", ""]
    for protocol, block in res["protocols"].items():
        lines += [f"## Four variants, `{protocol}` protocol", "",
                  f"{block['episodes_per_run']} episodes per training run.", ""]
        lines += _table(block["table"])
        ref = block["table"][0]
        lines += ["", "Where the paper's direction holds (alpha = 0.05):", ""]
        lines += [_verdict(row, ref) for row in block["table"][1:]] + [""]
        best = max(r["summary"]["success_rate"] for r in block["table"])
        if best < 0.5:
            lines += [f"Caveat: no variant completes the task in half of the `{protocol}` "
                      f"episodes here (best success {_pct(best)}), so the motion metrics "
                      "compare the heads on mostly failing rollouts. The paper's claim is about "
                      "policies that do the task; these numbers do not test it in that regime, "
                      "and the verdicts above are about this budget only.", ""]
    if notes:
        lines += [notes.rstrip(), ""]
    for key, title in (("lambda", "Lambda sweep (reg"), ("K", f"K sweep ({spec['k_variant']}")):
        rows = res["sweeps"][key]
        lines += [f"## {title}, first training seed, sync)", ""]
        lines += (_sweep(rows, key) if rows else [f"{key.capitalize()} sweep: not run."]) + [""]
    c = res.get("lambda0_control")
    if c:
        w = c["weights"]
        lines += ["## Paired control: reg with lambda = 0 is flow", "",
                  f"`{c['reg_lambda0']}` against `{c['flow']}` (same seed and data): network "
                  f"weights {'bit-identical' if w['identical'] else 'DIFFERENT'} "
                  f"({w['tensors']} tensors"
                  + (f"; differing: {', '.join(w['differing'][:5])}" if w["differing"] else "")
                  + f"), sync episodes {'identical' if c['episodes_identical'] else 'DIFFERENT'}"
                  f" ({c['episodes']} episodes).", ""]
    lines += ["## Commands and wall times", "", "| stage | wall s | command |",
              "| --- | ---: | --- |"]
    lines += [f"| {s['name']} | {_f(s.get('wall_s'), '.0f')} | `{s['command']}` |"
              for s in res["stages"]]
    return "\n".join(lines) + "\n"
