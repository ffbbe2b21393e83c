"""MuJoCo stand-in configuration (section ``driver.mujoco`` of config/*.yaml)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from robot_drivers.mujoco_sim.tasks import TASKS
from vla_contracts.param_schema import check_params, param

CAMERA_NAMES: tuple[str, ...] = ("scene", "wrist")
TaskName = Literal[tuple(TASKS)]  # type: ignore[valid-type]  # the task table's names


@dataclass(frozen=True)
class MujocoConfig:
    """Robot model, physics and clock, cameras and task scene of the stand-in.

    Attributes:
        robot: arm preset: ``panda`` (Franka, 7-DoF), ``z1`` or ``ur5`` (6-DoF, labelled
            kinematic stand-ins for Cybopal / ARX); see :mod:`robot_drivers.mujoco_sim.presets`.
        urdf_path: replace the preset's URDF with this file (e.g. the vendor's); empty = preset.
        ee_frame: replace the preset's controlled link (with ``urdf_path``); empty = preset.
        home: home joint positions (rad), one per arm joint; empty = preset's.
        tcp_xyz: TCP offset from ``ee_frame`` in its axes (m); unset = preset's.
        tcp_rpy: TCP rotation from ``ee_frame`` (rad, xyz Euler; TCP z = approach axis,
            fingers close along TCP y); unset = preset's.
        physics_hz: physics rate (Hz); must be an integer multiple of ``control_hz``.
        control_hz: rate of ``step()`` / EE commands (Hz).
        clock: ``lockstep`` (step() returns at once; deterministic) or ``realtime`` (step()
            sleeps so sim time keeps pace with the wall clock, for demos).
        seed: seed of the first episode's randomised placement (episode n uses seed + n
            unless reset_episode is given one).
        cameras: cameras to render, from ``scene`` and ``wrist`` (dual-arm: ``wrist`` gives
            ``<arm>_wrist`` per arm).
        camera_width: frame width (px).
        camera_height: frame height (px).
        camera_hz: render rate (Hz); frames are rendered lazily at most this often.
        arm_spacing_m: dual-arm only: distance between the two bases along y (m).
        kp: joint servo stiffness (N m / rad).
        kv: joint servo damping (N m s / rad).
        ik_damping: damped-least-squares lambda.
        posture_gain: nullspace pull towards the home posture (per IK step, 0..1).
        gripper_force: maximum finger force (N).
        grasp_assist: weld an object to the hand while the gripper is closed and both fingers
            touch it (a labelled assist, off by default: plain friction grasping completed
            15/15 scripted episodes per robot; turn it on for policies that grip sloppily).
        randomize: randomise pot and block placement per episode.
        tasks: the tasks episodes draw from (:mod:`robot_drivers.mujoco_sim.tasks`): the
            episode with scene seed s does ``tasks[s mod len(tasks)]``; the placement does not
            depend on the task.
    """

    robot: Literal["panda", "z1", "ur5"] = "panda"
    urdf_path: str = ""
    ee_frame: str = ""
    home: tuple[float, ...] = ()
    tcp_xyz: tuple[float, float, float] | None = None
    tcp_rpy: tuple[float, float, float] | None = None
    physics_hz: float = param(600.0, gt=0)
    control_hz: float = param(30.0, gt=0)
    clock: Literal["lockstep", "realtime"] = "lockstep"
    seed: int = 0
    cameras: tuple[str, ...] = param(CAMERA_NAMES, one_of=CAMERA_NAMES, unique=True)
    camera_width: int = param(96, ge=8, le=1024)
    camera_height: int = param(96, ge=8, le=1024)
    camera_hz: float = param(10.0, gt=0)
    arm_spacing_m: float = param(0.9, gt=0)
    kp: float = param(4000.0, gt=0)
    kv: float = param(200.0, ge=0)
    ik_damping: float = param(1e-3, ge=0)
    posture_gain: float = param(0.05, ge=0, le=1)
    gripper_force: float = param(20.0, gt=0)
    grasp_assist: bool = False
    randomize: bool = True
    tasks: tuple[TaskName, ...] = param(("block_in_pot",), min_items=1, unique=True)

    def __post_init__(self) -> None:
        check_params(self, "mujoco")
        ratio = self.physics_hz / self.control_hz
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"mujoco.physics_hz ({self.physics_hz}) must be a positive integer multiple "
                f"of control_hz ({self.control_hz}), e.g. {self.control_hz * 20:g}")
        if self.ee_frame and not self.urdf_path:
            raise ValueError("mujoco.ee_frame needs mujoco.urdf_path (the preset's URDF has "
                             "its own frame)")

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return int(round(self.physics_hz / self.control_hz))

    def camera_names(self, arms: tuple[str, ...]) -> tuple[str, ...]:
        """The camera streams the stand-in publishes for ``arms``: each of ``cameras``, with
        ``wrist`` one per arm (``<arm>_wrist``) when there are several arms."""
        out: list[str] = []
        for c in self.cameras:
            if c == "wrist" and len(arms) > 1:
                out += [f"{a}_wrist" for a in arms]
            else:
                out.append(c)
        return tuple(out)

