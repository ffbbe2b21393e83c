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


CLI = "hermite_vla_ros.cli"
"""Argument parsing only: library modules (everything in hermite_vla_ros outside ``cli/``)
never import it; measurement and other helpers the CLI uses live in library modules."""


def _dotted_imports(path: Path, package: str) -> set[str]:
    """Dotted names of every import in ``path`` (``package``: the module's own package, for
    relative imports), including ``from a import b`` as ``a.b``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = package.split(".")[:len(package.split(".")) - node.level + 1] \
                if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out |= {mod} | {f"{mod}.{a.name}" for a in node.names}
    return out


def _imports_cli(path: Path) -> bool:
    package = ".".join(path.relative_to(ROOT).parent.parts)
    return any(n == CLI or n.startswith(CLI + ".") for n in _dotted_imports(path, package))


def test_library_modules_do_not_import_the_cli():
    pkg = ROOT / "hermite_vla_ros"
    library = [f for f in _modules("hermite_vla_ros") if f.relative_to(pkg).parts[0] != "cli"]
    assert len(library) > 40
    assert [str(f.relative_to(ROOT)) for f in library if _imports_cli(f)] == []


def test_the_cli_scan_sees_absolute_and_relative_imports(tmp_path):
    pkg = tmp_path / "hermite_vla_ros" / "bench"
    pkg.mkdir(parents=True)
    for i, text in enumerate(["from hermite_vla_ros.cli.bench_server import _stats\n",
                              "def f():\n    from ..cli import json_output\n",
                              "import hermite_vla_ros.cli.main\n"]):
        (pkg / f"m{i}.py").write_text(text)
    package = "hermite_vla_ros.bench"
    assert all(any(n.startswith(CLI) for n in _dotted_imports(pkg / f"m{i}.py", package))
               for i in range(3))
    (pkg / "ok.py").write_text("from ..executor import config\nfrom . import common\n")
    assert not any(n.startswith(CLI) for n in _dotted_imports(pkg / "ok.py", package))
