"""``--json`` convention: stdout carries exactly one JSON object (so ``... --json | jq``
works); progress and logs go to stderr. One real run per subcommand that has ``--json``
(each as its own process, the way a shell pipes it), with the smallest inputs it takes.

Before: ``hermite-vla stack --json`` printed its ``[stack] ...`` progress lines on stdout
ahead of the object. ``stack --json`` itself is checked the same way (the whole stdout
parsed as one object) by the stack runs of test/test_foxglove_live.py and
test/test_openpi_no_spec_server.py, so this file does not start a third stack."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hermite_vla_ros.cli.main import SUBCOMMANDS
from test_dataset_bags import write_stack_bag
from test_training_cli import _config

ROOT = Path(__file__).resolve().parent.parent
NONE, RUCKIG = "bags/sample_none", "bags/sample_ruckig"
pytestmark = pytest.mark.timeout(600)

# subcommand -> arguments (``{tmp}`` is the test's temporary directory); each gets --json
CASES: dict[str, list[str]] = {
    "spectrum": ["--T", "10", "--K", "2"],
    "analyze": [NONE],
    "compare": [NONE, RUCKIG, "--out", "{tmp}/cmp"],
    "replay": [NONE, "--blend", "ruckig", "--config", "bags/sample_none.config.yaml"],
    "bench-analysis": ["--minutes", "0.1", "--repeats", "1", "--target", "1"],
    "bench-executor": ["--seconds", "1", "--rates", "0", "--strategies", "none"],
    "bench-server": ["--image-size", "32", "--requests", "2", "--per-client", "1", "--clients",
                     "1", "--rounds", "1", "--variant", "reg", "--config", "{tmp}/small.yaml"],
    "bench-policy": ["--config", "{tmp}/small.yaml", "--variants", "reg", "--iters", "1",
                     "--warmup", "0", "--device", "cpu"],
    "demos": ["--config", "config/franka_sim.yaml", "--episodes", "1", "--out", "{tmp}/demos",
              "--no-cameras"],
    "export-lerobot": ["{tmp}/bag", "--out", "{tmp}/lerobot", "--config", "{tmp}/small.yaml"],
    "eval": ["--checkpoint", "expert", "--episodes", "1", "--duration", "2", "--out", "{tmp}/ev"],
}
COVERED_ELSEWHERE = {"stack": "test_foxglove_live.py, test_openpi_no_spec_server.py",
                     "record-demos": "test_teleop_e2e.py",
                     "bench": "test_bench_report.py"}


def _has_json_flag(module: str) -> bool:
    source = (ROOT / "hermite_vla_ros" / "cli" / f"{module}.py").read_text()
    return '"--json"' in source


def test_every_subcommand_with_json_is_covered():
    with_json = {name for name, (module, _help) in SUBCOMMANDS.items()
                 if (ROOT / "hermite_vla_ros" / "cli" / f"{module}.py").exists()
                 and _has_json_flag(module)}
    assert with_json <= set(CASES) | set(COVERED_ELSEWHERE), sorted(with_json - set(CASES))


@pytest.mark.parametrize("name", sorted(CASES))
def test_stdout_is_exactly_one_json_object(name, tmp_path, ros_domain):
    _ctx, domain = ros_domain
    _config(tmp_path).rename(tmp_path / "small.yaml")  # a small model, one camera
    write_stack_bag(tmp_path / "bag")  # a synthetic stack bag (two episodes)
    args = [a.replace("{tmp}", str(tmp_path)) for a in CASES[name]]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    proc = subprocess.run([sys.executable, "-m", "hermite_vla_ros.cli.main", name, *args, "--json"],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, f"{name} failed ({proc.returncode}):\n{proc.stderr[-3000:]}"
    lines = proc.stdout.splitlines()
    assert len(lines) == 1, f"{name}: stdout has {len(lines)} lines:\n{proc.stdout[:2000]}"
    obj = json.loads(lines[0])
    assert isinstance(obj, dict) and obj, obj
