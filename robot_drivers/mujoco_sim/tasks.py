"""The stand-in's tasks: one scene, one randomised start, several instructions (pure numpy).

Every task starts from the same scene (pot closed by its lid, block on the table, placement
drawn from the scene seed by :meth:`MujocoDriver.reset_episode`); only the instruction and the
goal differ. Tasks (``driver.mujoco.tasks`` names them; episode with scene seed ``s`` does
``tasks[s mod len(tasks)]``, so consecutive seeds cycle through the list and the placement,
drawn from ``s`` alone, does not depend on the task):

``open_pot``: "open the pot". Goal: the lid set down flat on the table off the pot and the
    block on the table outside the pot (not in the pot, not on the lid), held ``OPEN_HOLD_S``.
``block_on_lid``: "put the block on the lid". Goal: the lid still closed on the pot and the
    block resting on the lid, held ``ON_LID_HOLD_S``.
``block_in_pot``: "open the pot, put the block in, close the pot" (the original task). Goal:
    the block in the pot and the lid closed on it, reached after the lid was off and the block
    went in (stages latch in order, as before).

Exclusive by construction: :func:`classify` maps a scene to exactly one ``(lid, block)`` pair
(an if / elif chain per object, so each is single-valued) and each task's goal is one pair,
all different (checked at import), so no scene satisfies two goals. The holds make success an
end state rather than a waypoint: the original task passes through "lid off, block on the
table" for a few seconds (the lid set down until the block is lifted), so "open the pot"
counts only once that state lasted longer than such a transit (``OPEN_HOLD_S``).
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from robot_drivers.base import TaskStatus
from robot_drivers.mujoco_sim import task as G

__all__ = ["Scene", "TaskDef", "TASKS", "DEFAULT_TASK", "LID_STATES", "BLOCK_STATES",
           "classify", "goal_reached", "get_task", "task_for_seed",
           "StageDetector"]

# "open the pot" goal must last this long (s of sim time): the original task's scripted expert
# passes through that state for 5.3-5.8 s (lid set down until the block is lifted; measured on
# seeds 0-3), 7.9 s at the slowest teleoperation-like speed (0.7 x)
OPEN_HOLD_S = 10.0
ON_LID_HOLD_S = 1.0  # "put the block on the lid" goal must last this long (s)
REST_TOL = 0.01  # height tolerance of "resting on" (m)
LIFTED_DZ = 0.02  # the block counts as picked up this far above its resting height (m)

LID_STATES = ("closed", "aside", "other")
BLOCK_STATES = ("in_pot", "on_lid", "on_table", "other")


@dataclass(frozen=True)
class Scene:
    """Object poses in the world frame (m): pot base ``pot_xy``, lid and block centres, lid
    orientation ``lid_quat`` (w, x, y, z)."""

    pot_xy: np.ndarray
    lid_pos: np.ndarray
    lid_quat: np.ndarray
    block_pos: np.ndarray

    @classmethod
    def of(cls, pot_xy, lid_pos, lid_quat_wxyz, block_pos) -> "Scene":
        f = lambda v: np.asarray(v, dtype=float)  # noqa: E731
        return cls(f(pot_xy)[:2], f(lid_pos), f(lid_quat_wxyz), f(block_pos))


def lid_state(s: Scene) -> str:
    """``closed`` (resting centred and flat on the rim), ``aside`` (flat on the table, off the
    pot opening) or ``other`` (in the air, tilted, leaning on the pot)."""
    if G.lid_closed(s.pot_xy, s.lid_pos, s.lid_quat):
        return "closed"
    if (G.lid_open(s.pot_xy, s.lid_pos) and abs(s.lid_pos[2] - G.LID_THICK) < REST_TOL
            and G.tilt(s.lid_quat) < G.CLOSE_TILT):
        return "aside"
    return "other"


def block_on_lid(s: Scene) -> bool:
    """The block rests on the lid plate (:func:`task.block_on_lid`, to ``REST_TOL``)."""
    return G.block_on_lid(s.lid_pos, s.block_pos, REST_TOL)


def block_state(s: Scene) -> str:
    """``in_pot`` (:func:`task.block_in_pot`), else ``on_lid`` (:func:`block_on_lid`), else
    ``on_table`` (resting on the table), else ``other`` (held, tilted on an edge, ...)."""
    if G.block_in_pot(s.pot_xy, s.block_pos):
        return "in_pot"
    if block_on_lid(s):
        return "on_lid"
    if abs(s.block_pos[2] - G.BLOCK_HALF) < REST_TOL:
        return "on_table"
    return "other"


def classify(s: Scene) -> tuple[str, str]:
    """``(lid_state, block_state)`` of the scene: exactly one pair per scene."""
    return lid_state(s), block_state(s)


def block_lifted(s: Scene) -> bool:
    """The block is off the table, higher than it rests."""
    return bool(s.block_pos[2] > G.BLOCK_HALF + LIFTED_DZ)


def _lid_off(s: Scene) -> bool:
    return G.lid_open(s.pot_xy, s.lid_pos)


def _block_in(s: Scene) -> bool:
    return G.block_in_pot(s.pot_xy, s.block_pos)


@dataclass(frozen=True)
class TaskDef:
    """One task: its instruction, its stages and its goal.

    Attributes:
        name: config name (``driver.mujoco.tasks``).
        instruction: the language instruction published on ``/instruction``.
        stage_names: one per stage; the last stage is the goal.
        stage_tests: the first ``len(stage_names) - 1`` stage conditions (latched in order).
        goal: the ``(lid_state, block_state)`` pair of the end state (:func:`classify`).
        hold_s: the goal must hold this long without a break (s of sim time; 0 = at once).
    """

    name: str
    instruction: str
    stage_names: tuple[str, ...]
    stage_tests: tuple[Callable[[Scene], bool], ...]
    goal: tuple[str, str]
    hold_s: float


def goal_reached(t: TaskDef, s: Scene) -> bool:
    """The scene is in the task's goal state, ``classify(s) == t.goal`` (no hold, no stage
    history)."""
    return classify(s) == t.goal


TASKS: dict[str, TaskDef] = {t.name: t for t in (
    TaskDef("open_pot", "open the pot",
            ("take the lid off", "set it down beside the pot"), (_lid_off,),
            ("aside", "on_table"), OPEN_HOLD_S),
    TaskDef("block_on_lid", "put the block on the lid",
            ("pick up the block", "put the block on the lid"), (block_lifted,),
            ("closed", "on_lid"), ON_LID_HOLD_S),
    TaskDef("block_in_pot", G.INSTRUCTION, G.STAGE_NAMES, (_lid_off, _block_in),
            ("closed", "in_pot"), 0.0),
)}
DEFAULT_TASK = "block_in_pot"

_goals = [t.goal for t in TASKS.values()]
assert len(set(_goals)) == len(_goals), f"task goals must differ: {_goals}"
assert all(len(t.stage_tests) == len(t.stage_names) - 1 for t in TASKS.values())
assert len({t.instruction for t in TASKS.values()}) == len(TASKS)


def get_task(name: str) -> TaskDef:
    """The task called ``name``; ValueError lists the known ones."""
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; tasks: {list(TASKS)}") from None


def task_for_seed(names: tuple[str, ...], seed: int) -> TaskDef:
    """The task of the episode with scene seed ``seed``: ``names[seed mod len(names)]``.

    ``names`` is a validated ``driver.mujoco.tasks`` (:class:`MujocoConfig` checks them:
    known tasks, at least one, no repeats)."""
    return TASKS[names[int(seed) % len(names)]]


class StageDetector:
    """Latches a task's stages in order from object poses (world frame); the last stage (the
    goal, success) latches once the goal state held ``task.hold_s`` seconds without a break."""

    def __init__(self, task: TaskDef | str = DEFAULT_TASK) -> None:
        self.task = get_task(task) if isinstance(task, str) else task
        self.reset()

    def reset(self) -> None:
        self.stages_done = 0
        self._goal_since: float | None = None

    def update(self, pot_xy: np.ndarray, lid_pos: np.ndarray, lid_quat_wxyz: np.ndarray,
               block_pos: np.ndarray, t: float | None = None) -> TaskStatus:
        """Advance over every stage whose condition holds now; return the status.

        Args:
            t: sim time now (s); needed when the task's goal has a hold.
        """
        task, s = self.task, Scene.of(pot_xy, lid_pos, lid_quat_wxyz, block_pos)
        n_tests = len(task.stage_tests)
        while self.stages_done < n_tests and task.stage_tests[self.stages_done](s):
            self.stages_done += 1
        if self.stages_done == n_tests:
            if not goal_reached(task, s):
                self._goal_since = None
            elif task.hold_s <= 0:
                self.stages_done += 1
            else:
                if t is None:
                    raise ValueError(f"task {task.name!r} holds its goal {task.hold_s} s: "
                                     "update() needs the sim time t")
                if self._goal_since is None:
                    self._goal_since = float(t)
                if t - self._goal_since >= task.hold_s - 1e-9:
                    self.stages_done += 1
        return self.status()

    def status(self) -> TaskStatus:
        n = len(self.task.stage_names)
        return TaskStatus(stages_done=self.stages_done, n_stages=n,
                          success=self.stages_done == n, stage_names=self.task.stage_names)
