"""Checkpoints written before the head registry load and give bit-identical outputs after it.

The reference comes from the code itself as it was before the heads became plug-ins: the
test takes that revision's ``policy_server`` and ``vla_contracts`` from git history (the last
revision whose ``nets.py`` still held the ``NETS`` dict), runs ``head_outputs_recorder.py``
with it, then runs the same recorder with the current code. The old code writes untrained
checkpoints per built-in head (the models tests' tiny configuration and test/tiny_model.py's);
both versions load those and the bundled
``models/franka_sim_state_ch`` and record sampled chunks (plain, batched, real-time chunking
guided and hard) and, for the tiny checkpoints, the loss terms and gradients on fixed seeds.
Every array must be equal bit for bit, and freshly created checkpoints must hold the same
weights. Skipped, with the reason, outside a git checkout with that history.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tarfile
from io import BytesIO
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parent.parent
RECORDER = Path(__file__).resolve().parent / "head_outputs_recorder.py"
BUNDLED = ROOT / "models" / "franka_sim_state_ch"
MARK_FILE = "policy_server/models/nets.py"
MARK = 'NETS: dict[str, type[PolicyNet]] = {"flow": FlowNet'
"""A line only the pre-registry ``nets.py`` had: the revision before the one that removed it
is the old code."""


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout


def _legacy_revision() -> str:
    try:
        removed = _git("log", "-1", "--format=%H", "-S", MARK, "--", MARK_FILE).strip()
        old = f"{removed}^" if removed else ""
        if old and MARK in _git("show", f"{old}:{MARK_FILE}"):
            return old
    except (OSError, subprocess.CalledProcessError):
        pass
    pytest.skip("needs a git checkout with the history of the pre-registry heads "
                f"({MARK_FILE} holding the NETS dict)")


def _extract(rev: str, dest: Path) -> Path:
    data = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "policy_server",
                           "vla_contracts"], check=True, capture_output=True).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")
    return dest


def _record(tree: Path, create: Path, load: Path, out: Path) -> dict[str, np.ndarray]:
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.run([sys.executable, str(RECORDER), str(create), str(load), str(BUNDLED),
                           str(out)], cwd=str(out.parent), env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, f"recorder failed with {tree}:\n{proc.stderr[-3000:]}"
    with np.load(out) as f:
        return {k: f[k] for k in f.files}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    if not BUNDLED.is_dir():
        pytest.skip("no bundled checkpoint in this checkout")
    rev = _legacy_revision()
    tmp = tmp_path_factory.mktemp("legacy")
    old_tree = _extract(rev, tmp / "old_tree")
    old = _record(old_tree, tmp / "old_ck", tmp / "old_ck", tmp / "old.npz")
    new = _record(ROOT, tmp / "new_ck", tmp / "old_ck", tmp / "new.npz")
    return old, new, tmp


def test_old_checkpoints_give_bit_identical_outputs(recorded):
    old, new, _ = recorded
    assert sorted(new) == sorted(old)
    for head in ("flow", "reg", "ch", "dh"):  # every head and fixture was recorded
        assert f"{head}/plain0" in old and f"node_{head}/grad_net.encoder.norm.weight" in old
    assert "bundled/plain0" in old
    assert any(k.startswith("reg/grad_aux.") for k in old)  # Reg's auxiliary head learns
    assert "dh/guided_refused" in old and "ch/guided" in old and "bundled/hard" in old
    differ = [k for k in old if old[k].dtype != new[k].dtype or old[k].shape != new[k].shape
              or not np.array_equal(old[k], new[k])]
    assert differ == []


def test_fresh_checkpoints_hold_the_same_weights(recorded):
    _, _, tmp = recorded
    for head in ("flow", "reg", "ch", "dh", "node_flow", "node_reg", "node_ch", "node_dh"):
        for name in ("model.safetensors", "stats.safetensors"):
            a = (tmp / "old_ck" / head / name).read_bytes()
            b = (tmp / "new_ck" / head / name).read_bytes()
            assert a == b, f"{head}/{name} differs"
