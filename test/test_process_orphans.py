"""A launcher killed with SIGKILL leaves no child running (stack/processes.py PR_SET_PDEATHSIG).

Fails without it: the children run on as orphans (seen on this machine: a killed test's stack
kept four nodes running for twenty minutes)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
LAUNCHER = """
import os, sys, time
sys.path.insert(0, {root!r})
from hermite_vla_ros.stack.processes import ProcessGroup
g = ProcessGroup(dict(os.environ), {logs!r})
c = g.start("sleeper", [sys.executable, "-c", "import time; time.sleep(120)"])
print(c.proc.pid, flush=True)
time.sleep(120)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is not running
        return f.read().split()[2] != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux")
def test_children_die_with_a_sigkilled_launcher(tmp_path):
    code = LAUNCHER.format(root=str(ROOT), logs=str(tmp_path / "logs"))
    launcher = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    child = int(launcher.stdout.readline())
    assert _alive(child)
    launcher.send_signal(signal.SIGKILL)
    launcher.wait(10)
    deadline = time.monotonic() + 10
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.1)
    try:
        assert not _alive(child), "the child outlived its SIGKILLed launcher"
    finally:
        if _alive(child):
            os.kill(child, signal.SIGKILL)
