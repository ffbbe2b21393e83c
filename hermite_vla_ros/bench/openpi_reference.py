"""The openpi anchor of the server section, measured in the same run: a reference server of
openpi's shape beside ours, both driven by the official ``openpi-client``.

``openpi-client`` pins numpy < 2, so it never enters the project's environment: the reference
server (:mod:`hermite_vla_ros.bench.openpi_ref_server`) and the client
(:mod:`hermite_vla_ros.bench.openpi_ref_driver`) run in a virtual environment of their own,
made on demand under ``~/.cache/hermite_vla_ros/openpi_ref_venv`` (``$HERMITE_VLA_OPENPI_VENV``
overrides the place) with ``python -m venv`` and ``pip install openpi-client``. When it cannot
be made (offline, no pip), :class:`ReferenceUnavailable` says why and the figures are skipped
with that reason.

The figure (:func:`ratios`): per round, ours' p50 and p99 of (client wall time minus the
server's reported ``infer_ms``) over the reference's; the median of the rounds' ratios.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from hermite_vla_ros.bench.common import listening, output_tail
from hermite_vla_ros.bench.server_timing import stats

OPENPI_CLIENT = ("openpi-client==0.1.2", "typing_extensions")
"""What the reference environment installs: the official client (with its msgpack_numpy),
and ``typing_extensions``, which its ``websocket_client_policy`` imports without declaring."""
REFERENCE = "reference"
"""The reference server's name in :func:`side_by_side` results."""
_HERE = Path(__file__).resolve().parent
_READY = ".hermite_vla_ready"  # written once the environment imports openpi-client


class ReferenceUnavailable(RuntimeError):
    """The reference environment cannot be made or used; the message says why."""


def venv_dir() -> Path:
    """Where the reference environment lives (``$HERMITE_VLA_OPENPI_VENV`` or the cache)."""
    env = os.environ.get("HERMITE_VLA_OPENPI_VENV")
    return Path(env) if env else Path.home() / ".cache" / "hermite_vla_ros" / "openpi_ref_venv"


def _clean_env() -> dict[str, str]:
    """This environment without ``PYTHONPATH`` (the reference imports nothing of ours)."""
    return {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}


def reference_python(create: bool = True, timeout_s: float = 600.0) -> Path:
    """The reference environment's python, made first when missing and ``create``.

    Raises:
        ReferenceUnavailable: missing and not ``create``, or ``venv`` / ``pip`` failed (the
            reason is the tool's last line, e.g. no network).
    """
    root = venv_dir()
    py = root / "bin" / "python"
    marker = root / _READY
    if py.exists() and marker.exists() and marker.read_text().strip() == " ".join(OPENPI_CLIENT):
        return py
    if not create:
        raise ReferenceUnavailable(f"no openpi reference environment at {root} (bench makes "
                                   f"it with 'pip install {' '.join(OPENPI_CLIENT)}')")
    steps = [[sys.executable, "-m", "venv", "--clear", str(root)],
             [str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
              *OPENPI_CLIENT],
             [str(py), "-c", "import numpy, openpi_client.websocket_client_policy, "
                             "openpi_client.msgpack_numpy, websockets.asyncio.server"]]
    for argv in steps:
        try:
            proc = subprocess.run(argv, capture_output=True, text=True, timeout=timeout_s,
                                  env=_clean_env())
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise ReferenceUnavailable(f"cannot make the openpi reference environment: "
                                       f"{' '.join(argv[1:3])}: {exc}") from None
        if proc.returncode != 0:
            raise ReferenceUnavailable(f"cannot make the openpi reference environment at "
                                       f"{root}: {' '.join(argv[1:4])} failed: "
                                       f"{output_tail(proc.stderr or proc.stdout)}")
    marker.write_text(" ".join(OPENPI_CLIENT) + "\n")
    return py


def served_reference(python: Path, action_spec: dict, timeout_s: float = 60.0):
    """The reference server (instant policy answering zeros of ``action_spec``'s T x D) in
    the reference environment; a context manager yielding its ``ws://`` URL."""
    layout = {"T": int(action_spec["T"]), "D": int(action_spec["D"])}
    return listening([str(python), str(_HERE / "openpi_ref_server.py"), json.dumps(layout)],
                      r"reference serving on (ws://[0-9.]+:[0-9]+)", "the openpi reference "
                      "server", timeout_s, _clean_env())


def side_by_side(python: Path, servers: dict[str, str], observations: dict[str, dict],
                 requests: int, rounds: int = 3, warmup: int = 20,
                 timeout_s: float = 1800.0) -> dict[str, list[dict[str, Any]]]:
    """The official client sends each observation to every server, interleaved one request
    at a time, ``requests`` per server and round (``warmup`` more first). Returns, per
    observation, per round, per server: ``overhead_ms`` (wall minus reported infer_ms, one
    per answered request) and ``answered``."""
    from policy_server.server.codec import packb

    with tempfile.TemporaryDirectory(prefix="hvr_openpi_ref_") as tmp:
        files = {}
        for name, obs in observations.items():
            files[name] = str(Path(tmp) / f"{name}.msgpack")
            Path(files[name]).write_bytes(packb(obs))
        plan = Path(tmp) / "plan.json"
        plan.write_text(json.dumps({"servers": servers, "observations": files,
                                    "requests": int(requests), "rounds": int(rounds),
                                    "warmup": int(warmup)}))
        proc = subprocess.run([str(python), str(_HERE / "openpi_ref_driver.py"), str(plan)],
                              capture_output=True, text=True, timeout=timeout_s,
                              env=_clean_env())
    if proc.returncode != 0:
        raise RuntimeError(f"the openpi client driver failed: {output_tail(proc.stderr)}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def ratios(rounds: list[dict[str, Any]], server: str,
           reference: str = REFERENCE) -> dict[str, Any]:
    """``server`` against ``reference`` over :func:`side_by_side` rounds of one observation:
    each round's p50 / p99 (ms) of both and their ratios, and the medians of the ratios."""
    per_round = []
    for r in rounds:
        ours, ref = stats(r[server]["overhead_ms"]), stats(r[reference]["overhead_ms"])
        row = {"ours_p50_ms": ours["p50_ms"], "ours_p99_ms": ours["p99_ms"],
               "ref_p50_ms": ref["p50_ms"], "ref_p99_ms": ref["p99_ms"],
               "answered": int(r[server]["answered"]), "ref_answered": int(r[reference]["answered"])}
        row["p50_ratio"] = row["ours_p50_ms"] / row["ref_p50_ms"]
        row["p99_ratio"] = row["ours_p99_ms"] / row["ref_p99_ms"]
        per_round.append(row)
    med = {k: float(np.median([row[k] for row in per_round]))
           for k in ("p50_ratio", "p99_ratio", "ours_p50_ms", "ours_p99_ms", "ref_p50_ms",
                     "ref_p99_ms")}
    return {**med, "rounds": per_round,
            "answered": sum(row["answered"] for row in per_round),
            "ref_answered": sum(row["ref_answered"] for row in per_round)}
