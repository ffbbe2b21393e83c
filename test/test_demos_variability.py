"""Demonstrations that look like people's: the scripted expert's teleoperation-like variability
is seeded and bounded (tremor amplitude and frequency measured in the recorded actions), and
DART-style noise injection records the expert's clean actions as labels while the executed
actions differ from them by exactly the injected noise."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from hermite_vla_ros.config import load_config
from hermite_vla_ros.demos.human import HumanLike
from hermite_vla_ros.demos.rollout import run_expert_episode
from robot_drivers.registry import create_driver
from vla_contracts.deltas import integrate_deltas

pytestmark = pytest.mark.timeout(240)
CFG = load_config("config/franka_sim.yaml")
TREMOR_ONLY = HumanLike(speed_range=(1.0, 1.0), correction_p=0.0, hesitation_p=0.0,
                        tremor_m=0.002, tremor_hz=(4.0, 8.0))


@pytest.fixture(scope="module")
def driver():
    drv = create_driver(CFG.driver, CFG.chunk.arms)
    drv.connect()
    yield drv
    drv.close()


def _path(rec) -> np.ndarray:
    """Commanded TCP positions (N + 1, 3) from the recorded (executed) actions."""
    st = rec.state[0]
    pos, _ = integrate_deltas(st[:3].astype(float), st[3:7].astype(float),
                              rec.executed.astype(float))
    return pos


def test_variability_is_seeded(driver):
    a = run_expert_episode(driver, CFG.chunk, 5, cameras=False, max_steps=300, human=HumanLike())
    b = run_expert_episode(driver, CFG.chunk, 5, cameras=False, max_steps=300, human=HumanLike())
    c = run_expert_episode(driver, CFG.chunk, 5, cameras=False, max_steps=300, human=HumanLike(),
                           noise_seed=6)
    clean = run_expert_episode(driver, CFG.chunk, 5, cameras=False, max_steps=300)
    np.testing.assert_array_equal(a.actions, b.actions)  # same seed, same demonstration
    assert not np.allclose(a.actions, c.actions)  # another draw, another demonstration
    assert not np.allclose(a.actions, clean.actions)  # the variability is switched on
    # speeds stay bounded: at most 1.3 x nominal 0.15 m/s (x the min-jerk peak 1.875) + tremor
    step = np.linalg.norm(a.actions[:, :3], axis=1) / CFG.chunk.dt
    assert step.max() < 1.3 * 0.15 * 1.875 + 2 * np.pi * 8 * 0.0015 * np.sqrt(3) + 0.01


def test_tremor_amplitude_and_frequency_in_the_recorded_actions(driver):
    """Tremor alone (no speed / correction / hesitation draws): the recorded path minus the
    smooth path of the same scene is the tremor; its per-axis peak is <= tremor_m and most of
    it, its dominant frequency within tremor_hz."""
    n = 120  # inside the first phase, planned from the identical initial scene
    smooth = run_expert_episode(driver, CFG.chunk, 11, cameras=False, max_steps=n)
    shaky = run_expert_episode(driver, CFG.chunk, 11, cameras=False, max_steps=n,
                               human=TREMOR_ONLY)
    diff = _path(shaky) - _path(smooth)
    assert np.abs(diff).max() <= 0.002 + 1e-5
    core = diff[15:-15]  # past the 0.3 s fade-in
    assert np.abs(core).max(axis=0).min() > 0.0012  # every axis trembles by more than 1.2 mm
    spec = np.abs(np.fft.rfft(core - core.mean(0), axis=0)).sum(1)
    freqs = np.fft.rfftfreq(len(core), CFG.chunk.dt)
    assert 3.5 <= freqs[np.argmax(spec)] <= 8.5, freqs[np.argmax(spec)]


def test_human_like_episode_still_does_the_task(driver):
    rec = run_expert_episode(driver, CFG.chunk, 12, cameras=False, human=HumanLike())
    clean = run_expert_episode(driver, CFG.chunk, 12, cameras=False)
    assert rec.status.success, rec.status
    assert len(rec.actions) != len(clean.actions)  # speed changes and pauses change the timing
    moving = np.linalg.norm(rec.actions[:, :3], axis=1) > 1e-5
    still = np.linalg.norm(clean.actions[:, :3], axis=1) > 1e-5
    # tremor keeps a person's hand moving where the scripted expert's stands still
    assert moving.mean() > still.mean()


def test_dart_labels_are_clean_and_differ_from_executed_by_the_noise(driver):
    sigma = 0.0015
    rec = run_expert_episode(driver, CFG.chunk, 13, cameras=False, max_steps=200,
                             dart_noise_m=sigma)
    clean = run_expert_episode(driver, CFG.chunk, 13, cameras=False, max_steps=200)
    noise = (rec.executed - rec.actions)[:-1]
    xyz = noise[:, :3]
    assert abs(xyz.std() - sigma) < 0.15 * sigma and abs(xyz.mean()) < 0.2 * sigma
    np.testing.assert_array_equal(noise[:, 3:], 0.0)  # rotation and gripper are not perturbed
    assert rec.chunks is not None and rec.chunks.shape == (len(rec.actions), 50, 7)
    # label = the chunk's first step (the episode's last step is a hold by convention)
    np.testing.assert_array_equal(rec.chunks[:-1, 0], rec.actions[:-1])
    # each label chunk is the expert's clean answer in the visited (perturbed) state: from the
    # commanded pose reached there, it returns onto the noise-free plan within correction_s
    path, ref = _path(rec), _path(clean)
    n_c = 10
    for i in (20, 60, 100):
        pos, _ = integrate_deltas(path[i], rec.state[0][3:7].astype(float),
                                  rec.chunks[i].astype(float))
        np.testing.assert_allclose(pos[n_c + 1:n_c + 20], ref[i + n_c + 1:i + n_c + 20],
                                   atol=1e-5)
        assert np.linalg.norm(path[i] - ref[i]) > 1e-4  # the state really was off the plan
    with pytest.raises(ValueError, match="dart_noise_m must be >= 0"):
        run_expert_episode(driver, CFG.chunk, 13, cameras=False, dart_noise_m=-1.0)


def test_demos_record_cameras_at_camera_hz(driver, tmp_path):
    """Frames change only every control_hz / camera_hz steps and are held in between."""
    mj = dataclasses.replace(CFG.driver.mujoco, camera_width=32, camera_height=32)
    drv = create_driver(dataclasses.replace(CFG.driver, mujoco=mj), CFG.chunk.arms)
    drv.connect()
    try:
        rec = run_expert_episode(drv, CFG.chunk, 14, cameras=True, max_steps=60)
    finally:
        drv.close()
    img = rec.images["scene"][rec.frame_index["scene"]].astype(int)  # the frame of each step
    changed = np.flatnonzero(np.abs(np.diff(img, axis=0)).reshape(len(img) - 1, -1).max(1) > 0)
    assert len(changed) > 5 and set(np.diff(changed)) == {3}  # 30 Hz / 10 Hz
    assert len(rec.images["scene"]) == 20  # each rendered frame stored once
    assert np.array_equal(rec.frame_index["scene"], np.arange(60) // 3)
    assert np.allclose(rec.frame_age["scene"], (np.arange(60) % 3) * CFG.chunk.dt, atol=1e-9)
    assert rec.objects.shape == (60, 21)
