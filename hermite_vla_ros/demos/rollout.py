"""Run the scripted expert in the stand-in and collect one episode (no ROS).

Per step i the record holds the camera frames and measured state *before* the action, and the
action in ChunkSpec conventions: the EE delta from commanded pose i to commanded pose i + 1
(base frame) and the absolute gripper target, i.e. the format of
:mod:`policy_server.data.episodes`. The expert's chunks are executed W steps at a time, like
the chunk executor's receding horizon. After the expert finishes, the pose is held for
``settle_steps`` (zero deltas) so the scene comes to rest before the task is scored.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from hermite_vla_ros.demos.expert import ScriptedExpert
from robot_drivers.base import RobotState, TaskStatus
from robot_drivers.mujoco_sim.driver import MujocoDriver
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.deltas import apply_delta
from vla_contracts.poses import EETarget, observation_state

__all__ = ["EpisodeRecord", "run_expert_episode", "state_vector"]


@dataclass
class EpisodeRecord:
    """What one expert rollout produced.

    Attributes:
        images: camera name -> uint8 (N, H, W, 3) (empty when recorded without cameras).
        state: float32 (N, 8 * n_arms) measured EE pose xyz + quat xyzw + gripper.
        actions: float32 (N, 7 * n_arms) EE deltas + absolute gripper per step.
        prompt: the task instruction.
        dt: control period (s).
        status: task status at the end.
        seed: scene seed.
        step_ms: wall time of every control step incl. IK and physics, without rendering
            (ms, one per step).
        render_ms: wall time of rendering all cameras at each step (ms; empty without
            cameras).
    """

    images: dict[str, np.ndarray]
    state: np.ndarray
    actions: np.ndarray
    prompt: str
    dt: float
    status: TaskStatus
    seed: int
    step_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    render_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))
    meta: dict = field(default_factory=dict)


def state_vector(state: RobotState, arms: tuple[str, ...]) -> np.ndarray:
    """Policy observation state of a measured ``state`` (vla_contracts.poses.observation_state)."""
    return observation_state([state.arms[a].ee_pose for a in arms],
                             [state.arms[a].gripper for a in arms])


def run_expert_episode(driver: MujocoDriver, spec: ChunkSpec, seed: int,
                       cameras: bool = True, max_steps: int = 2500,
                       settle_steps: int = 15) -> EpisodeRecord:
    """Reset the scene with ``seed`` and let the scripted expert do the task.

    Args:
        driver: a connected MujocoDriver with the arms of ``spec``.
        spec: chunk layout (T, W, arms); ``spec.dt`` must equal the driver's control period.
        seed: scene seed.
        cameras: record the driver's cameras at every step.
        max_steps: give up after this many control steps.
        settle_steps: zero-delta steps appended after the expert is done.

    Raises:
        ValueError: the chunk rate and the driver's control rate differ, or the arms differ.
    """
    if abs(spec.dt - driver.control_period) > 1e-9:
        raise ValueError(f"chunk.rate_hz ({spec.rate_hz}) must equal the driver's control rate "
                         f"({1 / driver.control_period} Hz)")
    if tuple(spec.arms) != tuple(driver.arms):
        raise ValueError(f"chunk.arms {list(spec.arms)} differ from the driver's arms "
                         f"{list(driver.arms)}")
    prompt = driver.reset_episode(seed)
    expert = ScriptedExpert(spec)
    arms, n = spec.arms, len(spec.channels)
    st = driver.read_state()
    cmd = {a: st.arms[a].ee_pose for a in arms}
    grip = {a: 0.0 for a in arms}
    frames: dict[str, list[np.ndarray]] = {}
    states, actions, step_t, render_t = [], [], [], []
    queue: list[np.ndarray] = []
    settle = 0
    while len(actions) < max_steps and settle < settle_steps:
        if not queue:
            if expert.done:
                hold = np.zeros(n * len(arms), dtype=np.float32)
                hold[list(spec.gripper_index)] = [grip[a] for a in arms]
                queue = [hold]
                settle += 1
            else:
                world = driver.object_poses()
                objects = {a: {k: p.position - driver.base_position(a) for k, p in world.items()}
                           for a in arms}
                queue = list(expert.chunk_arms(cmd, objects, grip)[:spec.W])
        a = queue.pop(0)
        if cameras:
            t0 = time.perf_counter()
            for name, f in driver.read_cameras().items():
                frames.setdefault(name, []).append(f.rgb)
            render_t.append(time.perf_counter() - t0)
        states.append(state_vector(driver.read_state(), arms))
        actions.append(a)
        for k, arm in enumerate(arms):
            row = a[k * n:(k + 1) * n].astype(np.float64)
            cmd[arm], grip[arm] = apply_delta(row, cmd[arm]), float(row[6])
        t0 = time.perf_counter()
        driver.command({arm: EETarget(cmd[arm], grip[arm]) for arm in arms})
        driver.step()
        step_t.append(time.perf_counter() - t0)
    acts = np.stack(actions).astype(np.float32)
    acts[-1, list(spec.smooth_index)] = 0.0
    return EpisodeRecord(
        images={k: np.stack(v) for k, v in frames.items()}, state=np.stack(states),
        actions=acts, prompt=prompt, dt=spec.dt, status=driver.task_status(), seed=seed,
        step_ms=np.asarray(step_t) * 1e3, render_ms=np.asarray(render_t) * 1e3)
