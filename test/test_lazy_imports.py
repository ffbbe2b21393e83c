"""Node start-up imports: scipy stays out of every node's import path until a function that
needs it runs, so policy_node is ready within 3 s apart from the weights (docs/performance.md)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

NODE_MODULES = ["hermite_vla_ros.config", "hermite_vla_ros.nodes.policy_node",
                "hermite_vla_ros.nodes.chunk_executor_node", "hermite_vla_ros.nodes.driver_node",
                "hermite_vla_ros.nodes.recorder_node", "hermite_vla_ros.nodes.teleop_node",
                "hermite_vla_ros.nodes.foxglove_bridge_node"]


def _run(code: str) -> list[str]:
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


def test_node_modules_do_not_import_scipy() -> None:
    code = ("import importlib, sys\n"
            f"for m in {NODE_MODULES!r}:\n"
            "    importlib.import_module(m)\n"
            "    print(m, 'scipy' in sys.modules)\n")
    words = _run(code)
    loaded = {m: flag for m, flag in zip(words[::2], words[1::2])}
    assert set(loaded) == set(NODE_MODULES)
    assert [m for m, flag in loaded.items() if flag != "False"] == []


def test_rotation_conversion_needs_no_scipy() -> None:
    """The Euler conversion gives scipy's ``from_euler("xyz")`` without importing scipy."""
    code = ("import sys, numpy as np\n"
            "from vla_contracts.rotations import euler_xyz_to_quat\n"
            "e = np.random.default_rng(0).uniform(-3, 3, (5, 2, 3))\n"
            "q = euler_xyz_to_quat(e)\n"
            "before = 'scipy' in sys.modules\n"
            "from scipy.spatial.transform import Rotation\n"
            "ref = Rotation.from_euler('xyz', e.reshape(-1, 3)).as_quat().reshape(5, 2, 4)\n"
            "print(before, np.array_equal(q, ref), q.shape)\n")
    before, same, *shape = _run(code)
    assert (before, same) == ("False", "True")
    assert "".join(shape) == "(5,2,4)"
