"""MuJoCo stand-in configuration (section ``driver.mujoco`` of config/*.yaml)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

CAMERA_NAMES: tuple[str, ...] = ("scene", "wrist")
TaskName = Literal["open_pot", "block_on_lid", "block_in_pot"]  # robot_drivers.mujoco_sim.tasks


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
    physics_hz: float = 600.0
    control_hz: float = 30.0
    clock: Literal["lockstep", "realtime"] = "lockstep"
    seed: int = 0
    cameras: tuple[str, ...] = CAMERA_NAMES
    camera_width: int = 96
    camera_height: int = 96
    camera_hz: float = 10.0
    arm_spacing_m: float = 0.9
    kp: float = 4000.0
    kv: float = 200.0
    ik_damping: float = 1e-3
    posture_gain: float = 0.05
    gripper_force: float = 20.0
    grasp_assist: bool = False
    randomize: bool = True
    tasks: tuple[TaskName, ...] = ("block_in_pot",)

    def __post_init__(self) -> None:
        if not self.control_hz > 0:
            raise ValueError(f"mujoco.control_hz must be > 0 Hz, got {self.control_hz}")
        ratio = self.physics_hz / self.control_hz
        if self.physics_hz <= 0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(
                f"mujoco.physics_hz ({self.physics_hz}) must be a positive integer multiple "
                f"of control_hz ({self.control_hz}), e.g. {self.control_hz * 20:g}")
        bad = [c for c in self.cameras if c not in CAMERA_NAMES]
        if bad or len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"mujoco.cameras {list(self.cameras)}: each must be one of "
                             f"{list(CAMERA_NAMES)}, no repeats")
        if not (8 <= self.camera_width <= 1024 and 8 <= self.camera_height <= 1024):
            raise ValueError(f"mujoco camera size {self.camera_width}x{self.camera_height} px: "
                             "width and height must be in [8, 1024]")
        if not self.camera_hz > 0:
            raise ValueError(f"mujoco.camera_hz must be > 0 Hz, got {self.camera_hz}")
        if self.kp <= 0 or self.kv < 0:
            raise ValueError(f"mujoco.kp must be > 0 and kv >= 0, got kp={self.kp} kv={self.kv}")
        if self.ee_frame and not self.urdf_path:
            raise ValueError("mujoco.ee_frame needs mujoco.urdf_path (the preset's URDF has "
                             "its own frame)")
        if not self.tasks or len(set(self.tasks)) != len(self.tasks):
            raise ValueError(f"mujoco.tasks {list(self.tasks)}: one or more tasks, no repeats")
        if not self.arm_spacing_m > 0:
            raise ValueError(f"mujoco.arm_spacing_m must be > 0 m, got {self.arm_spacing_m}")

    @property
    def substeps(self) -> int:
        """Physics steps per control period."""
        return int(round(self.physics_hz / self.control_hz))
