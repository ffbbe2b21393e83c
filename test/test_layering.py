"""docs/design.md "Layering", checked by scanning every module's imports (ast, nothing run).

- ``vla_contracts`` (the shared contract layer) imports none of ``policy_server``,
  ``robot_drivers``, ``hermite_vla_ros``, no torch and no ROS;
- ``policy_server`` and ``robot_drivers`` never import ROS, each other, nor ``hermite_vla_ros``;
- in ``hermite_vla_ros`` only the ROS shells import rclpy: the node shells (``nodes/``) and the
  modules listed in ``ROS_SHELLS``; every other module is a pure core;
- no module of ``hermite_vla_ros/executor`` is on an import cycle, counting every import:
  ``TYPE_CHECKING`` blocks and imports inside functions (a lazy module ``__getattr__``) too;
- a seam strategy (a module in ``executor/seams`` named in its names table) imports no other
  strategy: what two strategies share lives in a module no strategy owns.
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


EXECUTOR = "hermite_vla_ros.executor"


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _known(name: str, modules: set[str]) -> str | None:
    """``name`` or its nearest parent that is a module of ``modules``."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name or None


def import_graph(root: Path, packages: set[str]) -> dict[str, set[str]]:
    """Module -> the modules it imports (any import anywhere in the file, relative ones
    resolved; ``from a import b`` is ``a.b`` where that is a module; importing ``a.b.c`` also
    runs the packages ``a`` and ``a.b``)."""
    files = {_module_name(f, root): f for pkg in packages for f in sorted((root / pkg).rglob("*.py"))}
    modules = set(files)
    graph: dict[str, set[str]] = {}
    for name, f in files.items():
        is_pkg = f.name == "__init__.py"
        here = name if is_pkg else name.rpartition(".")[0]
        out: set[str] = set()
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    up = here.split(".")[:len(here.split(".")) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else base
                           for a in node.names]
            for t in targets:
                m = _known(t, modules)
                while m:
                    if m != name:
                        out.add(m)
                    m = _known(m.rpartition(".")[0], modules)
        graph[name] = out
    return graph


def cycles_through(graph: dict[str, set[str]], prefix: str) -> list[list[str]]:
    """The strongly connected components (Tarjan) with more than one module that contain a
    module named ``prefix`` or below it, each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 and any(c == prefix or c.startswith(prefix + ".") for c in comp):
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_through_the_executor():
    graph = import_graph(ROOT, PACKAGES)
    assert any(m.startswith(EXECUTOR + ".seams.") for m in graph), "executor modules not scanned"
    assert cycles_through(graph, EXECUTOR) == []


def test_the_cycle_scan_sees_lazy_and_type_checking_imports(tmp_path):
    """The cycle scan is not blind: a ``TYPE_CHECKING`` import and a function-level import
    (a module ``__getattr__``) each close a cycle it reports."""
    pkg = tmp_path / "p"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("from p.b import x\n")
    (pkg / "b.py").write_text("from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n"
                              "    from p import a\nx = 1\n")
    (pkg / "c.py").write_text("import p.d\n")
    (pkg / "d.py").write_text("def __getattr__(name):\n    from . import c\n    return c\n")
    (pkg / "e.py").write_text("import p.a\n")
    got = cycles_through(import_graph(tmp_path, {"p"}), "p")
    assert sorted(got) == [["p.a", "p.b"], ["p.c", "p.d"]]


def test_strategies_import_no_other_strategy():
    from hermite_vla_ros.executor.seams.names import STRATEGY_MODULES

    graph = import_graph(ROOT, PACKAGES)
    mods = {f"{EXECUTOR}.seams.{m}" for m in STRATEGY_MODULES.values()}
    assert all(m in graph for m in mods), f"a strategy module is missing: {sorted(mods - set(graph))}"
    shared = {m: sorted(graph[m] & (mods - {m})) for m in mods}
    assert {m: v for m, v in shared.items() if v} == {}


def _defined(path: Path) -> set[str]:
    """Top-level names a module defines itself (functions, classes, assignments)."""
    out: set[str] = set()
    for node in ast.parse(path.read_text(), filename=str(path)).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out.add(node.name)
        elif isinstance(node, ast.Assign):
            out |= {t.id for t in node.targets if isinstance(t, ast.Name)}
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out.add(node.target.id)
    return out


def reexports(root: Path, packages: set[str], prefix: str) -> list[str]:
    """``module: name`` for every ``from <module under prefix> import name`` (anywhere in the
    packages) where the module does not define ``name`` itself (nor is it a submodule), and
    every module under ``prefix`` with a module-level ``__getattr__``: re-export shims."""
    files = {_module_name(f, root): f for pkg in packages for f in sorted((root / pkg).rglob("*.py"))}
    bad = [f"{m}: __getattr__" for m, f in files.items()
           if (m == prefix or m.startswith(prefix + ".")) and "__getattr__" in _defined(f)]
    for f in files.values():
        for node in ast.walk(ast.parse(f.read_text(), filename=str(f))):
            if not (isinstance(node, ast.ImportFrom) and node.level == 0 and node.module
                    and (node.module == prefix or node.module.startswith(prefix + "."))
                    and node.module in files):
                continue
            own = _defined(files[node.module])
            bad += [f"{node.module}: {a.name} (imported in {f.relative_to(root)})"
                    for a in node.names if a.name not in own
                    and f"{node.module}.{a.name}" not in files]
    return sorted(set(bad))


def test_no_reexport_shims_in_the_executor():
    """Every name is imported from the executor module that defines it: no module
    ``__getattr__`` and no names passed on from another module."""
    assert reexports(ROOT, PACKAGES, EXECUTOR) == []


def test_the_shim_scan_sees_a_reexport(tmp_path):
    pkg = tmp_path / "p"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "a.py").write_text("X = 1\n")
    (pkg / "b.py").write_text("from p.a import X\ndef __getattr__(name):\n    return X\n")
    (pkg / "c.py").write_text("from p.b import X\nfrom p.a import X as Y\n")
    assert reexports(tmp_path, {"p"}, "p") == ["p.b: X (imported in p/c.py)", "p.b: __getattr__"]
