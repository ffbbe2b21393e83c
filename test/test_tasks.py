"""The stand-in's tasks: goals that exclude each other (enumerated over object
configurations), held goals, the per-seed task draw and its independence of the placement."""
from __future__ import annotations

import dataclasses
import itertools
import typing

import numpy as np
import pytest

from hermite_vla_ros.config import ConfigError, load_config
from robot_drivers.mujoco_sim import task as G
from robot_drivers.mujoco_sim import tasks
from robot_drivers.mujoco_sim.config import MujocoConfig, TaskName
from robot_drivers.mujoco_sim.driver import create

FLAT = np.array([1.0, 0, 0, 0])
POT = np.array([0.45, -0.1])


def _quat_tilt(rad: float) -> np.ndarray:
    return np.array([np.cos(rad / 2), np.sin(rad / 2), 0, 0])


def _lid_poses():
    """Lid centres and orientations: closed, slightly off, in the air, aside, tilted, leaning."""
    rest = G.LID_REST_Z
    out = []
    for dx, dy in [(0, 0), (0.01, 0), (0.03, 0), (0, -0.1), (0, -0.2), (-0.04, -0.17), (0.2, 0.1)]:
        for z in (rest, rest + 0.005, rest + 0.05, G.LID_THICK, G.LID_THICK + 0.004, 0.04):
            for tilt in (0.0, 0.1, 0.4):
                out.append((np.array([POT[0] + dx, POT[1] + dy, z]), _quat_tilt(tilt)))
    return out


def _block_positions(lid: np.ndarray):
    """Block centres: in the pot, on (and beside) the lid, on the table, lifted."""
    out = []
    for base in (np.r_[POT, 0.0], np.r_[lid[:2], 0.0], np.array([0.40, 0.12, 0.0])):
        for dx in (-0.05, 0.0, 0.045, 0.07, 0.1):
            for z in (G.BLOCK_HALF, G.BLOCK_HALF + 0.005, 0.025, 0.06, 0.08,
                      lid[2] + G.LID_THICK + G.BLOCK_HALF, lid[2] + 0.05, 0.3):
                out.append(base + np.array([dx, 0.0, z]))
    return out


def _goal_geometry(s: tasks.Scene) -> dict[str, bool]:
    """Each task's goal from the scene geometry (:mod:`robot_drivers.mujoco_sim.task`), one
    condition per task, without the single-valued classification."""
    tol = tasks.REST_TOL
    flat = G.tilt(s.lid_quat) < G.CLOSE_TILT
    closed = G.lid_closed(s.pot_xy, s.lid_pos, s.lid_quat)
    lid_aside = G.lid_open(s.pot_xy, s.lid_pos) and abs(s.lid_pos[2] - G.LID_THICK) < tol and flat
    block_in = G.block_in_pot(s.pot_xy, s.block_pos)
    on_lid = G.block_on_lid(s.lid_pos, s.block_pos, tol)
    block_on_table = abs(s.block_pos[2] - G.BLOCK_HALF) < tol and not (block_in or on_lid)
    return {"open_pot": lid_aside and block_on_table,
            "block_on_lid": closed and on_lid,
            "block_in_pot": closed and block_in}


def test_at_most_one_task_succeeds_in_any_object_configuration():
    """The goals exclude each other in the geometry itself (a lid cannot be both on the rim and
    aside; a block on a closed lid is above the rim), and the classification agrees."""
    passed = {name: 0 for name in tasks.TASKS}
    n = 0
    for lid, quat in _lid_poses():
        for block in _block_positions(lid):
            scene = tasks.Scene.of(POT, lid, quat, block)
            geometry = _goal_geometry(scene)
            ok = [name for name, held in geometry.items() if held]
            assert len(ok) <= 1, (ok, lid, quat, block)
            reached = {name: tasks.goal_reached(t, scene) for name, t in tasks.TASKS.items()}
            assert reached == geometry, (lid, quat, block)
            for name in ok:
                passed[name] += 1
            n += 1
    # not vacuous: every goal occurs among the configurations, and most are no goal at all
    assert all(v > 0 for v in passed.values()), passed
    assert sum(passed.values()) < n / 4


def test_goals_are_pairs_of_the_classification_states():
    for lid_s, block_s in (t.goal for t in tasks.TASKS.values()):
        assert lid_s in tasks.LID_STATES and block_s in tasks.BLOCK_STATES
    assert len(tasks.TASKS) >= 3
    # the original task keeps its instruction (the bundled checkpoint reads it)
    assert tasks.TASKS["block_in_pot"].instruction == "open the pot, put the block in, close the pot"


