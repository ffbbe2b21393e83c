"""Stage detector: pure geometry checks, and a scripted (teleported) episode in the stand-in."""
from __future__ import annotations

import numpy as np

from hermite_vla_ros.config import load_config
from robot_drivers.mujoco_sim import task, tasks
from robot_drivers.mujoco_sim.driver import create

FLAT = np.array([1.0, 0, 0, 0])


def test_stages_latch_in_order_only():
    det = tasks.StageDetector()
    pot = np.array([0.45, -0.1])
    on_pot = np.array([0.45, -0.1, task.LID_REST_Z])
    aside = np.array([0.45, -0.3, task.LID_THICK])
    block_out = np.array([0.4, 0.12, task.BLOCK_HALF])
    block_in = np.array([0.45, -0.1, 0.025])
    assert det.update(pot, on_pot, FLAT, block_out).stages_done == 0
    # block "in" while the lid is still on does not count: stage 2 needs stage 1 first
    assert det.update(pot, on_pot, FLAT, block_in).stages_done == 0
    assert det.update(pot, aside, FLAT, block_out).stages_done == 1
    assert det.update(pot, aside, FLAT, block_in).stages_done == 2
    tilted = np.array([np.cos(0.2), np.sin(0.2), 0, 0])  # 0.4 rad tilt: not closed
    assert det.update(pot, on_pot, tilted, block_in).stages_done == 2
    assert det.update(pot, on_pot + [0.03, 0, 0], FLAT, block_in).stages_done == 2
    s = det.update(pot, on_pot, FLAT, block_in)
    assert s.stages_done == 3 and s.success and s.stage_names == task.STAGE_NAMES
    det.reset()
    assert det.status().stages_done == 0 and not det.status().success


def test_detector_on_a_scripted_episode_in_the_stand_in():
    cfg = load_config("franka_sim")
    drv = create(cfg.driver, ("arm",))
    drv.connect()
    try:
        drv.reset_episode(4)
        pot = drv.object_poses()["pot"].position
        seen = []

        def settle(n=20):
            for _ in range(n):
                drv.step()
                seen.append(drv.task_status().stages_done)

        settle()
        assert drv.task_status().stages_done == 0
        drv.set_object_pose("lid", [pot[0], pot[1] - 0.2, task.LID_THICK + 0.002])
        settle()
        assert drv.task_status().stages_done == 1
        drv.set_object_pose("block", [pot[0], pot[1], 0.005 + task.BLOCK_HALF + 0.002])
        settle()
        assert drv.task_status().stages_done == 2
        drv.set_object_pose("lid", [pot[0], pot[1], task.LID_REST_Z + 0.002])
        settle(30)  # the lid drops onto the rim and rests there under physics
        st = drv.task_status()
        assert st.stages_done == 3 and st.success
        assert seen == sorted(seen)  # monotone: stages never un-latch
        drv.reset_episode(4)
        assert drv.task_status().stages_done == 0
    finally:
        drv.close()
