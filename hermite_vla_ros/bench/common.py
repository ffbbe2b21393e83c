"""Shared pieces of ``hermite-vla bench``: one figure of the report, percentiles, the machine.

A :class:`Figure` is one number of the report with its unit, and where one exists its anchor
(what the number is compared against: a paper figure, openpi's round trip, the copy floor)
and its target (the bound it is held to; ``met`` says whether the measurement holds it).
"""
from __future__ import annotations

import os
import platform
import subprocess
import time
from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

from hermite_vla_ros.analysis.metrics import tail_summary


@dataclass
class Figure:
    """One measured number.

    Attributes:
        section: report section (``inference``, ``server``, ``stack``, ...).
        name: what was measured (``flow p50``, ``round trip - infer p99``).
        value: the number (nan when it could not be measured; ``note`` says why).
        unit: ``ms``, ``us``, ``s``, ``x real time``, ``msg/s``, ``ratio``, ...
        anchor: the reference value beside it ("" when none exists).
        target: the bound the figure is held to, as text (``<= 1.0 ms``; "" when none).
        met: whether ``value`` holds ``target`` (None when there is no target).
        note: how it was measured or why it is missing.
    """

    section: str
    name: str
    value: float
    unit: str
    anchor: str = ""
    target: str = ""
    met: bool | None = None
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["value"] = None if not np.isfinite(self.value) else float(self.value)
        return d


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> None:
    """SIGTERM ``proc``, wait up to ``timeout_s`` s for it to exit, then SIGKILL it."""
    proc.terminate()
    try:
        proc.wait(timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def at_most(value: float, bound: float) -> bool | None:
    """``value <= bound`` (None for a missing value)."""
    return None if not np.isfinite(value) else bool(value <= bound)


def at_least(value: float, bound: float) -> bool | None:
    """``value >= bound`` (None for a missing value)."""
    return None if not np.isfinite(value) else bool(value >= bound)


def pct(values: Sequence[float], q: float) -> float:
    """The ``q``-th percentile (0..100) of ``values``; nan when empty."""
    a = np.asarray(values, dtype=float)
    return float(np.percentile(a, q)) if a.size else float("nan")


def stats(values: Sequence[float]) -> dict[str, float]:
    """p50 / p99 / mean / n of ``values`` (in their own unit;
    :func:`~hermite_vla_ros.analysis.metrics.tail_summary`)."""
    s = tail_summary(values)
    return {k: s[k] for k in ("p50", "p99", "mean", "n")}


def load_average() -> tuple[float, float, float]:
    """1, 5 and 15 minute load averages (``uptime``)."""
    try:
        return os.getloadavg()
    except OSError:
        return (float("nan"),) * 3


def machine() -> dict[str, Any]:
    """Where the report ran: CPU, cores, load, torch and CUDA device (when present)."""
    info: dict[str, Any] = {"host": platform.node(), "python": platform.python_version(),
                            "cpu": _cpu_name(), "cores": os.cpu_count(),
                            "load_at_start": load_average(),
                            "utc": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime())}
    try:
        import torch

        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
        info["cuda"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    except ImportError:
        info["torch"] = None
    return info


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"
