"""``colcon build`` produces the layout ``ros2 run hermite_vla_ros <node>`` resolves: the
package in the ament index and each node executable under ``lib/hermite_vla_ros``."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
NODES = ["policy_node", "chunk_executor_node", "driver_node", "recorder_node", "teleop_node",
         "foxglove_bridge_node"]


def _setup_entry_points() -> list[str]:
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "NODES":
            return [k.value for k in node.value.keys]
    raise AssertionError("setup.py has no NODES table")


@pytest.fixture(scope="module")
def install_tree(tmp_path_factory) -> Path:
    base = tmp_path_factory.mktemp("colcon")
    colcon = Path(sys.executable).parent / "colcon"
    proc = subprocess.run(
        [str(colcon), "--log-base", str(base / "log"), "build", "--base-paths", str(ROOT),
         "--build-base", str(base / "build"), "--install-base", str(base / "install")],
        cwd=base, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return base / "install"


def test_setup_declares_every_node():
    assert sorted(_setup_entry_points()) == sorted(NODES)


def test_ament_index_resolves_executables_like_ros2_run(install_tree, monkeypatch):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    monkeypatch.setenv("AMENT_PREFIX_PATH", str(install_tree / "hermite_vla_ros"))
    prefix = Path(get_package_prefix("hermite_vla_ros"))
    assert (prefix / "share/ament_index/resource_index/packages/hermite_vla_ros").is_file()
    share = Path(get_package_share_directory("hermite_vla_ros"))
    assert (share / "package.xml").is_file()
    assert (share / "config/franka_sim.yaml").is_file()
    # ros2run: <prefix>/lib/<package>/<executable>, must be an executable file
    for exe in NODES + ["hermite-vla"]:
        path = prefix / "lib" / "hermite_vla_ros" / exe
        assert path.is_file() and os.access(path, os.X_OK), path


def test_installed_executable_runs(install_tree):
    prefix = install_tree / "hermite_vla_ros"
    site = next(prefix.glob("lib/python3*/site-packages"))
    env = dict(os.environ, PYTHONPATH=str(site))
    out = subprocess.run(
        [str(prefix / "lib/hermite_vla_ros/hermite-vla"), "spectrum", "--T", "10", "--K", "2", "--json"],
        cwd=install_tree, env=env, capture_output=True, text=True, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    assert '"identifiable": true' in out.stdout
