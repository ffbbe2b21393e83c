"""ARX arms (X5, L5, ...) on the vendor's Python SDK ``arx5-interface`` (module
``arx5_interface``, real-stanford/arx5-sdk), one ``Arx5CartesianController`` per arm / CAN bus.

SDK calls this backend makes (a test fake implements exactly these):
``Arx5CartesianController(model, interface)``, ``.get_robot_config()`` (``joint_dof``,
``gripper_width``, ``urdf_path``, ``joint_pos_min/max``, ``base_link_name``, ``eef_link_name``,
``gravity_vector``), ``.reset_to_home()``, ``.get_timestamp()``, ``.get_joint_state()``
(``pos()``, ``vel()``, ``gripper_pos``), ``.get_eef_state()`` (``pose_6d()``, ``timestamp``,
``gripper_pos``), ``.get_gain()`` (``kp()``), ``.multi_trial_ik(pose_6d, q, n)``,
``.set_eef_cmd(EEFState)``; ``EEFState(pose_6d, gripper_pos)`` with ``.timestamp``;
``Arx5Solver(urdf, dof, qmin, qmax, base, eef, gravity).get_ik_status_name(status)``.

SDK conventions: ``pose_6d`` = x, y, z (m) then roll, pitch, yaw (rad) as extrinsic x-y-z
Euler angles (scipy ``"xyz"``, checked against pinocchio FK of the SDK's URDF);
``gripper_pos`` = finger opening in metres (0 closed .. ``gripper_width`` open). This module
converts to the stack's conventions: quaternions x, y, z, w and gripper 0 open .. 1 closed.

Faults: a target outside the workspace box (``workspace``), a target the SDK's IK cannot
reach (``arx_ik``; the SDK itself would only log a warning and clip), and the SDK dropping an
arm to damping after over-current or bad joint data (``arx_emergency``; ``recover()``
reconnects that arm, which is what the SDK asks for).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation

from robot_drivers.base import ArmState, Driver, DriverError, RobotState
from robot_drivers.targets import TargetRules

from vla_contracts.poses import EETarget, Pose
from robot_drivers.workspace import WorkspaceBox

if TYPE_CHECKING:
    from robot_drivers.backend_configs import ArxConfig
    from robot_drivers.config import DriverConfig

SDK_MODULE = "arx5_interface"
_SDK_ERRORS = (RuntimeError, ValueError)  # pybind11 maps std::runtime_error / invalid_argument


def import_sdk() -> Any:
    """The vendor SDK module.

    Raises:
        DriverError: the SDK is not installed (names the package to install).
    """
    try:
        import arx5_interface
    except ImportError as exc:
        raise DriverError(
            f"driver backend 'arx' needs the ARX vendor SDK: module {SDK_MODULE!r} is not "
            f"importable ({exc}); install it with `pip install arx5-interface` "
            "(or put the SDK's python/ folder on PYTHONPATH)"
        ) from None
    return arx5_interface


def pose6d_to_pose(pose_6d: np.ndarray) -> Pose:
    """SDK ``pose_6d`` (x, y, z, roll, pitch, yaw) -> Pose (position, quat xyzw)."""
    p = np.asarray(pose_6d, dtype=float).reshape(6)
    return Pose(p[:3].copy(), Rotation.from_euler("xyz", p[3:]).as_quat())


def pose_to_pose6d(pose: Pose) -> np.ndarray:
    """Pose -> SDK ``pose_6d`` (x, y, z, roll, pitch, yaw)."""
    rpy = Rotation.from_quat(np.asarray(pose.quat_xyzw, dtype=float)).as_euler("xyz")
    return np.concatenate([np.asarray(pose.position, dtype=float), rpy])


@dataclass
class _Arm:
    ctrl: Any
    solver: Any
    gripper_width: float
    dof: int
    last_pose: Pose | None = None
    last_stamp: float | None = None
    twist: np.ndarray = field(default_factory=lambda: np.zeros(6))


@dataclass
class ArxDriver(Driver):
    """One or two ARX arms, each on its own CAN interface.

    Args:
        arms: arm prefixes, in the order of ``config.interfaces``.
        config: the ``driver.arx`` section (model, CAN interfaces, preview time).
        workspace: targets outside this box fault the driver (``driver.workspace_min/max``).
        sdk: the SDK module; None imports ``arx5_interface`` on :meth:`connect`.
    """

    config: "ArxConfig | None" = None
    workspace: WorkspaceBox = field(default_factory=WorkspaceBox)
    sdk: Any = None
    _arms: dict[str, _Arm] = field(default_factory=dict, init=False, repr=False)
    # (arm, pose_6d, gripper width m, SDK stamp s) of each target checked by this command
    _plans: list[tuple[_Arm, Any, float, float]] = field(default_factory=list, init=False,
                                                          repr=False)
    target_rules = TargetRules(label="arx", arms="known", pose="box")

    def __post_init__(self) -> None:
        if self.config is None:
            from robot_drivers.backend_configs import ArxConfig

            self.config = ArxConfig()
        if len(self.config.interfaces) != len(self.arms):
            raise DriverError(
                f"driver.arx.interfaces {list(self.config.interfaces)} must name one CAN "
                f"interface per arm {list(self.arms)}"
            )

    # ----------------------------------------------------------------- lifecycle
    def connect(self) -> None:
        """Open every arm's controller and drive it to the SDK's home pose.

        Raises:
            DriverError: the SDK is missing, the model is unknown, or a CAN interface / arm is
                not available (the message names which).
        """
        if self.sdk is None:
            self.sdk = import_sdk()
        for arm in self.arms:
            self._open_arm(arm)

    def _open_arm(self, arm: str) -> None:
        sdk, cfg = self.sdk, self.config
        iface = cfg.interfaces[self.arms.index(arm)]
        try:
            ctrl = sdk.Arx5CartesianController(cfg.model, iface)
        except _SDK_ERRORS as exc:
            raise DriverError(
                f"arx: cannot open arm {arm!r} (model {cfg.model!r}) on CAN interface {iface!r}: "
                f"{exc}; check that the interface is up (`ip link show {iface}`) and the arm is "
                "powered"
            ) from None
        rc = ctrl.get_robot_config()
        solver = sdk.Arx5Solver(rc.urdf_path, rc.joint_dof, rc.joint_pos_min, rc.joint_pos_max,
                                rc.base_link_name, rc.eef_link_name, rc.gravity_vector)
        ctrl.reset_to_home()  # also ramps the gains up from the SDK's initial damping
        self._arms[arm] = _Arm(ctrl=ctrl, solver=solver, gripper_width=float(rc.gripper_width),
                               dof=int(rc.joint_dof))

    def close(self) -> None:
        """Drop the controllers; the SDK sets the motors to damping/passive on destruction."""
        self._arms.clear()

    def _arm(self, arm: str) -> _Arm:
        if not self._arms:
            raise DriverError("arx: not connected; call connect() first")
        if arm not in self._arms:
            raise DriverError(f"arx: unknown arm {arm!r}; arms: {list(self._arms)}")
        return self._arms[arm]

    def _check_health(self, arm: str, a: _Arm) -> None:
        if not np.any(np.asarray(a.ctrl.get_gain().kp())):
            self._latch_fault(
                "arx_emergency",
                f"arm {arm!r}: the SDK dropped the arm to damping (kp = 0) after over-current or "
                "bad joint data; recover() reconnects it",
                float(a.ctrl.get_timestamp()),
            )

    # ----------------------------------------------------------------- state
    def read_state(self) -> RobotState:
        """Joint and EE state of every arm; EE twist by finite differences of SDK poses."""
        arms: dict[str, ArmState] = {}
        stamp = 0.0
        for arm in self.arms:
            a = self._arm(arm)
            self._check_health(arm, a)
            js = a.ctrl.get_joint_state()
            eef = a.ctrl.get_eef_state()
            pose = pose6d_to_pose(eef.pose_6d())
            t = float(eef.timestamp)
            if a.last_pose is not None and a.last_stamp is not None and t > a.last_stamp:
                dt = t - a.last_stamp
                rot = (Rotation.from_quat(pose.quat_xyzw)
                       * Rotation.from_quat(a.last_pose.quat_xyzw).inv())
                a.twist = np.concatenate([(pose.position - a.last_pose.position) / dt,
                                          rot.as_rotvec() / dt])
            a.last_pose, a.last_stamp = pose, t
            closure = 1.0 - float(js.gripper_pos) / a.gripper_width
            arms[arm] = ArmState(
                joint_names=tuple(f"{arm}_joint{i + 1}" for i in range(a.dof)),
                joint_positions=np.asarray(js.pos(), dtype=float).copy(),
                joint_velocities=np.asarray(js.vel(), dtype=float).copy(),
                ee_pose=pose,
                ee_twist=a.twist.copy(),
                gripper=float(np.clip(closure, 0.0, 1.0)),
            )
            stamp = max(stamp, t)
        return RobotState(stamp=stamp, arms=arms)

    # ----------------------------------------------------------------- commands
    def _refresh(self) -> None:
        self._plans = []

    def _fault_stamp(self, arm: str) -> float:
        a = self._arm(arm)
        self._check_health(arm, a)
        return float(a.ctrl.get_timestamp())

    def _check_target(self, arm: str, target: EETarget, stamp: float) -> tuple[str, str] | None:
        """The SDK's IK must reach the target (``arx_ik``); a reachable one is planned."""
        a = self._arm(arm)
        pose_6d = pose_to_pose6d(target.pose)
        q = np.asarray(a.ctrl.get_joint_state().pos(), dtype=float)
        status, _ = a.ctrl.multi_trial_ik(pose_6d, q, 0)
        if int(status) != 0:
            return ("arx_ik",
                    f"arm {arm!r}: target position {np.round(target.pose.position, 4).tolist()} "
                    f"is not reachable: SDK IK status {a.solver.get_ik_status_name(int(status))} "
                    f"({int(status)})")
        closure = float(np.clip(target.gripper, 0.0, 1.0))
        self._plans.append((a, pose_6d, (1.0 - closure) * a.gripper_width, stamp))
        return None

    def _send(self, targets: Mapping[str, EETarget]) -> None:
        """Send each checked arm's EE target, stamped ``preview_time_s`` after its check."""
        for a, pose_6d, width, now in self._plans:
            cmd = self.sdk.EEFState(pose_6d, width)
            cmd.timestamp = now + self.config.preview_time_s
            a.ctrl.set_eef_cmd(cmd)

    # ----------------------------------------------------------------- recovery
    def recover(self) -> None:
        """Clear the fault; an arm the SDK dropped to damping is reconnected and sent home.

        Raises:
            DriverError: reconnecting an arm failed (the fault stays active).
        """
        if self._fault is not None and self._fault.code == "arx_emergency":
            for arm, a in list(self._arms.items()):
                if not np.any(np.asarray(a.ctrl.get_gain().kp())):
                    del self._arms[arm]
                    self._open_arm(arm)
        self._fault = None


def create(config: "DriverConfig", arms: tuple[str, ...]) -> ArxDriver:
    """Registry factory (``driver.backend: arx``)."""
    return ArxDriver(arms=tuple(arms), config=config.arx,
                     workspace=WorkspaceBox.from_driver_config(config))
