"""Launcher pieces without ROS: child processes stop with SIGINT -> SIGTERM -> SIGKILL
escalation, node command lines, task-status parsing and the per-episode summary."""
from __future__ import annotations

import sys

import numpy as np
import pytest

from hermite_vla_ros.stack.episode import EpisodeRecord, format_summary, parse_task_status
from hermite_vla_ros.stack.processes import ProcessGroup, node_command
from ros_fixtures import wait_for

POLITE = "import signal, sys, time\nsignal.signal(signal.SIGINT, lambda *a: sys.exit(0))\nprint('up', flush=True)\ntime.sleep(60)\n"
STUBBORN = "import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\nprint('up', flush=True)\ntime.sleep(60)\n"
DEAF = ("import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n"
        "signal.signal(signal.SIGTERM, signal.SIG_IGN)\nprint('up', flush=True)\ntime.sleep(60)\n")


def _wait_up(group, name):
    wait_for(lambda: "up" in group.log_tail(name), what=f"{name} to print 'up'",
             detail=lambda: group.log_tail(name))


def test_stop_escalates_only_when_needed(tmp_path):
    group = ProcessGroup(dict(__import__("os").environ), tmp_path)
    for name, code in (("polite", POLITE), ("stubborn", STUBBORN), ("deaf", DEAF)):
        group.start(name, [sys.executable, "-c", code])
        _wait_up(group, name)
    # (timeout_s: how long each signal is given; a polite child on a loaded machine needs it)
    codes = group.stop_all(["deaf", "stubborn", "polite"], timeout_s=3.0)
    assert codes["polite"] == 0 and group.children["polite"].escalated == []
    assert codes["stubborn"] == -15 and group.children["stubborn"].escalated == ["SIGTERM"]
    assert codes["deaf"] == -9 and group.children["deaf"].escalated == ["SIGTERM", "SIGKILL"]
    assert list(codes) == ["deaf", "stubborn", "polite"]


def test_exited_children_are_reported_with_their_log(tmp_path):
    group = ProcessGroup(dict(__import__("os").environ), tmp_path)
    group.start("crash", [sys.executable, "-c", "import sys; print('boom'); sys.exit(3)"])
    group.children["crash"].proc.wait(10)
    assert group.exited() == {"crash": 3}
    assert "boom" in group.log_tail("crash")
    with pytest.raises(ValueError, match="started already"):
        group.start("crash", [sys.executable, "-c", "pass"])


def test_node_command_line():
    argv = node_command("policy_node", "config/franka_sim.yaml",
                        {"use_sim_time": True, "policy.checkpoint": "/tmp/ck"}, python="py")
    assert argv[0] == "py" and "hermite_vla_ros.nodes.policy_node" in argv[2]
    assert argv[3:6] == ["--ros-args", "--params-file", "config/franka_sim.yaml"]
    assert argv[6:] == ["-p", "use_sim_time:=true", "-p", "policy.checkpoint:=/tmp/ck"]
    with pytest.raises(ValueError, match="known nodes: \\['driver_node'"):
        node_command("planner_node", "x.yaml")


def test_task_status_and_summary():
    assert parse_task_status("stages=2/3 success=false") == (2, 3, False)
    with pytest.raises(ValueError, match="is not 'stages=<k>/<n>"):
        parse_task_status("done")
    rec = EpisodeRecord(0, "pick", start_s=1.0, end_s=21.0)
    rec.add_status("stages=1/3 success=false")
    rec.add_status("stages=3/3 success=true")
    dt = 1 / 30
    # straight line at constant speed with a kink every 20 ticks (the seams)
    v = np.array([0.01, 0.0, 0.0])
    pos = np.zeros(3)
    for i in range(200):
        if i % 20 == 0 and i:
            v = v + np.array([0.0, 0.004, 0.0]) * (1 if (i // 20) % 2 else -1)
            rec.seam_stamps.append(1.0 + i * dt)
        elif i % 3 == 0:
            pos = pos + np.array([0.0, 0.0, 1e-4])  # small interior wiggle
        pos = pos + v
        rec.add_tick("arm", 1.0 + i * dt, pos)
    rho = rec.seam_rho()["arm"]
    assert rho > 10  # seams are far larger steps than the interior
    d = rec.as_dict()
    assert d["success"] and d["stages"] == 3 and d["n_stages"] == 3 and d["seams"] == 9
    assert d["ticks"] == {"arm": 200}
    text = format_summary([rec])
    assert "success" in text and "3/3" in text and f"arm={rho:.2f}" in text
    other = EpisodeRecord(1, "put the block on the lid", 0.0)
    text = format_summary([rec, other])
    assert f"{rec.instruction!r}" in text.splitlines()[1]
    assert text.splitlines()[-1] == (f"success per instruction: {rec.instruction!r} 1/1, "
                                     "'put the block on the lid' 0/1")


def test_launch_file_compiles_and_starts_every_node():
    """launch/stack.launch.py needs ROS 2 launch (absent here): compile it, do not import it."""
    from pathlib import Path

    from hermite_vla_ros.stack.processes import NODE_MODULES, START_ORDER

    src = (Path(__file__).resolve().parent.parent / "launch" / "stack.launch.py").read_text()
    compile(src, "stack.launch.py", "exec")
    assert "def generate_launch_description" in src
    # every node but the optional ones (record-demos' teleop, --foxglove's bridge)
    assert set(START_ORDER) == set(NODE_MODULES) - {"teleop_node", "foxglove_bridge_node"}
    # the launch file starts START_ORDER with the launcher's node_overrides (one definition)
    assert "for name in START_ORDER:" in src and "node_overrides(name," in src


def test_cli_rejects_bad_arguments_before_starting_anything(capsys):
    from hermite_vla_ros.cli.main import main

    assert main(["stack", "--config", "no_such_platform"]) == 2
    assert "bundled platforms: [" in capsys.readouterr().err
    assert main(["stack", "--episodes", "0"]) == 2
    assert "--episodes must be >= 1" in capsys.readouterr().err
    assert main(["stack", "--duration", "-3"]) == 2
    assert "--duration must be a positive number" in capsys.readouterr().err
