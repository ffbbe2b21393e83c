"""``hermite-vla spectrum`` and the dispatcher, run as the installed console script."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from policy_server.hermite import hermite_operator

CLI = str(Path(sys.executable).parent / "hermite-vla")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([CLI, *args], capture_output=True, text=True, timeout=120)


def test_spectrum_json_identifiable():
    out = _run("spectrum", "--T", "10", "--K", "2", "--json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert set(d) >= {"T", "K", "segment_samples", "sigma_min", "sigma_max", "cond", "identifiable"}
    sv = np.linalg.svd(hermite_operator(10, 2).H, compute_uv=False)
    assert d["segment_samples"] == [4, 6] and d["identifiable"] is True
    assert abs(d["sigma_min"] - sv[-1]) < 1e-12 and abs(d["cond"] - sv[0] / sv[-1]) < 1e-9


def test_spectrum_json_rank_deficient():
    d = json.loads(_run("spectrum", "--T", "7", "--K", "2", "--json").stdout)
    assert d["sigma_min"] == 0.0 and float(d["cond"]) == float("inf") and d["identifiable"] is False


def test_spectrum_text_and_bad_input():
    out = _run("spectrum", "--T", "50", "--K", "2")
    assert out.returncode == 0 and "condition number" in out.stdout
    bad = _run("spectrum", "--T", "3", "--K", "5")
    assert bad.returncode == 2 and "K=5" in bad.stdout


def test_help_lists_subcommands():
    out = _run("--help")
    assert out.returncode == 0 and "spectrum" in out.stdout
