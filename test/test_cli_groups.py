"""The grouped command line (``bench`` / ``bag`` / ``data``): every old flat name still runs
its command and says, in one stderr line, where it moved; a bare ``bench`` is ``bench all``;
every ``hermite-vla WORD`` written in scripts/, docs/ and test/ still names a command."""
from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

from hermite_vla_ros.cli.main import ALIASES, COMMANDS, DEFAULTS, GROUPS, SUBCOMMANDS, main

ROOT = Path(__file__).resolve().parent.parent


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    try:
        rc = main(argv)
    except SystemExit as exc:  # --help and argparse errors
        rc = int(exc.code or 0)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_every_command_has_its_module():
    modules = [m for m, _ in COMMANDS.values()] + [
        m for _, commands in GROUPS.values() for m, _ in commands.values()]
    missing = [m for m in modules if importlib.util.find_spec(f"hermite_vla_ros.cli.{m}") is None]
    assert missing == []
    for old, (group, command) in ALIASES.items():
        assert command in GROUPS[group][1], f"{old} -> {group} {command}: no such command"


@pytest.mark.parametrize("old", sorted(ALIASES))
def test_an_old_name_says_where_it_moved_and_runs_it(old, capsys):
    group, command = ALIASES[old]
    rc, out, err = _run([old, "--help"], capsys)
    assert rc == 0
    assert err.splitlines() == [f"hermite-vla: '{old}' moved to 'hermite-vla {group} {command}' "
                                "(the old name still works)"]
    assert f"usage: hermite-vla {group} {command} " in out
    new_rc, new_out, new_err = _run([group, command, "--help"], capsys)
    assert (new_rc, new_out, new_err) == (0, out, "")


def test_old_and_new_names_run_the_same_command(capsys):
    args = ["--rates", "10", "--seconds", "1"]
    rc_old, out_old, err_old = _run(["bench-executor", *args], capsys)
    rc_new, out_new, err_new = _run(["bench", "executor", *args], capsys)
    assert rc_old == rc_new == 2
    assert "below the chunk rate" in out_new and out_old == out_new
    assert "moved to 'hermite-vla bench executor'" in err_old and err_new == ""


def test_a_bare_bench_is_bench_all(capsys):
    assert DEFAULTS == {"bench": "all"}
    bare = _run(["bench", "--quick", "--sections", "nope"], capsys)
    full = _run(["bench", "all", "--quick", "--sections", "nope"], capsys)
    assert bare == full and bare[0] == 2 and "unknown section" in bare[1] + bare[2]


def test_a_group_without_a_command_lists_its_commands(capsys):
    rc, out, _ = _run(["bag"], capsys)
    assert rc == 2
    assert all(name in out for name in GROUPS["bag"][1])


def test_every_command_written_in_scripts_docs_and_tests_exists():
    words = set()
    for folder in ("scripts", "docs", "test", "bags", "config", "launch"):
        for f in (ROOT / folder).rglob("*"):
            if f.is_file() and f.suffix in (".py", ".sh", ".md", ".yaml", ".txt"):
                words |= set(re.findall(r"hermite-vla ([a-z][a-z-]+)", f.read_text("utf-8",
                                                                                  "replace")))
    known = set(SUBCOMMANDS) | set(GROUPS)
    assert len(words) >= 10
    assert words - known == set(), sorted(words - known)
