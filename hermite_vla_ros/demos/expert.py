"""Scripted expert for the stand-in's tasks (:mod:`robot_drivers.mujoco_sim.tasks`; one arm,
or two).

It plans absolute TCP waypoints (arm base frame) from the object positions, interpolates them
with minimum-jerk profiles at the control rate, and hands out EE-delta chunks in the ChunkSpec
conventions (per step ``dx dy dz`` m, ``droll dpitch dyaw`` rad left-multiplied, absolute
gripper 0 open .. 1 closed). The orientation is the one the arm starts with (tool pointing
down); fingers close along the tool y axis, which suits the square handle and block.

Each task is a list of phases (:data:`TASK_PHASES`), one pick-and-place each, planned when it
starts from the objects' poses at that moment (closed loop between phases): ``remove lid``
(take the lid off and park it beside the pot), ``block into pot``, ``replace lid``, ``block
onto lid`` (set the block on the closed lid, beside the handle). "open the pot, put the block
in, close the pot" is the first three; "open the pot" the first; "put the block on the lid"
the last. With two arms (``left``, ``right``) the right arm does the lid phases and the left
arm the block phases; the idle arm holds its pose.

The expert can be queried in any state: a chunk starts from the commanded pose it is given
and, when that pose is off the plan (noise injected while collecting demonstrations), it
returns to the plan over ``correction_s`` with a min-jerk blend. ``human=HumanLike()`` adds
seeded teleoperation-like variability (speed changes, corrective sub-movements, hesitations,
tremor; :mod:`hermite_vla_ros.demos.human`).

Use::

    expert = ScriptedExpert(spec, task="open_pot", human=HumanLike(), seed=3)
    chunk = expert.chunk(commanded_pose, objects)   # (T, 7); the caller executes spec.W steps
    chunk = expert.chunk(pose, objects, advance=1)  # query every step (noise injection)
    expert.done                                      # every phase planned and handed out
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from hermite_vla_ros.demos.human import HumanLike, HumanMotion
from robot_drivers.mujoco_sim import task
from robot_drivers.mujoco_sim.tasks import DEFAULT_TASK, TASKS
from vla_contracts.chunk_spec import ChunkSpec
from vla_contracts.deltas import rotation_delta_euler
from vla_contracts.poses import Pose

__all__ = ["ScriptedExpert", "ExpertSettings", "min_jerk", "TASK_PHASES"]

GRASP_DZ = -0.01  # TCP height relative to the grasped part's centre (m)
BLOCK_PHASES = ("block into pot", "block onto lid")  # the left arm's, with two arms
TASK_PHASES: dict[str, tuple[str, ...]] = {
    "open_pot": ("remove lid",),
    "block_on_lid": ("block onto lid",),
    "block_in_pot": ("remove lid", "block into pot", "replace lid"),
}
assert set(TASK_PHASES) == set(TASKS), "every task needs its expert phases"


@dataclass(frozen=True)
class ExpertSettings:
    """Motion parameters (m, m/s, s); ``correction_s``: time to blend an off-plan commanded
    pose back onto the plan."""

    speed: float = 0.15
    min_move_s: float = 0.5
    grip_s: float = 0.5
    clearance: float = 0.08
    lift: float = 0.10
    correction_s: float = 0.33


def min_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk time scaling on s in [0, 1]."""
    return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5


