"""The ``Driver`` interface every arm backend implements, and the state types it exchanges.

Units: metres, radians, seconds; quaternions are ``x, y, z, w``; gripper 0 = open, 1 = closed.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from robot_drivers.targets import TargetRules, arms_error, target_fault
from vla_contracts.poses import EETarget, Pose


@dataclass(frozen=True)
class ArmState:
    """One arm's measured state."""

    joint_names: tuple[str, ...]
    joint_positions: np.ndarray  # rad (or m for prismatic)
    joint_velocities: np.ndarray  # rad/s
    ee_pose: Pose
    ee_twist: np.ndarray  # (6,) linear m/s then angular rad/s, base frame
    gripper: float  # 0 open .. 1 closed


@dataclass(frozen=True)
class RobotState:
    """State of every arm at one instant of the driver's clock (``stamp``, seconds)."""

    stamp: float
    arms: Mapping[str, ArmState]


@dataclass(frozen=True)
class CameraFrame:
    """One RGB frame: ``rgb`` uint8 (H, W, 3), ``stamp`` seconds on the driver's clock."""

    name: str
    stamp: float
    rgb: np.ndarray


@dataclass(frozen=True)
class Fault:
    """Why the driver stopped accepting commands (``code`` is machine-readable)."""

    code: str
    reason: str
    stamp: float = 0.0


class DriverError(RuntimeError):
    """A backend could not be created, connected or commanded."""


@dataclass
class Driver(ABC):
    """An arm (or a pair of arms) under absolute EE-target control.

    Lifecycle: ``connect()`` -> per tick ``read_state()`` / ``command()`` -> ``close()``.
    On a fault, ``command`` is ignored (the arm holds) until ``recover()`` succeeds.

    Targets are validated here, once for every backend (:meth:`command`, rules in
    :class:`~robot_drivers.targets.TargetRules`): the arm names, finite values and the
    backend's ``workspace`` box (a :class:`~robot_drivers.workspace.WorkspaceBox` attribute or
    property every backend provides); a backend implements :meth:`_send` plus the hooks it
    needs and sets its ``target_rules``.
    """

    arms: tuple[str, ...] = ("arm",)
    _fault: Fault | None = field(default=None, init=False, repr=False)
    target_rules: ClassVar[TargetRules] = TargetRules()
    paced_by_command_stamps: ClassVar[bool] = False
    """Capability: the backend times its output by the stamps of the commands it gets, so its
    host hands it the newest command's stamp (:meth:`use_command_stamps`)."""

    def use_command_stamps(self, newest_stamp: Callable[[], float]) -> None:
        """Take the host's source of the newest command's stamp (s, the host's clock); only
        for a backend that declares ``paced_by_command_stamps``.

        Raises:
            DriverError: this backend is not paced by command stamps.
        """
        raise DriverError(f"{type(self).__name__} is not paced by command stamps "
                          "(paced_by_command_stamps is False)")

    def joint_states_source(self) -> str | None:
        """Where the arm's own software already publishes its joint states (a topic of the
        host's middleware) when the backend reads them from there, else None; the host then
        does not publish them a second time."""
        return None

    @abstractmethod
    def connect(self) -> None:
        """Open the connection / load the model. Raises DriverError with the reason."""

    @abstractmethod
    def close(self) -> None:
        """Release hardware/simulator resources (idempotent)."""

    @abstractmethod
    def read_state(self) -> RobotState:
        """Measured state of every arm."""

    def command(self, targets: Mapping[str, EETarget]) -> None:
        """Command absolute EE targets (one per arm) for this tick.

        Every target is checked before anything is sent: a target outside ``workspace``,
        with non-finite values or (per ``target_rules``) a bad quaternion / gripper latches a
        :class:`Fault` (``workspace`` / ``bad_target``, or a backend's own code from
        :meth:`_check_target`) and nothing is sent; while a fault is active the command is
        ignored and the arm holds.

        Raises:
            DriverError: not connected, or ``targets`` names arms this driver does not accept
                (``target_rules.arms``).
        """
        self._require_connected()
        why = arms_error(self.target_rules, targets, self.arms)
        if why is not None:
            raise DriverError(why)
        self._refresh()
        if self._fault is not None:
            return
        box = self.workspace  # every backend has one (a field or a property)
        for arm, target in targets.items():
            stamp = self._fault_stamp(arm)
            if self._fault is not None:
                return
            bad = target_fault(self.target_rules, arm, target, box)
            if bad is None:
                bad = self._check_target(arm, target, stamp)
            if bad is not None:
                self._latch_fault(bad[0], bad[1], stamp)
                self._on_target_fault()
                return
        self._send(targets)

    def _latch_fault(self, code: str, reason: str, stamp: float) -> None:
        """Latch a fault (``stamp`` s on the driver's clock); the first one holds until
        :meth:`recover`."""
        if self._fault is None:
            self._fault = Fault(code=code, reason=reason, stamp=stamp)

    @abstractmethod
    def _send(self, targets: Mapping[str, EETarget]) -> None:
        """Send validated targets to the robot / simulator (backend-specific)."""

    def _require_connected(self) -> None:
        """Raise DriverError when ``command`` cannot run yet (default: always can)."""

    def _refresh(self) -> None:
        """Before the checks: surface faults the robot reports (may latch one)."""

    def _fault_stamp(self, arm: str) -> float:
        """Stamp (s, the driver's clock) of a fault found in ``arm``'s target; may itself
        latch a fault of the arm's health (then nothing is sent)."""
        return 0.0

    def _check_target(self, arm: str, target: EETarget, stamp: float) -> tuple[str, str] | None:
        """Backend-specific check after the common ones (e.g. IK): (fault code, reason) or
        None when the target can be sent."""
        return None

    def _on_target_fault(self) -> None:
        """Called once a target latched a fault (e.g. stop the running motion)."""

    def camera_names(self) -> tuple[str, ...]:
        """Names of the cameras this driver renders or reads (none by default)."""
        return ()

    def read_cameras(self) -> dict[str, CameraFrame]:
        """Latest frame of every camera."""
        return {}

    @property
    def fault(self) -> Fault | None:
        """The active fault, or None when the driver accepts commands."""
        return self._fault

    def recover(self) -> None:
        """Clear the fault and resume accepting commands (backends override to reset HW)."""
        self._fault = None


@dataclass(frozen=True)
class TaskStatus:
    """Progress of the scene's staged task (``stages_done`` of ``n_stages``)."""

    stages_done: int
    n_stages: int
    success: bool
    stage_names: tuple[str, ...] = ()


class SimulatedDriver(Driver):
    """A driver whose world is simulated: it owns a clock, steps on demand and runs episodes.

    ``step()`` advances exactly one control period (``1 / control_hz`` seconds of sim time),
    applying the last commanded targets; with the same seed and the same command sequence a
    lock-step run is bit-for-bit repeatable.
    """

    @property
    @abstractmethod
    def sim_time(self) -> float:
        """Seconds of simulated time since the last reset."""

    @property
    @abstractmethod
    def control_period(self) -> float:
        """Seconds of sim time one ``step()`` advances."""

    @abstractmethod
    def step(self) -> None:
        """Advance one control period."""

    @abstractmethod
    def reset_episode(self, seed: int | None = None) -> str:
        """Randomise the scene for a new episode; return its language instruction."""

    @abstractmethod
    def task_status(self) -> TaskStatus:
        """Stage-wise progress of the current episode."""
