"""Gather the finished stages' reports into the results data (``docs/results.json``)."""
from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from hermite_vla_ros.analysis.analyze import _clean
from hermite_vla_ros.experiment.plan import ExperimentSpec, Stage, spec_argv
from hermite_vla_ros.experiment.stats import (TESTED, episodes_of, paired_control, sweep_table,
                                               variant_table)

__all__ = ["collect", "SCHEMA_VERSION"]

SCHEMA_VERSION = 1


def _reports(stages: list[Stage]) -> dict[tuple[str, str], dict]:
    """``{(protocol, run name): eval.json}`` of every eval stage."""
    out = {}
    for st in stages:
        if st.kind == "eval":
            out[(st.info["protocol"], st.info["name"])] = json.loads(
                (Path(st.output) / "eval.json").read_text())
    return out


def collect(spec: ExperimentSpec, stages: list[Stage], records: list[dict], meta: dict,
            default_lambda: float, default_k: int) -> dict:
    """The results: design, commands, per-protocol variant tables with tests, sweeps and the
    lambda = 0 control (JSON-ready).

    Args:
        meta: commit, wall times, machine and the like, copied under ``"run"``.
    """
    reports = _reports(stages)
    trains = {st.info["name"]: st for st in stages if st.kind == "train"}
    protocols = {}
    for protocol in sorted({p for p, _ in reports}, key=("sync", "stack").index):
        per_variant: dict[str, dict[int, list]] = {}
        for (p, name), rep in reports.items():
            info = trains[name].info
            if p == protocol and "main" in info["groups"]:
                per_variant.setdefault(info["variant"], {})[info["seed"]] = episodes_of(rep)
        order = [v for v in spec.variants if v in per_variant]
        protocols[protocol] = {
            "episodes_per_run": len(next(iter(next(iter(per_variant.values())).values()))),
            "table": variant_table({v: per_variant[v] for v in order}),
        }
    sweeps = {}
    for group, key, value_of in (("lambda", "lambda", lambda i: i["lambda_hermite"]),
                                 ("k", "K", lambda i: default_k if i["K"] is None else i["K"])):
        points = [(value_of(st.info), episodes_of(reports[("sync", n)]))
                  for n, st in trains.items() if group in st.info["groups"]]
        sweeps[key] = sweep_table(sorted(points, key=lambda p: p[0]), key)
    control = None
    s0 = spec.seeds[0]
    reg0 = next((n for n, st in trains.items() if st.info["variant"] == "reg"
                 and st.info["lambda_hermite"] == 0.0 and st.info["seed"] == s0), None)
    if reg0 is not None and f"flow_s{s0}" in trains:
        control = {"flow": f"flow_s{s0}", "reg_lambda0": reg0,
                   **paired_control(Path(trains[f"flow_s{s0}"].output) / "final",
                                    Path(trains[reg0].output) / "final",
                                    episodes_of(reports[("sync", f"flow_s{s0}")]),
                                    episodes_of(reports[("sync", reg0)]))}
    return _clean({"schema_version": SCHEMA_VERSION,
            "command": "hermite-vla " + " ".join(spec_argv(spec)),
            "spec": asdict(spec), "default_lambda": default_lambda, "default_K": default_k,
            "run": meta, "tested_metrics": TESTED, "protocols": protocols, "sweeps": sweeps,
            "lambda0_control": control,
            "stages": [{k: r[k] for k in ("name", "command", "wall_s", "resumed_from",
                                          "finished_utc", "skipped") if k in r}
                       for r in records]})
