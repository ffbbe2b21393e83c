"""``MujocoDriver``: the MuJoCo stand-in backend (registry name ``mujoco``). No ROS.

Public API (everything a node, a test or the demo recorder calls)::

    drv = create(driver_config, arms=("arm",))   # or ("left", "right") for the dual-arm scene
    drv.connect()                                # builds the model, resets episode 0
    instruction = drv.reset_episode(seed=3)      # randomised placement; the seed's task
    drv.task                                     # the episode's TaskDef (mujoco_sim.tasks)
    drv.command({"arm": EETarget(pose, gripper)})  # absolute EE target, arm base frame
    drv.step()                                   # one control period (1 / control_hz s)
    state = drv.read_state()                     # RobotState: joints, EE pose + twist, gripper
    frames = drv.read_cameras()                  # {"scene": CameraFrame, "wrist": ...}
    status = drv.task_status()                   # TaskStatus of the episode's task
    drv.sim_time, drv.control_period, drv.fault, drv.recover(), drv.close()
    drv.object_poses()                           # privileged object poses (expert, tests)

Control: every ``step()`` solves damped-least-squares IK (pinocchio) from the previous joint
reference to the commanded EE target, then ramps the joint reference over the physics substeps
with a velocity feed-forward into stiff joint servos (gravity compensated). A target outside
``driver.workspace_min/max`` (arm base frame) or not finite becomes a fault (``workspace`` /
``bad_target``); the arm holds its last valid target until ``recover()``.

Cameras render lazily (at most ``camera_hz``) when ``read_cameras()`` is called; frames are
stamped with the sim time of the state they show. ``clock: lockstep`` makes a run bit-for-bit
repeatable for the same seed and command sequence; ``realtime`` paces ``step()`` to the wall
clock.

Grasping is plain MuJoCo contact friction (finger pads, elliptic cones); an optional, labelled
weld assist lives in :mod:`robot_drivers.mujoco_sim.grasp` (``grasp_assist``, off by default).
"""
from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import time  # noqa: E402
from collections.abc import Mapping  # noqa: E402
from functools import cached_property  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from robot_drivers.base import (  # noqa: E402
    ArmState, CameraFrame, DriverError, Fault, RobotState, SimulatedDriver, TaskStatus)
from robot_drivers.config import DriverConfig  # noqa: E402
from vla_contracts.poses import EETarget, Pose  # noqa: E402
from robot_drivers.kinematics import ArmKinematics, IKSettings, pose_to_se3  # noqa: E402
from robot_drivers.mujoco_sim import task  # noqa: E402
from robot_drivers.mujoco_sim.tasks import StageDetector, TaskDef, task_for_seed  # noqa: E402
from robot_drivers.mujoco_sim.grasp import update_grasp_assist  # noqa: E402
from robot_drivers.mujoco_sim.mjcf import FINGER_OPEN, ArmSpec, scene_xml  # noqa: E402
from robot_drivers.mujoco_sim.presets import get_preset  # noqa: E402
from robot_drivers.targets import TargetRules  # noqa: E402
from robot_drivers.workspace import WorkspaceBox  # noqa: E402

__all__ = ["MujocoDriver", "create"]

SUPPORTED_ARMS = (("arm",), ("left", "right"))
_DIVERGED = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
             mujoco.mjtWarning.mjWARN_BADQACC)


def create(config: DriverConfig, arms: tuple[str, ...]) -> "MujocoDriver":
    """Registry factory: an unconnected MujocoDriver for ``arms``."""
    return MujocoDriver(config, tuple(arms))


