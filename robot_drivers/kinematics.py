"""Arm kinematics with pinocchio: forward kinematics, Jacobians and damped-least-squares IK.

Units: metres, radians, seconds; poses are in the arm's base frame (the URDF root), quaternions
``x, y, z, w``.

Typical use (the MuJoCo stand-in and the ros2_control bridge both do this)::

    kin = ArmKinematics.from_urdf("panda.urdf", "panda_hand_tcp")
    pose = kin.fk(q)                       # Pose
    q_next = kin.ik_step(q, target, dt)    # one velocity-limited DLS step towards target
    q_sol = kin.solve_ik(q, target, dt)    # a few steps until the error is below tolerance

Only the joints on the path from the root to ``ee_frame`` are arm joints; every other joint of
the URDF (e.g. gripper fingers) is locked at its neutral position.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from vla_contracts.poses import Pose

__all__ = ["ArmKinematics", "IKSettings", "KinematicsError", "pose_to_se3", "se3_to_pose"]

_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")
_PRISMATIC = ("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned")


class KinematicsError(ValueError):
    """The URDF, the frame name or an argument is unusable (the message says what is allowed)."""


def _frame_id(model: pin.Model, name: str) -> int:
    """Id of frame ``name``, preferring the link (BODY) frame when a joint shares the name."""
    for ftype in (pin.FrameType.BODY, pin.FrameType.OP_FRAME, pin.FrameType.FIXED_JOINT):
        if model.existFrame(name, ftype):
            return model.getFrameId(name, ftype)
    names = sorted({f.name for f in model.frames if f.type == pin.FrameType.BODY})
    raise KinematicsError(f"frame {name!r} not in the model; links: {names}")


@dataclass(frozen=True)
class IKSettings:
    """Differential IK tuning.

    Attributes:
        damping: DLS damping lambda (m or rad); larger is more robust near singularities.
        posture_gain: nullspace pull towards the posture (1/step, 0..1).
        limit_margin: keep this far inside the joint limits (rad).
        velocity_scale: fraction of the URDF velocity limits one step may use.
        tol_pos: solve_ik stops below this position error (m).
        tol_rot: solve_ik stops below this rotation error (rad).
        max_iters: solve_ik iteration cap.
    """

    damping: float = 1e-3
    posture_gain: float = 0.05
    limit_margin: float = 1e-3
    velocity_scale: float = 1.0
    tol_pos: float = 1e-5
    tol_rot: float = 1e-4
    max_iters: int = 8

    def __post_init__(self) -> None:
        if not self.damping >= 0:
            raise KinematicsError(f"damping must be >= 0, got {self.damping}")
        if not 0 <= self.posture_gain <= 1:
            raise KinematicsError(f"posture_gain must be in [0, 1], got {self.posture_gain}")
        if self.max_iters < 1:
            raise KinematicsError(f"max_iters must be >= 1, got {self.max_iters}")


def pose_to_se3(pose: Pose) -> pin.SE3:
    """Pose (position, quat xyzw) -> pinocchio SE3."""
    x, y, z, w = (float(v) for v in pose.quat_xyzw)
    quat = pin.Quaternion(w, x, y, z)
    quat.normalize()
    return pin.SE3(quat.matrix(), np.asarray(pose.position, dtype=float).reshape(3))


def se3_to_pose(m: pin.SE3) -> Pose:
    """pinocchio SE3 -> Pose (quaternion xyzw with w >= 0)."""
    q = pin.Quaternion(m.rotation).coeffs().copy()  # x y z w
    if q[3] < 0:
        q = -q
    return Pose(position=m.translation.copy(), quat_xyzw=q)


class ArmKinematics:
    """FK / Jacobian / DLS-IK of one serial arm, built from a URDF.

    Attributes:
        model: reduced pinocchio model (arm joints only).
        joint_names: arm joint names, in q order.
        lower, upper: joint position limits (rad).
        velocity_limit: joint velocity limits (rad/s).
        posture: nullspace posture (rad), defaults to the middle of the limits.
    """

    def __init__(self, model: pin.Model, ee_frame: str, posture: np.ndarray | None = None,
                 settings: IKSettings | None = None) -> None:
        self.model = model
        self.data = model.createData()
        self.ee_frame = ee_frame
        self.frame_id = _frame_id(model, ee_frame)
        self.settings = settings or IKSettings()
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.lower = model.lowerPositionLimit.copy()
        self.upper = model.upperPositionLimit.copy()
        self.velocity_limit = model.velocityLimit.copy()
        mid = 0.5 * (self.lower + self.upper)
        self.posture = mid if posture is None else self._check_q(posture, "posture")

    @classmethod
    def from_urdf(cls, path: str | Path, ee_frame: str, posture: np.ndarray | None = None,
                  settings: IKSettings | None = None,
                  tcp_xyz: tuple[float, float, float] = (0.0, 0.0, 0.0),
                  tcp_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> "ArmKinematics":
        """Load a URDF, keep the joints from the root to ``ee_frame`` and lock the rest.

        Args:
            path: URDF file.
            ee_frame: frame (URDF link) whose pose is controlled.
            posture: nullspace posture over the arm joints (rad).
            settings: IK tuning.
            tcp_xyz: translation (m) of the controlled TCP in ``ee_frame``'s axes.
            tcp_rpy: rotation (rad, xyz Euler) of the TCP from ``ee_frame``; a non-zero
                ``tcp_xyz`` or ``tcp_rpy`` adds a frame ``<ee_frame>_tcp`` and controls it.

        Raises:
            KinematicsError: missing file, unknown frame, or a joint type other than a
                1-DoF revolute/prismatic joint on the arm path.
        """
        p = Path(path)
        if not p.is_file():
            raise KinematicsError(f"URDF {str(p)!r} does not exist")
        full = pin.buildModelFromUrdf(str(p))
        parent = full.frames[_frame_id(full, ee_frame)].parentJoint
        path_joints = {int(j) for j in full.supports[parent]} - {0}
        for j in path_joints:
            if full.joints[j].shortname() not in _REVOLUTE + _PRISMATIC:
                raise KinematicsError(
                    f"joint {full.names[j]!r} is {full.joints[j].shortname()}; only 1-DoF "
                    f"revolute/prismatic joints are supported on the arm path")
        locked = [j for j in range(1, full.njoints) if j not in path_joints]
        model = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
        name = ee_frame
        if any(abs(v) > 0 for v in (*tcp_xyz, *tcp_rpy)):
            fid = _frame_id(model, ee_frame)
            f = model.frames[fid]
            name = f"{ee_frame}_tcp"
            rot = pin.rpy.rpyToMatrix(*(float(v) for v in tcp_rpy))
            placement = f.placement * pin.SE3(rot, np.asarray(tcp_xyz, dtype=float))
            model.addFrame(pin.Frame(name, f.parentJoint, fid,
                                     placement, pin.FrameType.OP_FRAME))
        return cls(model, name, posture, settings)

    @property
    def nq(self) -> int:
        """Number of arm joints."""
        return self.model.nq

    def _check_q(self, q: np.ndarray, what: str = "q") -> np.ndarray:
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape != (self.model.nq,):
            raise KinematicsError(
                f"{what} has {q.shape[0]} values; this arm has {self.model.nq} joints "
                f"{list(self.joint_names)}")
        return q

    def fk_se3(self, q: np.ndarray) -> pin.SE3:
        """EE placement (base frame) at joint positions ``q``."""
        q = self._check_q(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[self.frame_id].copy()

    def frame_se3(self, q: np.ndarray, frame: str) -> pin.SE3:
        """Placement of any frame of the reduced model (base frame)."""
        q = self._check_q(q)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[_frame_id(self.model, frame)].copy()

    def fk(self, q: np.ndarray, quat_ref: np.ndarray | None = None) -> Pose:
        """EE pose in the base frame at joint positions ``q`` (rad).

        Args:
            q: joint positions (rad).
            quat_ref: optional reference quaternion xyzw; the result is given the sign that
                makes ``dot(quat, quat_ref) >= 0``. Without it ``w >= 0``, which flips sign
                when the orientation crosses ``w = 0`` (e.g. a tool pointing straight down);
                pass the home orientation to report a continuous quaternion.
        """
        pose = se3_to_pose(self.fk_se3(q))
        if quat_ref is not None and float(pose.quat_xyzw @ np.asarray(quat_ref, float)) < 0:
            pose = Pose(pose.position, -pose.quat_xyzw)
        return pose

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """(6, nq) EE Jacobian, rows linear (m/rad) then angular (rad/rad), base-frame axes."""
        q = self._check_q(q)
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id,
                                        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)

    def ee_twist(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """(6,) EE twist: linear m/s then angular rad/s, base-frame axes."""
        return self.jacobian(q) @ self._check_q(dq, "dq")

    def pose_error(self, q: np.ndarray, target: Pose | pin.SE3) -> np.ndarray:
        """(6,) target minus current: position (m) then rotation vector (rad), base axes."""
        t = target if isinstance(target, pin.SE3) else pose_to_se3(target)
        cur = self.fk_se3(q)
        return np.concatenate([t.translation - cur.translation,
                               pin.log3(t.rotation @ cur.rotation.T)])

    def ik_step(self, q: np.ndarray, target: Pose | pin.SE3, dt: float) -> np.ndarray:
        """One damped-least-squares step from ``q`` towards ``target``.

        The step solves ``J dq = e`` with damping, adds a nullspace pull towards the posture,
        freezes joints that would cross a limit and re-solves, and scales ``dq`` so no joint
        exceeds ``velocity_scale * velocity_limit * dt``.

        Args:
            q: current joint positions (rad).
            target: EE target in the base frame.
            dt: time the step may take (s), for the velocity limit.

        Returns:
            Next joint positions, inside the joint limits.
        """
        if not dt > 0:
            raise KinematicsError(f"dt must be > 0 s, got {dt}")
        q = self._check_q(q)
        s = self.settings
        err = self.pose_error(q, target)
        J = self.jacobian(q)
        lo, hi = self.lower + s.limit_margin, self.upper - s.limit_margin
        free = np.ones(self.nq, dtype=bool)
        dq = np.zeros(self.nq)
        for _ in range(2):
            Jf = J[:, free]
            A = Jf @ Jf.T + (s.damping ** 2) * np.eye(6)
            pinv = Jf.T @ np.linalg.solve(A, np.eye(6))
            null = np.eye(int(free.sum())) - pinv @ Jf
            dq = np.zeros(self.nq)
            dq[free] = pinv @ err + null @ (s.posture_gain * (self.posture - q)[free])
            over = ((q + dq < lo) & (dq < 0)) | ((q + dq > hi) & (dq > 0))
            if not over.any():
                break
            free &= ~over
            if not free.any():
                dq = np.zeros(self.nq)
                break
        vmax = s.velocity_scale * self.velocity_limit * dt
        ratio = np.max(np.abs(dq) / np.maximum(vmax, 1e-12))
        if ratio > 1.0:
            dq /= ratio
        return np.clip(q + dq, lo, hi)

    def solve_ik(self, q: np.ndarray, target: Pose | pin.SE3, dt: float) -> np.ndarray:
        """Repeat :meth:`ik_step` (each with the velocity budget of ``dt``) until the error is
        below tolerance or ``max_iters``; returns the best joint positions found."""
        t = target if isinstance(target, pin.SE3) else pose_to_se3(target)
        s = self.settings
        q = self._check_q(q).copy()
        budget = self.velocity_limit * s.velocity_scale * dt
        q0 = q.copy()
        for _ in range(s.max_iters):
            e = self.pose_error(q, t)
            if np.linalg.norm(e[:3]) < s.tol_pos and np.linalg.norm(e[3:]) < s.tol_rot:
                break
            q = self.ik_step(q, t, dt)
            q = np.clip(q, q0 - budget, q0 + budget)
        return q
