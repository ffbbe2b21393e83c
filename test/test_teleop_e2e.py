"""End to end on the MuJoCo stand-in: ``hermite-vla record-demos --device fake:FILE`` (driver,
executor, recorder and teleop_node as processes over FastDDS, private domain) records a kept
episode in which the scripted device pushes +x with the deadman held and toggles the gripper,
and a discarded one; the bag has the ``/episode`` events and the instruction, the arm moved
+x within the executor's limits and box, training leaves the discarded episode out, and
``hermite-vla train --data <bag> --steps 2`` runs on it."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hermite_vla_ros.cli.main import main
from hermite_vla_ros.config import load_config
from policy_server.data.bags import episodes_from_bag
from vla_contracts import topics as T
from vla_contracts.bags.reader import POSE_TYPE, STRING_TYPE
from vla_contracts.bags.streams import read_streams
from tiny_model import tiny_params_yaml

ROOT = Path(__file__).resolve().parent.parent
SCRIPT = [  # t: s of sim time since teleop_node's first read
    {"t": 0.0, "buttons": ["start"]}, {"t": 0.3},
    {"t": 1.5, "axes": [1, 0, 0, 0, 0, 0], "buttons": ["deadman"]},
    {"t": 3.5, "buttons": ["deadman"]},
    {"t": 4.0, "buttons": ["gripper"]}, {"t": 4.2},
    {"t": 5.0, "buttons": ["success"]}, {"t": 5.3},
    {"t": 5.8, "buttons": ["start"]}, {"t": 6.1},
    {"t": 7.0, "axes": [0, -1, 0, 0, 0, 0], "buttons": ["deadman"]},
    {"t": 7.8, "buttons": ["discard"]}, {"t": 8.1},
    {"t": 8.4, "buttons": ["quit"]},
]
TINY = tiny_params_yaml("reg", 30.0, steps=3, every=2, warmup=1)


@pytest.mark.timeout(300)
def test_record_demos_with_the_fake_device_records_trainable_episodes(tmp_path, ros, capsys):
    script = tmp_path / "device.jsonl"
    script.write_text("\n".join(json.dumps(s) for s in SCRIPT))
    bag = tmp_path / "demos"
    cmd = [sys.executable, "-m", "hermite_vla_ros.cli.main", "record-demos", "--config",
           "config/franka_sim.yaml", "--device", f"fake:{script}", "--out", str(bag),
           "--max-speed", "0.1", "--json"]
    run = subprocess.run(cmd, cwd=ROOT, env=dict(os.environ, ROS_DOMAIN_ID=str(ros.domain_id)),
                         capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    summary = json.loads(run.stdout)  # stdout carries only the JSON object
    assert [e["reason"] for e in summary["episodes"]] == ["demonstrator: success",
                                                          "demonstrator: discard"]
    assert summary["kept"] == 1 and set(summary["exit_codes"].values()) == {0}

    cfg = load_config(ROOT / "config/franka_sim.yaml")
    streams = read_streams(bag, {T.EPISODE: STRING_TYPE, T.INSTRUCTION: STRING_TYPE,
                                 T.ee_command("arm"): POSE_TYPE}, "test")
    assert streams[T.EPISODE].values == ["start 0", "end 0 success stages=0", "start 1",
                                         "end 1 discard stages=0"]
    instruction = "open the pot, put the block in, close the pot"  # the stand-in scene's
    assert streams[T.INSTRUCTION].values == [instruction, instruction]

    # inside each episode every commanded tick is within the executor's velocity limit and
    # workspace box (between episodes the stand-in teleports to the new scene)
    cmd_xyz = np.stack(streams[T.ee_command("arm")].values)[:, :3]
    cmd_ns = np.array(streams[T.ee_command("arm")].log_ns)
    bounds = np.searchsorted(cmd_ns, streams[T.EPISODE].log_ns)
    dt = cfg.chunk.dt
    for lo, hi in zip(bounds[0::2], bounds[1::2]):
        xyz = cmd_xyz[lo:hi]
        step = np.linalg.norm(np.diff(xyz, axis=0), axis=1)
        if len(step) and step[0] > 0.05:  # the previous episode's last command, received after
            xyz, step = xyz[1:], step[1:]  # the start event (the recorder logs by arrival)
        assert len(xyz) > 30 and step.max() <= min(cfg.executor.max_velocity[:3]) * dt
        assert np.all(xyz >= cfg.executor.workspace_min) and np.all(xyz <= cfg.executor.workspace_max)

    episodes = episodes_from_bag(bag, ["arm"], ["scene", "wrist"], dt)
    assert len(episodes) == 1  # the discarded one is left out
    ep = episodes[0]
    assert ep.prompt == instruction
    moved = ep.state[-1, :3] - ep.state[0, :3]  # measured EE position (m)
    assert 0.12 < moved[0] < 0.25 and np.all(np.abs(moved[1:]) < 0.01), moved  # 2 s at 0.1 m/s
    assert ep.actions[0, 6] == 0.0 and ep.actions[-1, 6] == 1.0  # gripper toggled closed

    tiny = tmp_path / "tiny.yaml"
    tiny.write_text(TINY)
    capsys.readouterr()
    rc = main(["train", "--config", str(tiny), "--data", str(bag), "--steps", "2",
               "--out", str(tmp_path / "run"), "--no-progress"])
    assert rc == 0, capsys.readouterr()
    assert (tmp_path / "run" / "final").is_dir()
