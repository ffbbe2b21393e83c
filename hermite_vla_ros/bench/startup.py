"""Node start-up: every node module's import time in a fresh process, and ``policy_node``'s
time to ready (local backend) with and without the prompt's embedding cached.

Imports: ``python -c`` times ``import hermite_vla_ros.nodes.<node>`` with ``perf_counter``
inside the fresh interpreter (interpreter start excluded), the median of ``repeats``
processes, and names the heavy libraries that import pulled in (scipy, torch, mujoco: each
costs 0.3-3 s here and belongs on a node's path only when the node needs it at start).
Ready: :func:`hermite_vla_ros.bench.stack.run_backend` with no timed requests (process start
-> the node's chunk-request subscription seen, minus the weight loading the node logs).
Target: ready <= 3 s apart from the weights.
"""
from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

from hermite_vla_ros.bench.common import Figure

HEAVY = ("scipy", "torch", "mujoco", "matplotlib", "sentence_transformers")
_ROOT = Path(__file__).resolve().parents[2]

_IMPORT_CODE = """import json, sys, time
t = time.perf_counter()
import {module}
dt = time.perf_counter() - t
print(json.dumps({{"s": dt, "heavy": [m for m in {heavy!r} if m in sys.modules]}}))
"""


def import_time(module: str, repeats: int = 3, timeout_s: float = 120.0) -> dict[str, Any]:
    """Median seconds to import ``module`` in a fresh interpreter over ``repeats`` processes,
    and the heavy libraries it loaded (``{"s", "all_s", "heavy"}``)."""
    times, heavy = [], []
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(  # this checkout's packages
        p for p in (str(_ROOT), os.environ.get("PYTHONPATH", "")) if p))
    for _ in range(repeats):
        out = subprocess.run([sys.executable, "-c", _IMPORT_CODE.format(module=module,
                                                                         heavy=HEAVY)],
                             capture_output=True, text=True, timeout=timeout_s, env=env)
        if out.returncode != 0:
            raise RuntimeError(f"import {module} failed: {out.stderr.strip()[-300:]}")
        row = json.loads(out.stdout.strip().splitlines()[-1])
        times.append(row["s"])
        heavy = row["heavy"]
    return {"s": statistics.median(times), "all_s": times, "heavy": heavy}


def measure(config: str = "franka_sim", startups: int = 2, repeats: int = 3,
            nodes: tuple[str, ...] | None = None) -> tuple[dict[str, Any], list[Figure]]:
    """Import time per node module and ``policy_node`` ready (local); (raw, figures)."""
    from hermite_vla_ros.bench.stack import run_backend, startup_figures
    from hermite_vla_ros.stack.processes import NODE_MODULES

    raw: dict[str, Any] = {"imports": {}}
    figs: list[Figure] = []
    for node in nodes or tuple(NODE_MODULES):
        try:
            r = import_time(NODE_MODULES[node], repeats)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            figs.append(Figure("startup", f"import {node}", float("nan"), "s",
                               note=str(exc)[:200]))
            continue
        raw["imports"][node] = r
        figs.append(Figure("startup", f"import {node} (median of {repeats})", r["s"], "s",
                           note="loads " + (", ".join(r["heavy"]) or "none of " + "/".join(HEAVY))))
    if startups > 0:
        try:
            r = run_backend(config, "local", requests=0, startups=startups)
        except (RuntimeError, TimeoutError, OSError) as exc:
            figs.append(Figure("startup", "policy_node local: not measured", float("nan"), "s",
                               note=str(exc)[:200]))
        else:
            raw["policy_node_local"] = r["startups"]
            figs += startup_figures("local", r["startups"])
    return raw, figs
