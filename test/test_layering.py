"""DESIGN.md layering: policy_server/ and robot_drivers/ never import ROS; the pure cores of
hermite_vla_ros never import rclpy (only node shells, the ros2_control bridge and the stack
launcher/runner speak ROS)."""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ROS_MODULES = ("rclpy", "std_msgs", "geometry_msgs", "sensor_msgs", "trajectory_msgs",
               "diagnostic_msgs", "std_srvs", "rosgraph_msgs", "builtin_interfaces")
PURE_CORES = ["executor", "analysis", "recorder", "config.py", "config_schema.py",
              "observation.py", "topics.py", "ros_env.py", "stack/episode.py",
              "stack/config.py", "stack/processes.py"]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def _files(*parts: str) -> list[Path]:
    files = []
    for part in parts:
        p = ROOT / part
        files += sorted(p.rglob("*.py")) if p.is_dir() else [p]
    return files


@pytest.mark.parametrize("package", ["policy_server", "robot_drivers"])
def test_no_ros_below_the_shell(package):
    bad = {str(f.relative_to(ROOT)): sorted(_imports(f) & set(ROS_MODULES))
           for f in _files(package)}
    assert {k: v for k, v in bad.items() if v} == {}


def test_pure_cores_do_not_import_rclpy():
    files = _files(*[f"hermite_vla_ros/{c}" for c in PURE_CORES])
    assert len(files) > 20
    bad = [str(f.relative_to(ROOT)) for f in files if "rclpy" in _imports(f)]
    assert bad == []