class ScriptedExpert:
    """Chunked scripted expert of one task; one instance per episode (or call :meth:`reset`)."""

    def __init__(self, spec: ChunkSpec, settings: ExpertSettings | None = None,
                 human: HumanLike | None = None, seed: int = 0,
                 task: str = DEFAULT_TASK) -> None:
        """Args: ``human``: teleoperation-like variability (None = smooth min-jerk);
        ``seed``: seed of its draws (one episode); ``task``: a task name
        (:data:`TASK_PHASES`)."""
        if tuple(spec.arms) not in (tuple(spec.arms[:1]), ("left", "right")):
            raise ValueError(f"the scripted expert drives one arm or the pair ('left', "
                             f"'right'); chunk.arms = {list(spec.arms)}")
        if task not in TASK_PHASES:
            raise ValueError(f"the scripted expert has no plan for task {task!r}; tasks: "
                             f"{list(TASK_PHASES)}")
        self.task = task
        self.phases = TASK_PHASES[task]
        self.spec = spec
        self.s = settings or ExpertSettings()
        self.human = human
        self.seed = int(seed)
        self.reset()

    def reset(self) -> None:
        self._motion = HumanMotion(self.human, self.seed) if self.human is not None else None
        self._phase = 0
        self._plan_pos: np.ndarray | None = None
        self._plan_grip: np.ndarray | None = None
        self._i = 0
        self._quat: dict[str, np.ndarray] | None = None
        self._active = ""

    @property
    def phase(self) -> str:
        return self.phases[min(self._phase, len(self.phases)) - 1] if self._phase else "idle"

    @property
    def active_arm(self) -> str:
        """The arm the current phase moves ("" before the first chunk)."""
        return self._active

    @property
    def done(self) -> bool:
        """All phases planned and their last step handed out."""
        return (self._phase >= len(self.phases) and self._plan_pos is not None
                and self._i >= len(self._plan_pos) - 1)

    # ---- planning ------------------------------------------------------------------------
    def _segments(self, start: np.ndarray, grip0: float,
                  waypoints: list[tuple[np.ndarray, float]]) -> tuple[np.ndarray, np.ndarray]:
        """Min-jerk segments through waypoints (pos, gripper); a gripper change is a dwell."""
        dt, hm = self.spec.dt, self._motion
        pos, grip = [start[None]], [np.array([grip0])]
        cur, g = start, grip0

        def move(to: np.ndarray, speed: float, min_s: float) -> None:
            nonlocal cur
            dist = float(np.linalg.norm(to - cur))
            n = max(2, int(np.ceil(max(dist / speed, min_s) / dt)))
            sc = min_jerk(np.arange(1, n + 1) / n)[:, None]
            pos.append(cur + sc * (to - cur))
            grip.append(np.full(n, g))
            cur = to

        for wp, wg in waypoints:
            if wg != g:
                n = max(1, int(round(self.s.grip_s / dt)))
                pos.append(np.repeat(cur[None], n, axis=0))
                grip.append(np.full(n, wg))
                g = wg
            if float(np.linalg.norm(wp - cur)) <= 1e-6:
                continue
            if hm is None:
                move(wp, self.s.speed, self.s.min_move_s)
                continue
            pause = hm.hesitation_steps(dt)
            if pause:
                pos.append(np.repeat(cur[None], pause, axis=0))
                grip.append(np.full(pause, g))
            speed = self.s.speed * hm.speed_factor()
            aim = hm.correction_point(cur, wp)
            if aim is not None:
                move(aim, speed, self.s.min_move_s)
                move(wp, speed, 0.25)
            else:
                move(wp, speed, self.s.min_move_s)
        out = np.concatenate(pos)
        if hm is not None:
            out = out + hm.tremor(len(out), dt)
        return out, np.concatenate(grip)

    def _pick_place(self, start: np.ndarray, grip0: float, pick: np.ndarray,
                    place: np.ndarray, carry_z: float) -> tuple[np.ndarray, np.ndarray]:
        up = lambda p, z: np.array([p[0], p[1], z])  # noqa: E731
        c = self.s.clearance
        wps = [(up(pick, max(pick[2] + c, start[2])), 0.0), (pick, 0.0), (pick, 1.0),
               (up(pick, carry_z), 1.0), (up(place, carry_z), 1.0), (place, 1.0),
               (place, 0.0), (up(place, place[2] + c), 0.0)]
        if len(self.spec.arms) > 1:  # get out of the other arm's way
            wps.append((start, 0.0))
        return self._segments(start, grip0, wps)

    def _plan(self, start: np.ndarray, grip0: float, objects: dict[str, np.ndarray]) -> None:
        pot, lid, block = objects["pot"], objects["lid"], objects["block"]
        handle = lambda lid_c: lid_c + np.array([0, 0, task.HANDLE_CENTER_Z + GRASP_DZ])  # noqa
        park = np.array([pot[0] + task.LID_PARK_OFFSET[0], pot[1] + task.LID_PARK_OFFSET[1],
                         pot[2] + task.LID_THICK + 0.003])
        rim = pot[2] + task.POT_HEIGHT
        phase = self.phases[self._phase]
        if phase == "remove lid":
            pick, place = handle(lid), handle(park)
            carry = rim + task.LID_THICK + task.HANDLE_CENTER_Z + self.s.lift
        elif phase == "block into pot":
            pick = block + np.array([0, 0, GRASP_DZ + 0.005])
            place = np.array([pot[0], pot[1], pot[2] + 0.01 + task.BLOCK_HALF + 0.02 + GRASP_DZ])
            carry = rim + 2 * task.BLOCK_HALF + 0.04
        elif phase == "block onto lid":  # beside the handle, released 5 mm above the plate
            pick = block + np.array([0, 0, GRASP_DZ + 0.005])
            top = lid[2] + task.LID_THICK
            place = np.array([lid[0] + task.LID_BLOCK_OFFSET[0], lid[1] + task.LID_BLOCK_OFFSET[1],
                              top + task.BLOCK_HALF + 0.005 + GRASP_DZ + 0.005])
            carry = top + 2 * task.HANDLE_HALF[2] + 2 * task.BLOCK_HALF + 0.04
        else:  # replace lid
            pick = handle(lid)
            place = handle(np.array([pot[0], pot[1], pot[2] + task.LID_REST_Z + 0.003]))
            carry = rim + task.LID_THICK + task.HANDLE_CENTER_Z + self.s.lift
        self._plan_pos, self._plan_grip = self._pick_place(start, grip0, pick, place, carry)
        self._i = 0
        self._phase += 1

    # ---- chunks --------------------------------------------------------------------------
    def phase_arm(self, phase: int) -> str:
        """The arm that does phase ``phase`` (two arms: ``right`` handles the lid, ``left``
        the block; the other arm holds still)."""
        if len(self.spec.arms) == 1:
            return self.spec.arms[0]
        return "left" if self.phases[phase] in BLOCK_PHASES else "right"

    def chunk(self, commanded: Pose, objects: dict[str, np.ndarray],
              gripper: float = 0.0, advance: int | None = None) -> np.ndarray:
        """Single arm: next (T, 7) chunk from the currently commanded pose (arm base frame).

        Args:
            commanded: the EE target the arm is commanded to now (base frame).
            objects: ``pot`` (base of the pot), ``lid`` and ``block`` centre positions in the
                arm base frame (m).
            gripper: the gripper target commanded now (0..1).
            advance: steps the internal clock advances (default ``spec.W``: the caller
                executes W of T; 1 when the expert is queried at every step).
        """
        (arm,) = self.spec.arms
        return self.chunk_arms({arm: commanded}, {arm: objects}, {arm: gripper}, advance)

    def chunk_arms(self, commanded: Mapping[str, Pose],
                   objects: Mapping[str, Mapping[str, np.ndarray]],
                   grippers: Mapping[str, float], advance: int | None = None) -> np.ndarray:
        """Next (T, 7 * n_arms) chunk, arms in ``spec.arms`` order (bimanual: left, right).

        Args:
            commanded: per arm, the EE target commanded now (that arm's base frame).
            objects: per arm, ``pot`` / ``lid`` / ``block`` positions in that arm's base frame.
            grippers: per arm, the gripper target commanded now.
            advance: steps the internal clock advances (default ``spec.W``).
        """
        step = self.spec.W if advance is None else int(advance)
        if not 1 <= step <= self.spec.T:
            raise ValueError(f"advance must be in [1, T={self.spec.T}], got {advance}")
        missing = [a for a in self.spec.arms if a not in commanded or a not in objects
                   or a not in grippers]
        if missing:
            raise ValueError(f"chunk_arms needs commanded/objects/grippers for arms "
                             f"{list(self.spec.arms)}; missing {missing}")
        if self._quat is None:
            self._quat = {a: np.asarray(commanded[a].quat_xyzw, float) for a in self.spec.arms}
        if self._plan_pos is None or (self._i >= len(self._plan_pos) - 1
                                      and self._phase < len(self.phases)):
            arm = self.phase_arm(self._phase)
            self._active = arm
            self._plan(np.asarray(commanded[arm].position, float), float(grippers[arm]),
                       objects[arm])
        T, n = self.spec.T, len(self.spec.channels)
        out = np.zeros((T, n * len(self.spec.arms)), dtype=np.float64)
        for k, arm in enumerate(self.spec.arms):
            out[0, k * n + 3:k * n + 6] = rotation_delta_euler(commanded[arm].quat_xyzw,
                                                               self._quat[arm])
            if arm != self._active:
                out[:, k * n + 6] = grippers[arm]
                continue
            idx = np.minimum(np.arange(self._i + 1, self._i + T + 1), len(self._plan_pos) - 1)
            here = np.asarray(commanded[arm].position, float)
            offset = here - self._plan_pos[self._i]  # off the plan: blend back onto it
            n_c = max(1, int(round(self.s.correction_s / self.spec.dt)))
            decay = 1.0 - min_jerk(np.minimum(np.arange(1, T + 1) / n_c, 1.0))
            targets = self._plan_pos[idx] + decay[:, None] * offset[None]
            out[0, k * n:k * n + 3] = targets[0] - here
            out[1:, k * n:k * n + 3] = targets[1:] - targets[:-1]
            out[:, k * n + 6] = self._plan_grip[np.minimum(np.arange(self._i, self._i + T),
                                                           len(self._plan_pos) - 1)]
        self._i = min(self._i + step, len(self._plan_pos) - 1)
        return out.astype(np.float32)
