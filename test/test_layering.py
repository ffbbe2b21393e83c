"""docs/design.md "Layering", checked by scanning every module's imports (ast, nothing run).

- ``vla_contracts`` (the shared contract layer) imports none of ``policy_server``,
  ``robot_drivers``, ``hermite_vla_ros``, no torch and no ROS;
- ``policy_server`` and ``robot_drivers`` never import ROS, each other, nor ``hermite_vla_ros``;
- in ``hermite_vla_ros`` only the ROS shells import rclpy: the node shells (``nodes/``) and the
  modules listed in ``ROS_SHELLS``; every other module is a pure core.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
ROS_MODULES = {"rclpy", "std_msgs", "geometry_msgs", "sensor_msgs", "trajectory_msgs",
               "diagnostic_msgs", "std_srvs", "rosgraph_msgs", "builtin_interfaces",
               "launch", "launch_ros"}
PACKAGES = {"vla_contracts", "policy_server", "robot_drivers", "hermite_vla_ros"}
FORBIDDEN = {
    "vla_contracts": ROS_MODULES | {"torch", "policy_server", "robot_drivers", "hermite_vla_ros"},
    "policy_server": ROS_MODULES | {"robot_drivers", "hermite_vla_ros"},
    "robot_drivers": ROS_MODULES | {"policy_server", "hermite_vla_ros"},
}
# hermite_vla_ros modules outside nodes/ that speak ROS (rclpy): shells and their helpers.
ROS_SHELLS = {"driver/ros2_control_bridge.py", "stack/launcher.py", "stack/launch_session.py",
              "stack/runner.py", "stack/domain.py", "teleop/session.py",
              "bench/stack.py",  # runs policy_node against a bench node publishing cameras
              "bench/recorder.py",  # feeds the recorder CDR-serialised messages
              "bench/lockstep.py",  # driver + executor nodes in-process vs as processes
              "bench/executor_node_timer.py"}  # the real executor node's 1 kHz timer lateness


def _imports(path: Path) -> set[str]:
    """Top-level names of every absolute import in ``path`` (also inside functions)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module.split(".")[0])
    return out


def _modules(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def test_every_package_is_scanned():
    for package in PACKAGES:
        assert len(_modules(package)) >= 5, f"{package}: too few modules found"


@pytest.mark.parametrize("package", sorted(FORBIDDEN))
def test_forbidden_imports(package):
    bad = {str(f.relative_to(ROOT)): sorted(_imports(f) & FORBIDDEN[package])
           for f in _modules(package)}
    assert {k: v for k, v in bad.items() if v} == {}


def test_pure_cores_do_not_import_rclpy():
    pkg = ROOT / "hermite_vla_ros"
    shells = {s for s in ROS_SHELLS if (pkg / s).exists()}
    assert shells == ROS_SHELLS, f"listed ROS shells that do not exist: {ROS_SHELLS - shells}"
    cores = [f for f in _modules("hermite_vla_ros")
             if f.relative_to(pkg).parts[0] != "nodes"
             and str(f.relative_to(pkg)) not in ROS_SHELLS]
    assert len(cores) > 40
    bad = [str(f.relative_to(ROOT)) for f in cores if "rclpy" in _imports(f)]
    assert bad == []


def test_the_scan_sees_a_violation(tmp_path):
    """The scanner is not blind: it finds a forbidden import nested in a function."""
    f = tmp_path / "m.py"
    f.write_text("def f():\n    from robot_drivers.base import Driver\n    import rclpy.node\n")
    assert _imports(f) >= {"robot_drivers", "rclpy"}
