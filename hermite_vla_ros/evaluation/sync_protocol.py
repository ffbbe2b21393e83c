"""The synchronous evaluation protocol (the paper's, for comparing heads). No ROS.

Per episode: the MuJoCo stand-in is reset to the scene seed; then, until the task succeeds or
``max_steps`` control steps have run, the simulation waits (lock-step, nothing is stepped)
while the chunk source computes a chunk from the scene as it is, and the chunk's first ``W``
steps are executed open-loop from step 0: each EE delta is integrated from the previously
commanded pose (:func:`vla_contracts.deltas.apply_delta`) and sent as that step's target. No
seam blending, no latency alignment and no velocity / acceleration / jerk limiter touch the
command, so the heads are compared on what they output. The one guard: a target outside the
driver's workspace box (which the driver would refuse, latching a fault that freezes the arm)
is clamped onto the box and counted (``box_clamps``).

Each episode's commanded and measured streams, its seams (first tick of every chunk) and its
``/episode`` events go into a bag with the stack's topics (:func:`recording`), so ``hermite-vla
analyze`` reads it like a recorded run and the metrics reported are analyze's.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hermite_vla_ros.analysis.bag_synth import Recording
from hermite_vla_ros.evaluation.sources import ChunkSource, SceneView
from robot_drivers.mujoco_sim.driver import MujocoDriver
from vla_contracts.deltas import apply_delta
from vla_contracts.poses import EETarget, Pose

__all__ = ["SyncEpisode", "run_sync_episode", "recording", "EPISODE_GAP_S", "START_S"]

START_S = 1000.0  # stamp of the first episode's first tick in the bag (s)
EPISODE_GAP_S = 2.0  # bag time between one episode's last tick and the next one's first (s)
RECORDER_DELAY_NS = 1_000_000  # bag receive time minus stamp, as a recorder would see it


@dataclass
class SyncEpisode:
    """One synchronous episode (one arm's streams are kept for the bag: ``spec.arms[0]``).

    Attributes:
        seed: scene seed; ``prompt`` the instruction.
        success / stages / n_stages: task outcome at the end.
        cmd_pos / cmd_quat: (N, 3) m and (N, 4) xyzw commanded targets, one per step.
        meas_pos: (N + 1, 3) measured EE positions before step 0 and after every step (m).
        seam_ticks: index of the first step of every chunk.
        infer_ms: inference time of every chunk (ms; 0 for the scripted expert).
        box_clamps: steps whose target was clamped onto the workspace box.
        reason: ``task success`` or ``step limit <n>``.
        task: the episode's task (the driver's, drawn from the seed).
    """

    seed: int
    prompt: str
    success: bool
    stages: int
    n_stages: int
    cmd_pos: np.ndarray
    cmd_quat: np.ndarray
    meas_pos: np.ndarray
    seam_ticks: np.ndarray
    infer_ms: np.ndarray
    box_clamps: int
    reason: str
    dt: float = field(default=1 / 30)
    task: str = ""

    @property
    def steps(self) -> int:
        return len(self.cmd_pos)

    @property
    def length_s(self) -> float:
        """Episode length, s of sim time (steps x control period)."""
        return self.steps * self.dt


def _clamp(pose: Pose, lower: np.ndarray, upper: np.ndarray) -> tuple[Pose, bool]:
    p = np.clip(pose.position, lower, upper)
    inside = bool(np.array_equal(p, pose.position))
    return (pose if inside else Pose(position=p, quat_xyzw=pose.quat_xyzw)), not inside


def run_sync_episode(driver: MujocoDriver, source: ChunkSource, seed: int,
                     max_steps: int) -> SyncEpisode:
    """Run one episode of the synchronous protocol (module docstring).

    Args:
        driver: a connected lock-step MujocoDriver with the arms of ``source.spec``.
        source: gives the chunks (its ``spec.W`` steps of each are executed).
        seed: scene seed (:meth:`MujocoDriver.reset_episode`).
        max_steps: control steps before the episode is given up.

    Raises:
        ValueError: the chunk rate or arms differ from the driver's, ``max_steps < 1``, or a
            chunk has the wrong shape or non-finite values (what was received is named).
    """
    spec = source.spec
    if abs(spec.dt - driver.control_period) > 1e-9:
        raise ValueError(f"chunk rate {spec.rate_hz} Hz differs from the driver's control rate "
                         f"{1 / driver.control_period:g} Hz")
    if tuple(spec.arms) != tuple(driver.arms):
        raise ValueError(f"chunk arms {list(spec.arms)} differ from the driver's "
                         f"{list(driver.arms)}")
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    prompt = driver.reset_episode(seed)
    source.reset()
    arms, n = spec.arms, len(spec.channels)
    box = driver.workspace
    lower, upper = np.asarray(box.lower, float), np.asarray(box.upper, float)
    state = driver.read_state()
    cmd = {a: state.arms[a].ee_pose for a in arms}
    grip = {a: 0.0 for a in arms}
    rec = arms[0]
    pos, quat, meas, seams, infer = [], [], [state.arms[rec].ee_pose.position.copy()], [], []
    clamps = 0
    status = driver.task_status()
    while len(pos) < max_steps and not status.success:
        actions, ms = source.chunk(SceneView(driver, dict(cmd), dict(grip), prompt))
        if actions.shape != (spec.T, spec.D) or not np.all(np.isfinite(actions)):
            raise ValueError(f"chunk must be finite ({spec.T}, {spec.D}), got shape "
                             f"{actions.shape} (finite: {bool(np.all(np.isfinite(actions)))})")
        infer.append(ms)
        seams.append(len(pos))
        for row in actions[:spec.W]:
            for k, arm in enumerate(arms):
                part = row[k * n:(k + 1) * n]
                cmd[arm], hit = _clamp(apply_delta(part, cmd[arm]), lower, upper)
                clamps += hit
                grip[arm] = float(np.clip(part[6], 0.0, 1.0))
            driver.command({a: EETarget(cmd[a], grip[a]) for a in arms})
            driver.step()
            pos.append(cmd[rec].position.copy())
            quat.append(cmd[rec].quat_xyzw.copy())
            meas.append(driver.read_state().arms[rec].ee_pose.position.copy())
            status = driver.task_status()
            if status.success or len(pos) >= max_steps:
                break
    return SyncEpisode(
        seed=seed, prompt=prompt, success=status.success, stages=status.stages_done,
        n_stages=status.n_stages, cmd_pos=np.array(pos), cmd_quat=np.array(quat),
        meas_pos=np.array(meas), seam_ticks=np.array(seams, dtype=np.int64),
        infer_ms=np.array(infer), box_clamps=clamps,
        reason="task success" if status.success else f"step limit {max_steps}", dt=spec.dt,
        task=driver.task.name)


def recording(episodes: list[SyncEpisode], arm: str) -> Recording:
    """One bag's worth of episodes, one after the other on a monotonic clock: ``/<arm>/
    ee_command`` (one per step), ``/<arm>/ee_pose``, ``/executor/seam`` (first tick of each
    chunk), ``/episode`` (``start <i>`` / ``end <i> success|failure stages=<k>``, episode i
    = ``episodes[i]``) and ``/diagnostics`` with ``blend: none``.

    Raises:
        ValueError: no episodes, or an episode without steps.
    """
    if not episodes:
        raise ValueError("recording needs at least one episode")
    dt_ns = int(round(episodes[0].dt * 1e9))
    ticks, pos, quat, seams, m_ns, m_pos, events = [], [], [], [], [], [], []
    t0 = int(START_S * 1e9)
    for i, ep in enumerate(episodes):
        if ep.steps < 1:
            raise ValueError(f"episode {i} (seed {ep.seed}) has no steps")
        k = t0 + dt_ns * np.arange(ep.steps + 1, dtype=np.int64)
        ticks.append(k[:-1])
        pos.append(ep.cmd_pos)
        quat.append(ep.cmd_quat)
        seams.append(k[ep.seam_ticks])
        m_ns.append(k)
        m_pos.append(ep.meas_pos)
        outcome = "success" if ep.success else "failure"
        events += [(int(k[0]) - dt_ns // 4, f"start {i}"),
                   (int(k[-2]) + dt_ns // 4, f"end {i} {outcome} stages={ep.stages}")]
        t0 = int(k[-1]) + int(EPISODE_GAP_S * 1e9)
    return Recording(arm=arm, tick_ns=np.concatenate(ticks), cmd_pos=np.concatenate(pos),
                     cmd_quat=np.concatenate(quat), seam_ns=np.concatenate(seams),
                     meas_ns=np.concatenate(m_ns), meas_pos=np.concatenate(m_pos),
                     episodes=events, strategy="none", log_offset_ns=RECORDER_DELAY_NS,
                     dt_ns=dt_ns)
