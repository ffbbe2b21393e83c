"""Pure core of driver_node's control tick (no rclpy): the latest executor command per arm,
its freshness, holding position when it goes stale, and the lock-step gate.

Clocks: a command carries the stamp the executor gave it (seconds on the stack clock: sim
time for the stand-in) and is also timed on arrival (wall seconds). In lock-step the age of a
command is measured in sim time (``sim_now - stamp``), so a stalled executor makes the arm
hold after ``timeout_s`` of simulated time, independent of how fast the sim runs; otherwise
the age is the wall time since the command arrived.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robot_drivers.base import RobotState

from vla_contracts.poses import EETarget, Pose

_EPS = 1e-6  # s: stamps round-trip through builtin_interfaces/Time (ns)


@dataclass
class _Latest:
    pose: Pose | None = None
    stamp: float = -np.inf  # executor stamp (s)
    received: float = -np.inf  # wall time of arrival (s)
    gripper: float | None = None
    gripper_fresh: bool = False  # a gripper command arrived after the latest pose


@dataclass(frozen=True)
class TickDecision:
    """What to send this tick.

    Attributes:
        targets: EE targets to command (empty: command nothing, the driver keeps its own).
        holding: arms holding position because their command is missing or stale.
        reason: human-readable cause when ``holding`` is not empty.
    """

    targets: dict[str, EETarget]
    holding: tuple[str, ...]
    reason: str = ""


class CommandBuffer:
    """Latest EE / gripper command per arm and the hold-on-timeout rule.

    Args:
        arms: arm prefixes the driver has.
        timeout_s: a command older than this (s) makes its arm hold its measured position.
        lockstep: measure age in sim time from command stamps (True) or in wall time since
            arrival (False).
    """

    def __init__(self, arms: tuple[str, ...], timeout_s: float, lockstep: bool) -> None:
        if timeout_s <= 0:
            raise ValueError(f"command timeout must be > 0 s, got {timeout_s}")
        self.arms = tuple(arms)
        self.timeout_s = float(timeout_s)
        self.lockstep = bool(lockstep)
        self.clear()

    def clear(self) -> None:
        """Forget every command and hold latch (new episode, recovery)."""
        self._latest = {arm: _Latest() for arm in self.arms}
        self._hold: dict[str, Pose] = {}

    def _arm(self, arm: str) -> _Latest:
        if arm not in self._latest:
            raise ValueError(f"command for unknown arm {arm!r}; arms: {list(self.arms)}")
        return self._latest[arm]

    def put_pose(self, arm: str, pose: Pose, stamp_s: float, wall_s: float) -> None:
        """Store an EE command (absolute pose, base frame) stamped ``stamp_s``."""
        latest = self._arm(arm)
        latest.pose, latest.stamp, latest.received = pose, float(stamp_s), float(wall_s)
        latest.gripper_fresh = False

    def put_gripper(self, arm: str, value: float) -> None:
        """Store a gripper command (0 open .. 1 closed)."""
        latest = self._arm(arm)
        latest.gripper, latest.gripper_fresh = float(value), True

    def ready_for(self, sim_now: float) -> bool:
        """Lock-step gate: every arm has a pose command stamped at or after ``sim_now`` and,
        once the executor has sent gripper commands at all, the gripper command that follows
        it (the executor publishes pose then gripper each tick)."""
        return all(l.pose is not None and l.stamp >= sim_now - _EPS
                   and (l.gripper is None or l.gripper_fresh) for l in self._latest.values())

    def newest_stamp(self) -> float:
        """Latest command stamp over the arms (-inf when none)."""
        return max(l.stamp for l in self._latest.values())

    def _age(self, latest: _Latest, sim_now: float, wall_now: float) -> float:
        if latest.pose is None:
            return np.inf
        return sim_now - latest.stamp if self.lockstep else wall_now - latest.received

    def decide(self, state: RobotState, sim_now: float, wall_now: float) -> TickDecision:
        """Targets for this tick: the fresh commands, and for stale arms their position latched
        when the command went stale. Before any command has arrived, nothing is commanded.
        """
        if all(l.pose is None for l in self._latest.values()):
            return TickDecision({}, (), "")
        targets: dict[str, EETarget] = {}
        holding, why = [], []
        for arm, latest in self._latest.items():
            measured = state.arms[arm]
            gripper = latest.gripper if latest.gripper is not None else measured.gripper
            age = self._age(latest, sim_now, wall_now)
            if age <= self.timeout_s + _EPS:
                self._hold.pop(arm, None)
                targets[arm] = EETarget(latest.pose, gripper)
                continue
            if arm not in self._hold:
                self._hold[arm] = Pose(np.array(measured.ee_pose.position, dtype=float),
                                       np.array(measured.ee_pose.quat_xyzw, dtype=float))
            targets[arm] = EETarget(self._hold[arm], gripper)
            holding.append(arm)
            why.append(f"{arm}: no command" if latest.pose is None
                       else f"{arm}: last command {age:.3f} s old")
        reason = ""
        if holding:
            reason = (f"holding position, command older than {self.timeout_s} s ("
                      + "; ".join(why) + ")")
        return TickDecision(targets, tuple(holding), reason)


class Pacer:
    """Keeps sim time at most ``real_time_factor`` x wall time (0 = unpaced).

    ``delay(sim_elapsed, wall_elapsed)`` is how long to sleep before the next step.
    """

    def __init__(self, real_time_factor: float) -> None:
        if real_time_factor < 0:
            raise ValueError(f"real_time_factor must be >= 0, got {real_time_factor}")
        self.factor = float(real_time_factor)

    def delay(self, sim_elapsed: float, wall_elapsed: float) -> float:
        if self.factor == 0:
            return 0.0
        return max(0.0, sim_elapsed / self.factor - wall_elapsed)


def task_status_text(stages_done: int, n_stages: int, success: bool) -> str:
    """The /task/status string: ``stages=<k>/<n> success=<true|false>``."""
    return f"stages={stages_done}/{n_stages} success={'true' if success else 'false'}"
