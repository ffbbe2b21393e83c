"""Each task's scripted expert in the sync protocol (>= 19/20 on seeds 200..219), and a
policy that always does one task succeeds on at most 1/N of episodes whose tasks cover all N."""
from __future__ import annotations

import dataclasses

import pytest

from hermite_vla_ros.config import load_config
from hermite_vla_ros.demos.expert import TASK_PHASES, ScriptedExpert
from hermite_vla_ros.evaluation.sources import ExpertSource
from hermite_vla_ros.evaluation.sync_protocol import run_sync_episode
from robot_drivers.mujoco_sim.tasks import TASKS
from robot_drivers.registry import create_driver
from vla_contracts.chunk_spec import ChunkSpec

MAX_STEPS = 1500  # 50 s at 30 Hz
ALL = tuple(TASKS)


def _driver(tasks: tuple[str, ...]):
    cfg = load_config("franka_sim")
    mj = dataclasses.replace(cfg.driver.mujoco, cameras=(), tasks=tasks)
    drv = create_driver(dataclasses.replace(cfg.driver, mujoco=mj), cfg.chunk.arms)
    drv.connect()
    return cfg, drv


@pytest.mark.parametrize("name", ALL)
def test_each_task_expert_succeeds_19_of_20_in_sync(name):
    cfg, drv = _driver((name,))
    try:
        src = ExpertSource(cfg.chunk)  # the episode's own task: the only one configured
        eps = [run_sync_episode(drv, src, s, MAX_STEPS) for s in range(200, 220)]
    finally:
        drv.close()
    assert {e.prompt for e in eps} == {TASKS[name].instruction}
    ok = [e.seed for e in eps if e.success]
    assert len(ok) >= 19, (name, [e.seed for e in eps if not e.success])
    assert all(e.stages == e.n_stages == len(TASKS[name].stage_names) for e in eps if e.success)


@pytest.mark.parametrize("always", ALL)
def test_one_behaviour_passes_at_most_one_task_in_n(always):
    cfg, drv = _driver(ALL)
    seeds = list(range(300, 309))  # 3 episodes of each task (seed mod 3)
    try:
        src = ExpertSource(cfg.chunk, task=always)  # ignores the episode's instruction
        results = []
        for s in seeds:
            ep = run_sync_episode(drv, src, s, MAX_STEPS)
            results.append((drv.task.name, ep.success))
    finally:
        drv.close()
    assert sorted({t for t, _ in results}) == sorted(ALL)
    wins = [t for t, ok in results if ok]
    assert len(wins) <= len(seeds) / len(ALL), results
    assert set(wins) <= {always}, results  # counted against the episode's own task
    assert len(wins) >= 2, results  # the behaviour does pass its own task


def test_the_expert_plans_each_task_with_its_own_phases():
    assert set(TASK_PHASES) == set(TASKS)
    for name, phases in TASK_PHASES.items():
        assert ScriptedExpert(ChunkSpec(), task=name).phases == phases
    with pytest.raises(ValueError, match="no plan for task 'fly'.*open_pot"):
        ScriptedExpert(ChunkSpec(), task="fly")