@pytest.mark.parametrize("name,goal_scene", [
    ("open_pot", (np.array([0.41, -0.27, G.LID_THICK]), np.array([0.40, 0.12, G.BLOCK_HALF]))),
    ("block_on_lid", (np.array([0.45, -0.1, G.LID_REST_Z]),
                      np.array([0.405, -0.1, G.LID_REST_Z + G.LID_THICK + G.BLOCK_HALF]))),
])
def test_a_goal_counts_once_it_held_for_the_task_hold(name, goal_scene):
    t = tasks.TASKS[name]
    lid, block = goal_scene
    det = tasks.StageDetector(name)
    start_lid, start_block = np.array([0.45, -0.1, G.LID_REST_Z]), np.array([0.40, 0.12, 0.2])
    det.update(POT, start_lid, FLAT, start_block, t=0.0)  # stage 1: lid off / block lifted
    if name == "open_pot":
        det.update(POT, lid, FLAT, start_block, t=0.1)
    assert det.status().stages_done == 1
    det.update(POT, lid, FLAT, block, t=1.0)
    det.update(POT, lid, FLAT, block, t=1.0 + 0.9 * t.hold_s)
    assert not det.status().success
    det.update(POT, lid, FLAT, block + [0, 0, 0.05], t=1.0 + 0.95 * t.hold_s)  # a break
    det.update(POT, lid, FLAT, block, t=1.0 + 1.5 * t.hold_s)
    assert not det.status().success  # the hold restarted at the break
    s = det.update(POT, lid, FLAT, block, t=1.0 + 2.5 * t.hold_s)
    assert s.success and s.stages_done == 2 and s.stage_names == t.stage_names
    with pytest.raises(ValueError, match="needs the sim time"):
        d2 = tasks.StageDetector(name)
        d2.update(POT, start_lid, FLAT, start_block)
        d2.update(POT, lid, FLAT, start_block)
        d2.update(POT, lid, FLAT, block)


def test_the_config_names_exactly_the_registered_tasks():
    assert set(typing.get_args(TaskName)) == set(tasks.TASKS)
    assert MujocoConfig().tasks == (tasks.DEFAULT_TASK,) == ("block_in_pot",)
    with pytest.raises(ValueError, match="without repeats"):
        MujocoConfig(tasks=("open_pot", "open_pot"))
    with pytest.raises(ValueError, match="at least 1 item"):
        MujocoConfig(tasks=())


def test_a_config_with_an_unknown_task_is_refused_naming_the_known_ones(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("/**:\n  ros__parameters:\n    driver:\n      backend: mujoco\n      mujoco:\n"
                   "        tasks: [open_pot, stack_blocks]\n")
    with pytest.raises(ConfigError, match="stack_blocks.*open_pot.*block_on_lid.*block_in_pot"):
        load_config(cfg)


def test_tasks_cycle_by_seed_and_the_placement_does_not_depend_on_the_task():
    names = ("open_pot", "block_on_lid", "block_in_pot")
    assert [tasks.task_for_seed(names, s).name for s in range(6)] == list(names) * 2
    cfg = load_config("franka_sim")
    poses, prompts = [], []
    for order in (names, names[1:] + names[:1]):
        mj = dataclasses.replace(cfg.driver.mujoco, cameras=(), tasks=order)
        drv = create(dataclasses.replace(cfg.driver, mujoco=mj), ("arm",))
        drv.connect()
        try:
            for seed in (3, 4, 5):
                prompts.append((drv.reset_episode(seed), drv.task.name))
                assert drv.task_status().stage_names == drv.task.stage_names
                poses.append({k: p.position.copy() for k, p in drv.object_poses().items()})
        finally:
            drv.close()
    for a, b in zip(poses[:3], poses[3:]):  # same seed, other task: the same scene
        for k in a:
            np.testing.assert_array_equal(a[k], b[k])
    assert [p[1] for p in prompts] == ["open_pot", "block_on_lid", "block_in_pot",
                                       "block_on_lid", "block_in_pot", "open_pot"]
    assert {p[0] for p in prompts} == {t.instruction for t in tasks.TASKS.values()}


def test_the_driver_scores_the_drawn_task_only():
    """Teleport the objects into the block-on-lid end state: only that task's episode
    succeeds; the original task's episode on the same seed does not."""
    cfg = load_config("franka_sim")
    outcome = {}
    for name in ("block_on_lid", "block_in_pot", "open_pot"):
        mj = dataclasses.replace(cfg.driver.mujoco, cameras=(), tasks=(name,))
        drv = create(dataclasses.replace(cfg.driver, mujoco=mj), ("arm",))
        drv.connect()
        try:
            drv.reset_episode(6)
            lid = drv.object_poses()["lid"].position
            drv.set_object_pose("block", [lid[0], lid[1] + 0.3, 0.2])  # picked up
            for _ in range(5):
                drv.step()
            drv.set_object_pose("block", [lid[0] - 0.045, lid[1],
                                          lid[2] + G.LID_THICK + G.BLOCK_HALF + 0.002])
            for _ in range(60):  # 2 s > the 1 s hold
                drv.step()
            outcome[name] = drv.task_status().success
        finally:
            drv.close()
    assert outcome == {"block_on_lid": True, "block_in_pot": False, "open_pot": False}