class MujocoDriver(SimulatedDriver):
    """The MuJoCo stand-in: one arm (``arm``) or two (``left``, ``right``) in the task scene."""

    target_rules = TargetRules(pose="strict")  # every target names exactly the driver's arms

    def __init__(self, config: DriverConfig, arms: tuple[str, ...] = ("arm",)) -> None:
        super().__init__(arms=tuple(arms))
        if self.arms not in SUPPORTED_ARMS:
            raise DriverError(f"mujoco stand-in arms {list(self.arms)}: supported layouts are "
                              f"{[list(a) for a in SUPPORTED_ARMS]}")
        self.config = config
        self.mj = config.mujoco
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self._renderer: mujoco.Renderer | None = None
        self._episode = 0
        self._ticks = 0

    # ---- lifecycle -----------------------------------------------------------------------
    def connect(self) -> None:
        """Build kinematics and the MuJoCo model, then reset episode 0 (seed ``mujoco.seed``)."""
        preset = get_preset(self.mj.robot)
        urdf = self.mj.urdf_path or str(preset.urdf_path())
        ee = self.mj.ee_frame or preset.ee_frame
        home = np.array(self.mj.home or preset.home, dtype=float)
        settings = IKSettings(damping=self.mj.ik_damping, posture_gain=self.mj.posture_gain)
        try:
            kin = ArmKinematics.from_urdf(
                urdf, ee, posture=home, settings=settings,
                tcp_xyz=self.mj.tcp_xyz if self.mj.tcp_xyz is not None else preset.tool_xyz,
                tcp_rpy=self.mj.tcp_rpy if self.mj.tcp_rpy is not None else preset.tool_rpy)
        except ValueError as exc:
            raise DriverError(f"mujoco stand-in: cannot load robot {self.mj.robot!r}: {exc}") \
                from exc
        self.kin: dict[str, ArmKinematics] = {}
        specs = []
        for i, arm in enumerate(self.arms):
            k = kin if i == 0 else ArmKinematics(kin.model.copy(), kin.ee_frame, home, settings)
            self.kin[arm] = k
            y = 0.0 if len(self.arms) == 1 else (0.5 - i) * self.mj.arm_spacing_m
            cam = "wrist" if len(self.arms) == 1 else f"{arm}_wrist"
            specs.append(ArmSpec(f"{arm}_", k, (0.0, y, preset.base_height), cam))
        self._base = {s.prefix[:-1]: np.array(s.base_pos) for s in specs}
        self._home = home
        # measured quaternions are reported in the hemisphere of the home orientation, so
        # the observation never flips sign while the tool hovers around pointing down
        self._quat_ref = {a: self.kin[a].fk(home).quat_xyzw for a in self.arms}
        try:
            xml = scene_xml(specs, self.mj.physics_hz, self.mj.kp, self.mj.kv,
                            self.mj.gripper_force, self.mj.camera_width, self.mj.camera_height)
            self.model = mujoco.MjModel.from_xml_string(xml)
            self.mjcf = xml  # the generated MJCF, for inspection (mujoco.viewer, debugging)
        except ValueError as exc:
            raise DriverError(f"mujoco stand-in: model does not compile: {exc}") from exc
        self.data = mujoco.MjData(self.model)
        self._index(specs)
        self.reset_episode(self.mj.seed)

    def _index(self, specs: list[ArmSpec]) -> None:
        m = self.model
        jid = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)  # noqa: E731
        self._qadr, self._vadr, self._act, self._fing, self._fing_v = {}, {}, {}, {}, {}
        self._grip_act, self._tcp_body, self._welds, self._finger_geoms = {}, {}, {}, {}
        for s in specs:
            arm, p = s.prefix[:-1], s.prefix
            names = s.kin.joint_names
            self._qadr[arm] = np.array([m.jnt_qposadr[jid(p + n)] for n in names])
            self._vadr[arm] = np.array([m.jnt_dofadr[jid(p + n)] for n in names])
            self._act[arm] = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR,
                                                         f"{p}act{j}")
                                       for j in range(1, len(names) + 1)])
            self._fing[arm] = np.array([m.jnt_qposadr[jid(p + "finger_l")],
                                        m.jnt_qposadr[jid(p + "finger_r")]])
            self._fing_v[arm] = np.array([m.jnt_dofadr[jid(p + "finger_l")],
                                          m.jnt_dofadr[jid(p + "finger_r")]])
            self._grip_act[arm] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, p + "gripper")
            self._tcp_body[arm] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, p + "tcp")
            self._welds[arm] = {o: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY,
                                                     f"{p}grasp_{o}") for o in ("lid", "block")}
            self._finger_geoms[arm] = (
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, p + "finger_l"),
                mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, p + "finger_r"))
        body = lambda n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n)  # noqa: E731
        self._obj_body = {"lid": body("lid"), "block": body("block")}
        self._pot_body = body("pot")
        self._free = {o: m.jnt_qposadr[jid(f"{o}_free")] for o in ("lid", "block")}
        self._cam_names = tuple(
            c for c in self._camera_list()
            if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, c) >= 0)

    def _camera_list(self) -> tuple[str, ...]:
        return self.mj.camera_names(tuple(self.arms))

    def close(self) -> None:
        """Release the renderer and the model (idempotent)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.model = self.data = None

    def _require(self) -> None:
        if self.model is None:
            raise DriverError("mujoco stand-in is not connected; call connect() first")

    # ---- episodes ------------------------------------------------------------------------
    def reset_episode(self, seed: int | None = None) -> str:
        """Reset physics, place pot (lid on) and block from ``seed`` (default: config seed +
        episode number), put the arms at home, pick the seed's task from ``mujoco.tasks``
        (:func:`~robot_drivers.mujoco_sim.tasks.task_for_seed`); returns its instruction."""
        self._require()
        m, d = self.model, self.data
        seed = self.mj.seed + self._episode if seed is None else int(seed)
        self._episode += 1
        self.seed = seed
        rng = np.random.default_rng(seed)
        mujoco.mj_resetData(m, d)
        if self.mj.randomize:
            pot = np.array([rng.uniform(*task.POT_REGION[0]), rng.uniform(*task.POT_REGION[1])])
            block = np.array([rng.uniform(*task.BLOCK_REGION[0]),
                              rng.uniform(*task.BLOCK_REGION[1])])
            yaw = rng.uniform(-0.3, 0.3)
        else:
            pot = np.array([np.mean(r) for r in task.POT_REGION])
            block = np.array([np.mean(r) for r in task.BLOCK_REGION])
            yaw = 0.0
        m.body_pos[self._pot_body] = [pot[0], pot[1], 0.0]
        a = self._free["lid"]
        d.qpos[a:a + 7] = [pot[0], pot[1], task.LID_REST_Z, 1, 0, 0, 0]
        a = self._free["block"]
        d.qpos[a:a + 7] = [block[0], block[1], task.BLOCK_HALF, np.cos(yaw / 2), 0, 0,
                           np.sin(yaw / 2)]
        self._q_ref: dict[str, np.ndarray] = {}
        self._target: dict[str, EETarget] = {}
        for arm in self.arms:
            d.qpos[self._qadr[arm]] = self._home
            d.qpos[self._fing[arm]] = FINGER_OPEN
            d.ctrl[self._act[arm]] = self._home
            d.ctrl[self._grip_act[arm]] = FINGER_OPEN
            self._q_ref[arm] = self._home.copy()
            self._target[arm] = EETarget(self.kin[arm].fk(self._home), 0.0)
        mujoco.mj_forward(m, d)
        self._ticks = 0
        self._fault = None
        self.task: TaskDef = task_for_seed(self.mj.tasks, seed)
        self._detector = StageDetector(self.task)
        self._update_status()
        self._frames: dict[str, CameraFrame] = {}
        self._last_render = -np.inf
        self._wall0 = time.monotonic()
        return self.task.instruction

    # ---- clock ---------------------------------------------------------------------------
    @property
    def sim_time(self) -> float:
        """Seconds of simulated time since the last reset."""
        return self._ticks * self.control_period

    @property
    def control_period(self) -> float:
        """Seconds of sim time one ``step()`` advances."""
        return 1.0 / self.mj.control_hz

    # ---- commands ------------------------------------------------------------------------
    @cached_property
    def workspace(self) -> WorkspaceBox:
        """The ``driver.workspace_min/max`` box targets must stay in (arm base frame; built
        once: ``command`` reads it every tick)."""
        return WorkspaceBox.from_driver_config(self.config)

    def _require_connected(self) -> None:
        self._require()

    def _fault_stamp(self, arm: str) -> float:
        return self.sim_time

    def _send(self, targets: Mapping[str, EETarget]) -> None:
        """Set the absolute EE targets (arm base frame) applied by the following steps."""
        self._target.update(targets)

    def recover(self) -> None:
        """Clear the fault; the arm keeps holding its last valid target."""
        self._fault = None

    # ---- stepping ------------------------------------------------------------------------
    def step(self) -> None:
        """Advance one control period: IK to the targets, ramp joint references, physics."""
        self._require()
        m, d = self.model, self.data
        dt, n = self.control_period, self.mj.substeps
        goals, ff = {}, {}
        for arm in self.arms:
            tgt = pose_to_se3(self._target[arm].pose)
            goals[arm] = self.kin[arm].solve_ik(self._q_ref[arm], tgt, dt)
            ff[arm] = (goals[arm] - self._q_ref[arm]) / dt * (self.mj.kv / self.mj.kp)
            d.ctrl[self._grip_act[arm]] = FINGER_OPEN * (1.0 - self._target[arm].gripper)
            if self.mj.grasp_assist:
                update_grasp_assist(m, d, self._target[arm].gripper, self._welds[arm],
                                    self._obj_body, self._finger_geoms[arm], self._tcp_body[arm])
        for s in range(1, n + 1):
            for arm in self.arms:
                ref = self._q_ref[arm] + (s / n) * (goals[arm] - self._q_ref[arm])
                d.ctrl[self._act[arm]] = ref + ff[arm]
            mujoco.mj_step(m, d)
        self._q_ref = goals
        self._ticks += 1
        bad = any(d.warning[w].number > 0 for w in _DIVERGED)  # MuJoCo reset itself
        if bad or not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            self._fault = Fault("simulation", "physics diverged (bad accelerations); call "
                                "reset_episode()", self.sim_time)
            return
        self._update_status()
        if self.mj.clock == "realtime":
            lag = self._wall0 + self.sim_time - time.monotonic()
            if lag > 0:
                time.sleep(lag)

    # ---- state ---------------------------------------------------------------------------
    def read_state(self) -> RobotState:
        """Measured joints, EE pose and twist (arm base frame), gripper of every arm."""
        self._require()
        d = self.data
        arms = {}
        multi = len(self.arms) > 1
        for arm in self.arms:
            k = self.kin[arm]
            q = d.qpos[self._qadr[arm]].copy()
            dq = d.qvel[self._vadr[arm]].copy()
            opening = float(np.mean(d.qpos[self._fing[arm]]))
            names = tuple(f"{arm}_{n}" if multi else n for n in k.joint_names)
            pose = k.fk(q, quat_ref=self._quat_ref[arm])  # sign continuous around home
            arms[arm] = ArmState(joint_names=names, joint_positions=q, joint_velocities=dq,
                                 ee_pose=pose, ee_twist=k.ee_twist(q, dq),
                                 gripper=float(np.clip(1.0 - opening / FINGER_OPEN, 0.0, 1.0)))
        return RobotState(stamp=self.sim_time, arms=arms)

    def base_position(self, arm: str) -> np.ndarray:
        """World position of an arm's base frame (m); base axes are the world axes."""
        return self._base[arm].copy()

    def object_poses(self) -> dict[str, Pose]:
        """World poses of ``pot``, ``lid`` and ``block`` (privileged; for the expert/tests)."""
        self._require()
        d, out = self.data, {}
        for name, body in (("pot", self._pot_body), *self._obj_body.items()):
            w, x, y, z = d.xquat[body]
            out[name] = Pose(position=d.xpos[body].copy(), quat_xyzw=np.array([x, y, z, w]))
        return out

    def set_object_pose(self, name: str, position: np.ndarray, quat_wxyz=(1, 0, 0, 0)) -> None:
        """Teleport ``lid`` or ``block`` (world frame) and zero its velocity (tests, scripts)."""
        if name not in self._free:
            raise DriverError(f"unknown object {name!r}; movable objects: {sorted(self._free)}")
        a = self._free[name]
        self.data.qpos[a:a + 7] = [*position, *quat_wxyz]
        dof = self.model.jnt_dofadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT,
                                                       f"{name}_free")]
        self.data.qvel[dof:dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)
        self._update_status()

    def _update_status(self) -> None:
        d = self.data
        lid, blk = self._obj_body["lid"], self._obj_body["block"]
        self._status = self._detector.update(self.model.body_pos[self._pot_body][:2],
                                             d.xpos[lid], d.xquat[lid], d.xpos[blk],
                                             t=self.sim_time)

    def task_status(self) -> TaskStatus:
        """Stage-wise progress of the current episode's task (``self.task``)."""
        self._require()
        return self._status

    # ---- cameras -------------------------------------------------------------------------
    def camera_names(self) -> tuple[str, ...]:
        return self._cam_names if self.model is not None else self._camera_list()

    def read_cameras(self) -> dict[str, CameraFrame]:
        """Latest frame of every camera; re-rendered when 1 / camera_hz of sim time passed."""
        self._require()
        now = self.sim_time
        if self._frames and now - self._last_render < 1.0 / self.mj.camera_hz - 1e-9:
            return dict(self._frames)
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.model, self.mj.camera_height,
                                                 self.mj.camera_width)
            except Exception as exc:  # GL backend missing: report how to fix it, don't carry on
                raise DriverError(f"mujoco stand-in: off-screen rendering unavailable "
                                  f"(MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {exc}") from exc
        for name in self._cam_names:
            self._renderer.update_scene(self.data, camera=name)
            self._frames[name] = CameraFrame(name=name, stamp=now,
                                             rgb=self._renderer.render().copy())
        self._last_render = now
        return dict(self._frames)
