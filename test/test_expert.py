"""Scripted expert: chunk conventions, full episodes in the stand-in (Franka and the 6-DoF arm,
friction grasping and the weld assist), and the demos command writing loadable episodes."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hermite_vla_ros.cli.main import main as cli_main
from hermite_vla_ros.config import load_config
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.deltas import integrate_deltas
from policy_server.data.episodes import load_episodes
from vla_contracts.poses import Pose
from hermite_vla_ros.demos.expert import ScriptedExpert
from hermite_vla_ros.demos.rollout import run_expert_episode
from robot_drivers.registry import create_driver

DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # xyzw: tool z pointing down


def _objects():
    return {"pot": np.array([0.45, -0.1, 0.0]), "lid": np.array([0.45, -0.1, 0.075]),
            "block": np.array([0.4, 0.12, 0.02])}


def test_chunks_follow_the_chunk_conventions():
    spec = ChunkSpec(T=50, W=20)
    ex = ScriptedExpert(spec)
    cmd = Pose(np.array([0.45, 0.0, 0.3]), DOWN)
    chunks, poses = [], [cmd.position]
    for _ in range(4):
        ch = ex.chunk(cmd, _objects(), 0.0)
        assert ch.shape == (spec.T, 7) and ch.dtype == np.float32
        assert np.all((ch[:, 6] >= 0) & (ch[:, 6] <= 1))
        pos, quat = integrate_deltas(cmd.position, cmd.quat_xyzw, ch[:spec.W])
        np.testing.assert_allclose(np.abs(quat @ DOWN)[-1], 1.0, atol=1e-6)  # orientation kept
        assert np.max(np.linalg.norm(np.diff(pos, axis=0), axis=1)) < 0.02  # <= 0.6 m/s
        cmd = Pose(pos[-1], quat[-1])
        poses.append(cmd.position)
        chunks.append(ch)
    # the first phase goes to the lid handle: the TCP ends up above the lid, then descends
    assert np.linalg.norm(poses[-1][:2] - _objects()["lid"][:2]) < 0.01
    assert poses[-1][2] < 0.3


def test_expert_rejects_other_arm_layouts():
    with pytest.raises(ValueError, match="one arm or the pair"):
        ScriptedExpert(ChunkSpec(arms=("right", "left")))
    ex = ScriptedExpert(ChunkSpec(arms=("left", "right")))
    with pytest.raises(ValueError, match="missing \\['right'\\]"):
        ex.chunk_arms({"left": Pose(np.zeros(3), DOWN)}, {"left": _objects()}, {"left": 0.0})


@pytest.mark.parametrize("platform,seed,assist", [("franka_sim", 7, False),
                                                  ("cybopal_sim", 8, False),
                                                  ("franka_sim", 9, True),
                                                  ("bimanual_sim", 10, False),
                                                  ("arx_sim", 11, False)])
def test_expert_completes_all_three_stages(platform, seed, assist):
    cfg = load_config(platform)
    mj = dataclasses.replace(cfg.driver.mujoco, cameras=(), grasp_assist=assist)
    drv = create_driver(dataclasses.replace(cfg.driver, mujoco=mj), cfg.chunk.arms)
    drv.connect()
    try:
        rec = run_expert_episode(drv, cfg.chunk, seed, cameras=False)
        assert rec.status.success and rec.status.stages_done == 3, rec.status
        assert drv.fault is None
        # the recorded actions replay to the commanded poses; the measured EE followed them
        for k, arm in enumerate(cfg.chunk.arms):
            s, a = rec.state[:, 8 * k:8 * k + 8], rec.actions[:, cfg.chunk.arm_slice(arm)]
            pos, _ = integrate_deltas(s[0, :3], s[0, 3:7], a[:-1])
            err = np.linalg.norm(pos[1:] - s[1:, :3], axis=1)
            assert np.sqrt(np.mean(err ** 2)) < 0.004, (arm, np.sqrt(np.mean(err ** 2)))
            assert np.all(a[-1, :6] == 0)
            assert np.ptp(s[:, 2]) > 0.05  # every arm did some of the work
    finally:
        drv.close()


@pytest.mark.parametrize("platform,task,seed", [("franka_sim", "open_pot", 12),
                                                ("bimanual_sim", "open_pot", 13),
                                                ("cybopal_sim", "block_on_lid", 14),
                                                ("bimanual_sim", "block_on_lid", 15)])
def test_expert_does_the_other_tasks_on_other_arm_layouts(platform, task, seed):
    """The recorder's rollout of the two new tasks: success only after the goal's hold (the
    rollout settles until then), the block-on-lid phase by the left arm with two arms."""
    from robot_drivers.mujoco_sim.tasks import TASKS

    cfg = load_config(platform)
    mj = dataclasses.replace(cfg.driver.mujoco, cameras=(), tasks=(task,))
    drv = create_driver(dataclasses.replace(cfg.driver, mujoco=mj), cfg.chunk.arms)
    drv.connect()
    try:
        rec = run_expert_episode(drv, cfg.chunk, seed, cameras=False)
        assert rec.prompt == TASKS[task].instruction
        assert rec.status.success and rec.status.stages_done == 2, rec.status
        assert drv.fault is None
        # after the expert the rollout settled (zero deltas) past settle_steps until the goal
        # had held hold_s (it began holding before the arm was back up), not to max_steps
        moving = np.any(rec.actions.reshape(len(rec.actions), -1, 7)[:, :, :6] != 0, axis=(1, 2))
        trailing = len(moving) - 1 - int(np.flatnonzero(moving).max())
        n_hold = int(TASKS[task].hold_s / cfg.chunk.dt)
        assert 15 <= trailing <= 15 + n_hold + 1, (trailing, n_hold)  # settle_steps = 15
        if TASKS[task].hold_s > 5:  # a long hold outlasts the expert's last moves
            assert trailing > n_hold / 2, (trailing, n_hold)
        if len(cfg.chunk.arms) == 2:
            mover = "left" if task == "block_on_lid" else "right"
            idle = "right" if mover == "left" else "left"
            k = cfg.chunk.arms.index(idle)
            assert np.ptp(rec.state[:, 8 * k + 2]) < 0.01  # the idle arm held still
            k = cfg.chunk.arms.index(mover)
            assert np.ptp(rec.state[:, 8 * k + 2]) > 0.05
    finally:
        drv.close()


def test_demos_command_writes_loadable_episodes(tmp_path, capsys):
    out = tmp_path / "demos"
    rc = cli_main(["demos", "--config", "config/franka_sim.yaml", "--episodes", "1",
                   "--out", str(out), "--seed", "3"])
    assert rc == 0, capsys.readouterr().out
    (ep,) = load_episodes(out)
    assert ep.meta["success"] and ep.meta["seed"] == 3
    assert set(ep.images) == {"scene", "wrist"}
    assert ep.images["scene"].shape[1:] == (96, 96, 3)
    assert ep.state.shape == (ep.length, 8) and ep.actions.shape == (ep.length, 7)
    assert ep.prompt == "open the pot, put the block in, close the pot"
    # the wrist view changes over the episode (frames are rendered each step, not repeated)
    assert not np.array_equal(ep.images["wrist"][0], ep.images["wrist"][60])
    assert "1 episode(s) written" in capsys.readouterr().out


def test_demos_command_records_a_task_mix_with_each_instruction(tmp_path, capsys):
    out = tmp_path / "mix"
    rc = cli_main(["demos", "--config", "config/franka_sim.yaml", "--episodes", "2",
                   "--out", str(out), "--seed", "4", "--no-cameras",
                   "--tasks", "open_pot,block_on_lid"])
    assert rc == 0, capsys.readouterr().out
    eps = load_episodes(out)
    # seed 4 -> tasks[4 mod 2] = open_pot, seed 5 -> block_on_lid
    assert [(e.meta["seed"], e.meta["task"], e.prompt) for e in eps] == [
        (4, "open_pot", "open the pot"), (5, "block_on_lid", "put the block on the lid")]
    assert all(e.meta["success"] and e.meta["stages_done"] == 2 for e in eps)
    assert "2 episode(s) written" in capsys.readouterr().out
    rc = cli_main(["demos", "--config", "config/franka_sim.yaml", "--episodes", "1",
                   "--out", str(tmp_path / "never"), "--tasks", "open_pot,juggle"])
    text = capsys.readouterr().out
    assert rc == 2 and "--tasks" in text and "juggle" in text and "block_in_pot" in text
    assert not (tmp_path / "never").exists()


def test_demos_command_rejects_a_hardware_config(tmp_path, capsys):
    cfg = tmp_path / "franka_real.yaml"
    cfg.write_text("/**:\n  ros__parameters:\n    driver:\n      backend: franka\n")
    out = tmp_path / "never_written"
    rc = cli_main(["demos", "--config", str(cfg), "--episodes", "1", "--out", str(out)])
    assert rc == 2 and "backend: mujoco" in capsys.readouterr().out
    assert not out.exists()


def test_grasp_assist_welds_without_a_jump_and_releases():
    cfg = load_config("franka_sim")
    mj = dataclasses.replace(cfg.driver.mujoco, cameras=(), grasp_assist=True)
    drv = create_driver(dataclasses.replace(cfg.driver, mujoco=mj), cfg.chunk.arms)
    drv.connect()
    try:
        from vla_contracts.poses import EETarget

        drv.reset_episode(2)
        quat = drv.read_state().arms["arm"].ee_pose.quat_xyzw
        block = drv.object_poses()["block"].position
        welds = list(drv._welds["arm"].values())

        def go(p, g, n):
            for _ in range(n):
                drv.command({"arm": EETarget(Pose(np.asarray(p, float), quat), g)})
                drv.step()

        above = block + [0, 0, 0.1]
        for s in np.linspace(0, 1, 30):  # glide over, then down (no contact on the way)
            go(drv.read_state().arms["arm"].ee_pose.position * (1 - s) + above * s, 0.0, 1)
        go(block + [0, 0, -0.005], 0.0, 30)
        before = drv.object_poses()["block"].position
        go(block + [0, 0, -0.005], 1.0, 20)
        assert any(drv.data.eq_active[w] for w in welds)  # both fingers touch -> welded
        np.testing.assert_allclose(drv.object_poses()["block"].position, before, atol=2e-3)
        go(block + [0, 0, 0.05], 1.0, 30)
        assert drv.object_poses()["block"].position[2] > before[2] + 0.04  # carried
        go(block + [0, 0, 0.05], 0.0, 30)
        assert not any(drv.data.eq_active[w] for w in welds)
        assert drv.object_poses()["block"].position[2] < before[2] + 0.005  # dropped
    finally:
        drv.close()
