"""hermite-vla eval, stack protocol: the scene-seed mapping of a stack run (checked against
the MuJoCo driver itself), batching of consecutive seeds, the derived params file, and one
short episode through the real ROS stack (driver, policy with the bundled checkpoint,
executor, recorder as processes) scored from its bag."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from hermite_vla_ros.analysis.analyze import analyze_bag
from hermite_vla_ros.config import ConfigError, load_config
from hermite_vla_ros.evaluation.stack_protocol import (
    StackJob, batches, derived_config, run_stack_eval, stack_base_seed)
from hermite_vla_ros.evaluation.sync_run import _driver

ROOT = Path(__file__).resolve().parent.parent
CONFIG = "config/franka_sim.yaml"


def test_seed_mapping_matches_the_driver(tmp_path):
    """A stack run's n-th /driver/reset_episode (DriverLoop -> driver.reset_episode()) must
    put up scene first_seed + n when the YAML carries stack_base_seed(first_seed)."""
    path = derived_config(CONFIG, tmp_path / "c.yaml", 10007)
    drv = _driver(load_config(path), cameras=False)  # connect() resets once, as the node does
    try:
        seen = []
        for _ in range(3):
            drv.reset_episode()
            seen.append(drv.seed)
    finally:
        drv.close()
    assert seen == [10007, 10008, 10009]
    with pytest.raises(ValueError, match="seeds >= 1"):
        stack_base_seed(0)


def test_derived_config_sets_seed_and_blend(tmp_path):
    path = derived_config(CONFIG, tmp_path / "c.yaml", 500, blend="hermite")
    cfg = load_config(path)
    assert cfg.driver.mujoco.seed == 499 and cfg.executor.blend == "hermite"
    base = yaml.safe_load((ROOT / CONFIG).read_text())["/**"]["ros__parameters"]
    mine = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
    base["driver"]["mujoco"]["seed"], base["executor"]["blend"] = 499, "hermite"
    assert mine == base  # nothing else changed
    with pytest.raises(ConfigError, match="blend"):
        derived_config(CONFIG, tmp_path / "bad.yaml", 500, blend="smooth")


def test_batches_keep_seeds_consecutive():
    assert batches([1, 2, 3, 7, 8], 1) == [[1, 2, 3], [7, 8]]
    assert batches([1, 2, 3, 4, 5, 6], 3) == [[1], [2, 3], [4, 5, 6]]  # longest run cut first
    got = batches(list(range(10, 20)), 4)
    assert len(got) >= 4 and [s for b in got for s in b] == list(range(10, 20))
    assert all(b == list(range(b[0], b[-1] + 1)) for b in got)
    assert batches([5], 8) == [[5]]


@pytest.mark.timeout(300)
def test_one_short_episode_through_the_stack(tmp_path, ros_domain):
    _, domain = ros_domain
    job = StackJob(CONFIG, str(ROOT / "models" / "franka_sim_state_ch"), duration_s=4.0)
    (r,) = run_stack_eval(job, [10000], tmp_path, progress=False, domain_id=domain)
    assert r.seed == 10000 and r.n_stages == 3 and not r.success  # 4 s cannot finish the task
    assert r.reason == "time limit 4 s" and 4.0 <= r.length_s < 5.0
    assert r.chunks >= 3  # W = 20 steps at 30 Hz: a chunk every 0.67 s
    metrics = analyze_bag(r.bag).metrics
    ep = metrics["episodes"][r.bag_episode]
    assert ep["outcome"] == "failure" and metrics["strategy"] == load_config(CONFIG).executor.blend
    assert r.rho == ep["rho"] and r.jerk_rms_cmd == ep["jerk_si"]["rms"] > 0
    assert r.jerk_rms_meas == metrics["measured"]["episodes"][r.bag_episode]["jerk_si"]["rms"]
    # the runner's live seam rho and the bag's agree: the same method on the same ticks and
    # seams. Not to the bit: on a loaded machine the live subscriber can miss a command the
    # recorder got, or place a tick at the episode's edge differently; one tick of ~120
    # moves the median by ~1e-4 (seen: 3.5e-5), a missed tick next to one of the ~5 seams
    # more (seen in a fresh-clone CI run: 5.3e-3), a different method by far more (e.g. the
    # pre-chunk hold kept: ~1e-1)
    assert r.extra["live_seam_rho"] == pytest.approx(r.rho, rel=2e-2)
    assert (tmp_path / "seeds_10000-10000.yaml").exists()


@pytest.mark.timeout(300)
def test_the_stack_publishes_the_drawn_tasks_instruction_and_scores_that_task(tmp_path,
                                                                             ros_domain):
    """Seed 10000 of the task list (open_pot, block_on_lid, block_in_pot) draws block_on_lid
    (10000 mod 3 = 1): the runner publishes its instruction and the driver scores its stages."""
    from vla_contracts import topics as T
    from vla_contracts.bags.reader import STRING_TYPE
    from vla_contracts.bags.streams import read_streams

    _, domain = ros_domain
    tasks = ("open_pot", "block_on_lid", "block_in_pot")
    job = StackJob(CONFIG, str(ROOT / "models" / "franka_sim_state_ch"), duration_s=2.0,
                   tasks=tasks)
    (r,) = run_stack_eval(job, [10000], tmp_path, progress=False, domain_id=domain)
    assert r.task == "block_on_lid" and r.n_stages == 2 and not r.success
    streams = read_streams(r.bag, {T.INSTRUCTION: STRING_TYPE}, "test")
    assert streams[T.INSTRUCTION].values == ["put the block on the lid"]
    assert load_config(tmp_path / "seeds_10000-10000.yaml").driver.mujoco.tasks == tasks
