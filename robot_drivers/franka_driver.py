"""Franka backend on franky-control (libfranka underneath).

Each tick's absolute EE target is sent as an asynchronous franky motion in
``config.stream_form`` (robot_drivers/franka_streaming.py); a new motion replaces the running
one and franky plans it from the robot's commanded state with its jerk-limited planner. The
default ``lookahead`` is a waypoint at the target with the stream's velocity (finite
differences of the targets), timed to arrive when it is due (ahead by the command latency:
franky's next cycle and libfranka's low-pass filter at ``config.cutoff_frequency``), then a
brake point inside the workspace box (``predict`` puts the next target, extrapolated, before
it); the original ``replace`` form (a ``CartesianMotion`` planned to rest at every target)
lags a moving target (franky-sim, 8 cm circle of period 2 s streamed at 30 Hz: 3.9 mm RMS
command stream against 0.6-0.75 mm; ``scripts/franka_track_circle.py`` measures every form). Waypoint
velocities are kept within 80 % of the scaled Cartesian limits, so a jump in the stream is
planned, not refused. The gripper goes through ``franky.Gripper`` (one asynchronous
move/grasp at a time). Errors
franky raises (a motion its planner rejects, a control exception, a reflex, a lost
connection) and targets outside the configured workspace box latch a :class:`Fault` with the
reason; commands are ignored (the arm holds) until :meth:`FrankaDriver.recover` succeeds.
franky is imported lazily.

Units: metres, radians, seconds; quaternions x, y, z, w (franky's ``Affine`` order);
gripper 0 = open, 1 = closed.
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from robot_drivers.base import ArmState, Driver, DriverError, RobotState
from robot_drivers.franka_streaming import TargetRate, build_motion, command_latency
from robot_drivers.targets import TargetRules

from vla_contracts.poses import EETarget, Pose
from robot_drivers.workspace import WorkspaceBox

if TYPE_CHECKING:
    from robot_drivers.backend_configs import FrankaConfig
    from robot_drivers.config import DriverConfig

JOINT_NAMES = tuple(f"fr3_joint{i}" for i in range(1, 8))


def _import_franky() -> Any:
    try:
        import franky
    except ImportError as exc:  # pragma: no cover - franky is in requirements.txt
        raise DriverError(
            f"driver backend 'franka' needs franky-control (pip install franky-control): {exc}"
        ) from None
    return franky


def _franky_errors(franky: Any) -> tuple[type[BaseException], ...]:
    """Every exception type franky raises for a failed command (planner errors are RuntimeError)."""
    names = ("ControlException", "CommandException", "NetworkException", "ProtocolException",
             "InvalidOperationException", "InvalidMotionTypeException", "RealtimeException",
             "Exception")
    return tuple(getattr(franky, n) for n in names if hasattr(franky, n)) + (RuntimeError,)


@dataclass
class FrankaDriver(Driver):
    """One Franka arm (FR3 / Panda) under franky-control.

    Args:
        config: the ``driver.franka`` section (host, dynamics factor, gripper).
        workspace: targets outside this box fault the driver (``driver.workspace_min/max``).
        arms: exactly one arm prefix.
        clock: the robot's clock (s) for state and fault stamps: wall time for a real robot;
            a simulator that runs slower than real time can pass its own.
    """

    config: "FrankaConfig | None" = None
    workspace: WorkspaceBox = field(default_factory=WorkspaceBox)
    clock: Callable[[], float] = time.monotonic
    target_rules = TargetRules(label="franka", arms="own", pose="rotation", arm_in_reason=False)
    _robot: Any = field(default=None, init=False, repr=False)
    _gripper: Any = field(default=None, init=False, repr=False)
    _franky: Any = field(default=None, init=False, repr=False)
    _errors: tuple = field(default=(), init=False, repr=False)
    _gripper_future: Any = field(default=None, init=False, repr=False)
    _gripper_sent: float | None = field(default=None, init=False, repr=False)
    _gripper_width: float = field(default=0.0, init=False, repr=False)
    _gripper_max: float = field(default=0.08, init=False, repr=False)
    _t0: float = field(default=0.0, init=False, repr=False)
    _rate: TargetRate = field(default_factory=TargetRate, init=False, repr=False)
    _max_speed: tuple[float, float] = field(default=(0.5, 0.8), init=False, repr=False)
    _lock: threading.RLock = field(default_factory=threading.RLock, init=False, repr=False)

    def __post_init__(self) -> None:
        if len(self.arms) != 1:
            raise DriverError(
                f"driver backend 'franka' drives exactly one arm; got arms={list(self.arms)} "
                "(run one driver_node per Franka)"
            )
        if self.config is None:
            from robot_drivers.backend_configs import FrankaConfig

            self.config = FrankaConfig()

    # ----------------------------------------------------------------- lifecycle
    def connect(self) -> None:
        """Connect to the FCI at ``config.host`` (and its gripper).

        Raises:
            DriverError: franky is missing or the robot / gripper cannot be reached.
        """
        franky = self._franky = _import_franky()
        self._errors = _franky_errors(franky)
        cfg = self.config
        realtime = {"enforce": franky.RealtimeConfig.Enforce,
                    "ignore": franky.RealtimeConfig.Ignore}[cfg.realtime]
        try:
            self._robot = franky.Robot(cfg.host, realtime_config=realtime)
            self._robot.relative_dynamics_factor = cfg.relative_dynamics_factor
            self._robot.recover_from_errors()
            # streamed waypoint velocities stay within 80 % of the scaled Cartesian limits
            scale = 0.8 * cfg.relative_dynamics_factor
            self._max_speed = (scale * float(self._robot.translation_velocity_limit.max),
                               scale * float(self._robot.rotation_velocity_limit.max))
        except self._errors as exc:
            self._robot = None
            raise DriverError(f"franka: cannot connect to robot at {cfg.host!r}: {exc}") from None
        if cfg.gripper:
            try:
                self._gripper = franky.Gripper(cfg.host)
                self._gripper_max = float(self._gripper.max_width) or 0.08
                self._gripper_width = float(self._gripper.width)
            except (*self._errors, getattr(franky, "GripperException", RuntimeError)) as exc:
                self.close()
                raise DriverError(
                    f"franka: cannot connect to the gripper at {cfg.host!r}: {exc} "
                    "(set driver.franka.gripper: false if no Franka Hand is attached)"
                ) from None
        self._t0 = self.clock()

    def close(self) -> None:
        """Stop any motion and drop the connection (idempotent)."""
        robot, self._robot = self._robot, None
        self._gripper = None
        self._gripper_future = None
        if robot is not None:
            try:
                robot.stop()
                robot.join_motion(timeout=1.0)
            except self._errors:
                pass  # closing: the connection goes away either way

    # ----------------------------------------------------------------- state
    def _require(self) -> Any:
        if self._robot is None:
            raise DriverError("franka: not connected; call connect() first")
        return self._robot

    def _set_fault(self, code: str, reason: str) -> None:
        self._latch_fault(code, reason, self.clock() - self._t0)

    def _poll(self) -> None:
        """Surface an error of the running asynchronous motion (franky raises it on poll)."""
        robot = self._require()
        try:
            robot.poll_motion()
        except self._errors as exc:
            self._set_fault("franka_motion", f"franky rejected or aborted the motion: {exc}")
            return
        if robot.has_errors:
            self._set_fault("franka_reflex", f"robot reports errors: {robot.state.current_errors}")

    def read_state(self) -> RobotState:
        """Joint state, EE pose and twist (base frame), gripper closure (0 open .. 1 closed)."""
        robot = self._require()
        with self._lock:
            self._poll()
            try:
                cart = robot.current_cartesian_state
                js = robot.current_joint_state
            except self._errors as exc:
                raise DriverError(f"franka: cannot read the robot state: {exc}") from None
        pose = cart.pose.end_effector_pose
        twist = cart.velocity.end_effector_twist
        if self._gripper is not None:
            try:
                self._gripper_width = float(self._gripper.width)
            except (*self._errors, getattr(self._franky, "GripperException", RuntimeError)) as exc:
                self._set_fault("franka_gripper", f"cannot read the gripper: {exc}")
        closure = float(np.clip(1.0 - self._gripper_width / self._gripper_max, 0.0, 1.0))
        arm = ArmState(
            joint_names=JOINT_NAMES,
            joint_positions=np.asarray(js.position, dtype=float).copy(),
            joint_velocities=np.asarray(js.velocity, dtype=float).copy(),
            ee_pose=Pose(np.asarray(pose.translation, dtype=float).copy(),
                         np.asarray(pose.quaternion, dtype=float).copy()),
            ee_twist=np.concatenate([np.asarray(twist.linear, dtype=float),
                                     np.asarray(twist.angular, dtype=float)]),
            gripper=closure,
        )
        return RobotState(stamp=self.clock() - self._t0, arms={self.arms[0]: arm})

    # ----------------------------------------------------------------- commands
    def command(self, targets: Mapping[str, EETarget]) -> None:
        """:meth:`Driver.command` with poll, checks and motion under one hold of the lock (a
        state read cannot fall between them)."""
        with self._lock:
            super().command(targets)

    def _require_connected(self) -> None:
        self._require()

    def _refresh(self) -> None:
        with self._lock:
            self._poll()

    def _fault_stamp(self, arm: str) -> float:
        return self.clock() - self._t0

    def _on_target_fault(self) -> None:
        with self._lock:
            self._rate.reset()
            self._stop_locked()

    def _send(self, targets: Mapping[str, EETarget]) -> None:
        """Stream this tick's absolute EE target (and gripper) to the robot; an error franky
        raises latches a ``franka_motion`` fault."""
        robot = self._require()
        target = targets[self.arms[0]]
        quat = np.asarray(target.pose.quat_xyzw, dtype=float)
        quat = quat / float(np.linalg.norm(quat))  # a rotation: the checks ensured norm > 0
        cfg, position = self.config, np.asarray(target.pose.position, dtype=float)
        with self._lock:
            lin, ang, period, due = self._rate.update(position, quat, self.clock())
            try:
                commanded = None
                if cfg.stream_form == "velocity":
                    pose = robot.state.O_T_EE_c
                    commanded = (np.asarray(pose.translation, dtype=float),
                                 np.asarray(pose.quaternion, dtype=float))
                motion = build_motion(
                    self._franky, cfg.stream_form, position, quat, lin, ang, period, due,
                    commanded, cfg.velocity_gain, self._max_speed,
                    latency=command_latency(cfg.cutoff_frequency),
                    acceleration=self._rate.acceleration, clamp=self._clamp)
                robot.move(motion, asynchronous=True, cutoff_frequency=cfg.cutoff_frequency)
            except self._errors as exc:
                self._set_fault("franka_motion", f"franky rejected the motion: {exc}")
                return
        self._command_gripper(float(target.gripper))

    def _clamp(self, position: np.ndarray) -> np.ndarray:
        """``position`` (m) moved into the workspace box (for extrapolated waypoints)."""
        return np.clip(position, self.workspace.lower, self.workspace.upper)

    def _command_gripper(self, closure: float) -> None:
        if self._gripper is None or not np.isfinite(closure):
            return
        closure = float(np.clip(closure, 0.0, 1.0))
        busy = self._gripper_future is not None and not self._gripper_future.wait(0.0)
        if busy or (self._gripper_sent is not None
                    and abs(closure - self._gripper_sent) <= self.config.gripper_deadband):
            return
        cfg = self.config
        width = (1.0 - closure) * self._gripper_max
        try:
            if closure >= 0.5:  # closing: grasp with force, accept any width below the target
                self._gripper_future = self._gripper.grasp_async(
                    width, cfg.gripper_speed, cfg.gripper_force, 0.005, self._gripper_max)
            else:
                self._gripper_future = self._gripper.move_async(width, cfg.gripper_speed)
        except (*self._errors, getattr(self._franky, "GripperException", RuntimeError)) as exc:
            self._set_fault("franka_gripper", f"gripper command failed: {exc}")
            return
        self._gripper_sent = closure

    def _stop_locked(self) -> None:
        try:
            self._robot.stop()
        except self._errors as exc:
            self._set_fault("franka_motion", f"stopping failed: {exc}")

    # ----------------------------------------------------------------- recovery
    def recover(self) -> None:
        """Clear the fault: ``recover_from_errors()`` on the robot, then accept commands again.

        Raises:
            DriverError: the robot still reports errors after recovery.
        """
        robot = self._require()
        with self._lock:
            try:
                robot.join_motion(timeout=0.5)
            except self._errors:
                pass  # the failed motion's exception is what we are recovering from
            try:
                ok = robot.recover_from_errors()
            except self._errors as exc:
                raise DriverError(f"franka: recover_from_errors failed: {exc}") from None
            if not ok or robot.has_errors:
                raise DriverError(
                    "franka: robot still reports errors after recovery: "
                    f"{robot.state.current_errors}"
                )
            self._rate.reset()
            self._fault = None


def create(config: "DriverConfig", arms: tuple[str, ...]) -> FrankaDriver:
    """Registry factory (``driver.backend: franka``)."""
    return FrankaDriver(arms=tuple(arms), config=config.franka,
                        workspace=WorkspaceBox.from_driver_config(config))
