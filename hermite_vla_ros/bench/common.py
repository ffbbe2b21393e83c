"""Shared pieces of ``hermite-vla bench``: one figure of the report, percentiles, the machine.

A :class:`Figure` is one number of the report with its unit, and where one exists its anchor
(what the number is compared against: a paper figure, openpi's round trip, the copy floor)
and its target (the bound it is held to; ``met`` says whether the measurement holds it).
"""
from __future__ import annotations

import os
import platform
import queue
import re
import subprocess
import tempfile
import threading
import time
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from typing import Any, Iterator, Sequence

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


def output_tail(text: str) -> str:
    """The last non-empty line of a process's output (200 characters at most), or
    ``no output``."""
    lines = [line for line in text.strip().splitlines() if line.strip()]
    return lines[-1][:200] if lines else "no output"


@contextmanager
def listening(argv: list[str], pattern: str, what: str, timeout_s: float,
              env: dict[str, str] | None = None) -> Iterator[str]:
    """Start ``argv``; yield group 1 of the first stdout line matching ``pattern`` (its URL);
    stop it on exit (:func:`stop_process`).

    Its stdout is read by a thread, so the ``timeout_s`` (s) deadline holds even when the
    child prints nothing; the thread keeps draining the pipe while the child runs. Its
    stderr goes to a file, whose last line the errors quote.

    Raises:
        RuntimeError: the child exited before printing such a line (``what`` names it).
        TimeoutError: no such line within ``timeout_s``.
    """
    err = tempfile.TemporaryFile("w+")  # a file, not a pipe: a chatty child never blocks
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=err, text=True, env=env)
    lines: queue.Queue[str | None] = queue.Queue()

    def pump() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)  # end of output

    threading.Thread(target=pump, name=f"stdout of {what}", daemon=True).start()
    try:
        end = time.monotonic() + timeout_s
        while True:
            try:
                line = lines.get(timeout=max(0.0, end - time.monotonic()))
            except queue.Empty:
                raise TimeoutError(f"{what} not listening within {timeout_s:g} s") from None
            if line is None:  # output closed: it has exited (or is about to)
                try:
                    proc.wait(max(0.0, end - time.monotonic()))
                except subprocess.TimeoutExpired:
                    raise TimeoutError(f"{what} not listening within {timeout_s:g} s "
                                       "(it closed its output)") from None
                err.seek(0)
                raise RuntimeError(f"{what} exited with code {proc.returncode}: "
                                   f"{output_tail(err.read())}")
            m = re.search(pattern, line)
            if m:
                break
        yield m.group(1)
    finally:
        stop_process(proc)
        err.close()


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
