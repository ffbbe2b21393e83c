"""The quick tier's lists (slow_tests.py, the ROS auto-mark in conftest.py) name only what
exists, and the marks land: a stale name would silently put a slow test back into
``scripts/test.sh --quick``; and its hypothesis profile caps the example counts."""
from __future__ import annotations

import ast
from pathlib import Path

from slow_tests import SLOW, SLOW_FIXTURES

HERE = Path(__file__).resolve().parent


def _defs(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    return {n.name for n in ast.walk(tree) if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}


def test_every_listed_slow_test_exists():
    missing = {m: sorted(names - _defs(HERE / f"{m}.py")) for m, names in SLOW.items()
               if (HERE / f"{m}.py").exists()}
    assert [m for m in SLOW if not (HERE / f"{m}.py").exists()] == []
    assert {m: v for m, v in missing.items() if v} == {}
    every_def = set().union(*(_defs(f) for f in HERE.glob("*.py")))
    assert SLOW_FIXTURES <= every_def, sorted(SLOW_FIXTURES - every_def)


def test_the_marks_land():
    slow, ros = _marks()
    assert "test_executor_after_tick.py::test_seam_plans_leave_the_seam_tick[hermite-HermiteBlend]" in slow
    assert any(k.startswith("test_executor_after_tick.py::test_after_tick_changes_no_command[")
               for k in slow)  # every parametrisation
    assert "test_cli_json_stdout.py::test_stdout_is_exactly_one_json_object[analyze]" in ros
    assert "test_cli_json_stdout.py::test_every_subcommand_with_json_is_covered" not in ros
    assert any(k.startswith("test_chunk_intake.py::") for k in ros)  # its module imports rclpy
    assert not any(k.startswith("test_executor_limiter.py::") for k in slow | ros)


def _marks() -> tuple[set[str], set[str]]:
    """Node ids (relative to test/) of the collected items marked slow / ros: collects
    test/ in a child pytest (``--collect-only``) reading the marks back."""
    import subprocess
    import sys

    code = ("import sys, pytest\n"
            "class P:\n"
            "    def pytest_collection_finish(self, session):\n"
            "        for i in session.items:\n"
            "            m = {k.name for k in i.iter_markers()} & {'slow', 'ros'}\n"
            "            for name in sorted(m): print('MARK', name, i.nodeid.split('test/', 1)[-1])\n"
            "sys.exit(pytest.main(['-q', '--collect-only', '-p', 'no:cacheprovider',\n"
            "                      'test/test_executor_after_tick.py', 'test/test_chunk_intake.py',\n"
            "                      'test/test_cli_json_stdout.py', 'test/test_executor_limiter.py'],\n"
            "                     plugins=[P()]))\n")
    proc = subprocess.run([sys.executable, "-c", code], cwd=HERE.parent, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    marks = [line.split(" ", 2)[1:] for line in proc.stdout.splitlines() if line.startswith("MARK ")]
    return ({n for k, n in marks if k == "slow"}, {n for k, n in marks if k == "ros"})


def test_the_quick_profile_caps_explicit_example_counts():
    from hypothesis import settings

    from property_examples import QUICK_EXAMPLES, QUICK_PROFILE, examples

    before = settings.get_current_profile_name()
    try:
        settings.load_profile("default")
        assert examples(300) == 300
        settings.load_profile(QUICK_PROFILE)
        assert QUICK_EXAMPLES >= 10 and examples(300) == QUICK_EXAMPLES and examples(4) == 4
        assert settings().max_examples == QUICK_EXAMPLES  # tests without their own count
    finally:
        settings.load_profile(before)
