"""Run the scripted expert in the stand-in and collect one episode (no ROS).

Per step i the record holds the camera frames and measured state *before* the action, and the
action in ChunkSpec conventions: the EE delta from commanded pose i to commanded pose i + 1
(base frame) and the absolute gripper target, i.e. the format of
:mod:`policy_server.data.episodes`. The expert's chunks are executed W steps at a time, like
the chunk executor's receding horizon. After the expert finishes, the pose is held for
``settle_steps`` (zero deltas) so the scene comes to rest before the task is scored, and longer
while the episode's task waits for its goal to hold (:mod:`robot_drivers.mujoco_sim.tasks`).
The episode's task is the driver's (drawn from the scene seed and ``driver.mujoco.tasks``);
the record's ``prompt`` is its instruction.

Cameras are read at every step but render at the driver's ``camera_hz`` (10 Hz by default)
and hold the last frame in between, as the stack's camera topics do at deployment. Each
rendered frame is stored once (a new render stamp); every step stores the index of the latest
frame and its age (sim time of the step minus the frame's render stamp), which is what the
policy gets at deployment: the latest published frame, which may be older than the step. Every
step also records the objects' poses (privileged simulator state,
:mod:`policy_server.data.objects`, base frame of the first arm).

Noise injection (DART, ``dart_noise_m > 0``): the expert is queried at every step in the
state actually reached; the *label* recorded for step i is its clean action there (and its
whole clean chunk, ``chunks[i]``), while the *executed* action is that action plus Gaussian
noise on the active arm's translation (std ``dart_noise_m`` per axis and step). The expert
returns off-plan poses to its plan (``ExpertSettings.correction_s``), so the labels show
how to recover from the perturbations the policy will meet.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from hermite_vla_ros.demos.expert import ScriptedExpert
from hermite_vla_ros.demos.human import HumanLike
from policy_server.data.objects import TASK_OBJECTS, object_state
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
        images: camera name -> uint8 (M, H, W, 3), each rendered frame once (empty when
            recorded without cameras).
        frame_index: camera name -> int64 (N,) row of ``images`` seen at each step.
        frame_age: camera name -> float32 (N,) age of that frame at the step (s).
        state: float32 (N, 8 * n_arms) measured EE pose xyz + quat xyzw + gripper.
        actions: float32 (N, 7 * n_arms) EE deltas + absolute gripper per step.
        prompt: the task instruction.
        dt: control period (s).
        status: task status at the end.
        seed: scene seed.
        step_ms: wall time of every control step incl. IK and physics, without rendering
            (ms, one per step).
        render_ms: wall time of reading all cameras at each step (ms; empty without
            cameras; near zero on the steps that hold the last frame).
        objects: float32 (N, 7 * 3) poses of pot, lid, block before each step (privileged).
        chunks: float32 (N, T, D) the expert's clean chunk at every visited state (noise
            injection only, else None).
        executed: float32 (N, D) the actions actually sent (differs from ``actions`` by the
            injected noise).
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
    objects: np.ndarray = field(default_factory=lambda: np.zeros((0, 21), np.float32))
    chunks: np.ndarray | None = None
    executed: np.ndarray = field(default_factory=lambda: np.zeros((0, 7), np.float32))
    frame_index: dict[str, np.ndarray] = field(default_factory=dict)
    frame_age: dict[str, np.ndarray] = field(default_factory=dict)


def state_vector(state: RobotState, arms: tuple[str, ...]) -> np.ndarray:
    """Policy observation state of a measured ``state`` (vla_contracts.poses.observation_state)."""
    return observation_state([state.arms[a].ee_pose for a in arms],
                             [state.arms[a].gripper for a in arms])


def object_vector(driver: MujocoDriver, arm: str) -> np.ndarray:
    """Objects' poses in ``arm``'s base frame, packed (:func:`object_state`)."""
    base = driver.base_position(arm)
    poses = {k: type(p)(p.position - base, p.quat_xyzw) for k, p in driver.object_poses().items()}
    return object_state(poses, TASK_OBJECTS)


def run_expert_episode(driver: MujocoDriver, spec: ChunkSpec, seed: int,
                       cameras: bool = True, max_steps: int = 2500,
                       settle_steps: int = 15, human: HumanLike | None = None,
                       dart_noise_m: float = 0.0, noise_seed: int | None = None
                       ) -> EpisodeRecord:
    """Reset the scene with ``seed`` and let the scripted expert do the task.

    Args:
        driver: a connected MujocoDriver with the arms of ``spec``.
        spec: chunk layout (T, W, arms); ``spec.dt`` must equal the driver's control period.
        seed: scene seed.
        cameras: record the driver's cameras at every step (frames at its camera_hz).
        max_steps: give up after this many control steps.
        settle_steps: zero-delta steps appended after the expert is done.
        human: teleoperation-like variability of the expert (None = smooth min-jerk).
        dart_noise_m: std of the translation noise injected into executed actions (m per
            axis and step; 0 = none, the expert's chunks are executed W steps at a time).
        noise_seed: seed of the variability and the noise (default: ``seed``).

    Raises:
        ValueError: the chunk rate and the driver's control rate differ, the arms differ, or
            ``dart_noise_m`` < 0.
    """
    if abs(spec.dt - driver.control_period) > 1e-9:
        raise ValueError(f"chunk.rate_hz ({spec.rate_hz}) must equal the driver's control rate "
                         f"({1 / driver.control_period} Hz)")
    if tuple(spec.arms) != tuple(driver.arms):
        raise ValueError(f"chunk.arms {list(spec.arms)} differ from the driver's arms "
                         f"{list(driver.arms)}")
    if not dart_noise_m >= 0:
        raise ValueError(f"dart_noise_m must be >= 0 m, got {dart_noise_m}")
    prompt = driver.reset_episode(seed)
    nseed = seed if noise_seed is None else int(noise_seed)
    expert = ScriptedExpert(spec, human=human, seed=nseed, task=driver.task.name)
    rng = np.random.default_rng([nseed, 7])
    dart = dart_noise_m > 0
    arms, n = spec.arms, len(spec.channels)
    st = driver.read_state()
    cmd = {a: st.arms[a].ee_pose for a in arms}
    grip = {a: 0.0 for a in arms}
    frames: dict[str, list[np.ndarray]] = {}
    stamps: dict[str, float] = {}
    frame_index: dict[str, list[int]] = {}
    frame_age: dict[str, list[float]] = {}
    states, objects, actions, executed, chunks, step_t, render_t = [], [], [], [], [], [], []
    queue: list[np.ndarray] = []
    settle = 0

    def hold() -> np.ndarray:
        h = np.zeros((spec.T, n * len(arms)), dtype=np.float32)
        h[:, list(spec.gripper_index)] = [grip[a] for a in arms]
        return h

    # settle at least settle_steps; a task whose goal must hold (tasks.TaskDef.hold_s) settles
    # until it succeeds, at most that hold longer
    hold_steps = int(np.ceil(driver.task.hold_s / spec.dt)) + 1 if driver.task.hold_s else 0
    while len(actions) < max_steps and (settle < settle_steps or (
            settle < settle_steps + hold_steps and not driver.task_status().success)):
        if not queue:
            if expert.done:
                queue = [hold()[0]]
                settle += 1
                label_chunk = hold()
            else:
                world = driver.object_poses()
                objs = {a: {k: p.position - driver.base_position(a) for k, p in world.items()}
                        for a in arms}
                label_chunk = expert.chunk_arms(cmd, objs, grip, advance=1 if dart else None)
                queue = list(label_chunk[:1] if dart else label_chunk[:spec.W])
        a = queue.pop(0)
        sent = a.copy()
        if dart and not expert.done and expert.active_arm:
            k = arms.index(expert.active_arm)
            sent[k * n:k * n + 3] += rng.normal(0.0, dart_noise_m, 3).astype(np.float32)
        if cameras:
            t0 = time.perf_counter()
            for name, f in driver.read_cameras().items():
                if stamps.get(name) != f.stamp:  # a new render
                    frames.setdefault(name, []).append(f.rgb)
                    stamps[name] = f.stamp
                frame_index.setdefault(name, []).append(len(frames[name]) - 1)
                frame_age.setdefault(name, []).append(max(0.0, driver.sim_time - f.stamp))
            render_t.append(time.perf_counter() - t0)
        states.append(state_vector(driver.read_state(), arms))
        objects.append(object_vector(driver, arms[0]))
        actions.append(a)
        executed.append(sent)
        if dart:
            chunks.append(label_chunk)
        for k, arm in enumerate(arms):
            row = sent[k * n:(k + 1) * n].astype(np.float64)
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
        step_ms=np.asarray(step_t) * 1e3, render_ms=np.asarray(render_t) * 1e3,
        objects=np.stack(objects), chunks=np.stack(chunks) if dart else None,
        executed=np.stack(executed).astype(np.float32),
        frame_index={k: np.asarray(v, np.int64) for k, v in frame_index.items()},
        frame_age={k: np.asarray(v, np.float32) for k, v in frame_age.items()})
