"""Build the stand-in's MJCF: the task scene (``robot_drivers/assets/task_scene.xml``) plus one
arm per prefix, generated from the same pinocchio model the IK uses (so MuJoCo's kinematics
are exactly the URDF's), with a simple parallel gripper and a wrist camera at the TCP.

Per arm ``<p>`` the model has: joints ``<p><urdf joint name>``, a TCP body ``<p>tcp`` with a
site ``<p>tcp``, fingers ``<p>finger_l`` / ``<p>finger_r`` (slide joints, 0 = closed .. 0.04 m
= open each), actuators ``<p>act<i>`` (joint servos) and ``<p>gripper``, a wrist camera
``<p>wrist`` (single arm: ``wrist``), and inactive welds ``<p>grasp_lid`` / ``<p>grasp_block``
used by the labelled grasp assist.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from robot_drivers.kinematics import ArmKinematics
from robot_drivers.mujoco_sim import task

SCENE_XML = Path(__file__).resolve().parents[1] / "assets" / "task_scene.xml"
FINGER_OPEN = 0.04  # per-finger travel (m): 0 = closed, 0.04 = open
FINGER_HALF = (0.01, 0.008, 0.025)  # finger pad box half sizes (m), tool axes
FINGER_Z = -0.02  # finger pad centre along the tool axis (m)
PALM_Z = -0.065


def _f(v: float) -> str:
    return repr(float(v))


def _vec(v) -> str:
    return " ".join(_f(x) for x in np.asarray(v, dtype=float).reshape(-1))


def _quat_wxyz(rot: np.ndarray) -> str:
    q = pin.Quaternion(rot)
    return _vec([q.w, q.x, q.y, q.z])


def _axis(kin: ArmKinematics, j: int) -> np.ndarray:
    name = kin.model.joints[j].shortname()
    fixed = {"RX": (1, 0, 0), "RY": (0, 1, 0), "RZ": (0, 0, 1),
             "PX": (1, 0, 0), "PY": (0, 1, 0), "PZ": (0, 0, 1)}
    key = name.removeprefix("JointModel")
    if key in fixed:
        return np.array(fixed[key], dtype=float)
    return np.asarray(kin.model.joints[j].extract().axis, dtype=float)


@dataclass(frozen=True)
class ArmSpec:
    """One arm to place in the scene: prefix, kinematics, base position (world, m)."""

    prefix: str
    kin: ArmKinematics
    base_pos: tuple[float, float, float]
    wrist_camera: str


def arm_xml(arm: ArmSpec) -> str:
    """Nested bodies of one arm (base, links, TCP, gripper, wrist camera)."""
    kin, p = arm.kin, arm.prefix
    m = kin.model
    for j in range(2, m.njoints):
        if m.parents[j] != j - 1:
            raise ValueError(f"arm {p!r}: only serial chains are supported "
                             f"(joint {m.names[j]!r} has parent {m.names[m.parents[j]]!r})")
    pedestal = max(arm.base_pos[2], 0.02) / 2
    lines = [f'<body name="{p}base" pos="{_vec(arm.base_pos)}">',
             f'<geom class="visual" type="cylinder" size="0.07 {_f(pedestal)}" '
             f'pos="0 0 {_f(-arm.base_pos[2] / 2)}" rgba="0.2 0.2 0.22 1"/>']
    depth = 1
    for j in range(1, m.njoints):
        pl = m.jointPlacements[j]
        inert = m.inertias[j]
        mass = max(float(inert.mass), 1e-3)
        I = inert.inertia
        full = [I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]]
        full = [max(v, 1e-5) if k < 3 else v for k, v in enumerate(full)]
        lo, hi = kin.lower[j - 1], kin.upper[j - 1]
        jtype = "slide" if m.joints[j].shortname().startswith("JointModelP") else "hinge"
        lines.append(f'<body name="{p}link{j}" pos="{_vec(pl.translation)}" '
                     f'quat="{_quat_wxyz(pl.rotation)}" gravcomp="1">')
        lines.append(f'<inertial pos="{_vec(inert.lever)}" mass="{_f(mass)}" '
                     f'fullinertia="{_vec(full)}"/>')
        lines.append(f'<joint name="{p}{m.names[j]}" type="{jtype}" axis="{_vec(_axis(kin, j))}" '
                     f'range="{_f(lo)} {_f(hi)}" armature="0.1" damping="0.5"/>')
        if j + 1 < m.njoints:
            child = m.jointPlacements[j + 1].translation
        else:  # last link: stop short of the palm so the wrist camera sees past it
            child = m.frames[kin.frame_id].placement.translation
            length = float(np.linalg.norm(child))
            child = child * max(0.0, 1.0 - 0.11 / length) if length > 0 else child
        if np.linalg.norm(child) > 1e-4:
            lines.append(f'<geom class="visual" type="capsule" fromto="0 0 0 {_vec(child)}" '
                         f'size="0.035" rgba="0.85 0.85 0.88 1"/>')
        else:
            lines.append('<geom class="visual" type="sphere" size="0.04" rgba="0.85 0.85 0.88 1"/>')
        depth += 1
    tcp = m.frames[kin.frame_id]
    if tcp.parentJoint != m.njoints - 1:
        raise ValueError(f"arm {p!r}: EE frame {kin.ee_frame!r} must hang off the last joint")
    fh = _vec(FINGER_HALF)
    lines += [
        f'<body name="{p}tcp" pos="{_vec(tcp.placement.translation)}" '
        f'quat="{_quat_wxyz(tcp.placement.rotation)}" gravcomp="1">',
        f'<site name="{p}tcp" size="0.005" rgba="1 0 0 1" group="4"/>',
        f'<geom name="{p}palm" type="box" pos="0 0 {_f(PALM_Z)}" size="0.02 0.06 0.012" '
        f'mass="0.4" rgba="0.9 0.9 0.9 1"/>',
        f'<geom class="visual" type="cylinder" pos="0 0 {_f(PALM_Z - 0.03)}" size="0.03 0.02" '
        f'rgba="0.9 0.9 0.9 1"/>',
        f'<camera name="{arm.wrist_camera}" pos="0.06 0 {_f(PALM_Z - 0.02)}" '
        f'xyaxes="0 -1 0 -0.966 0 -0.259" fovy="75"/>',
        f'<body name="{p}finger_l" gravcomp="1">',
        f'<joint name="{p}finger_l" type="slide" axis="0 1 0" range="0 {_f(FINGER_OPEN)}" '
        f'damping="5" armature="0.01"/>',
        f'<geom name="{p}finger_l" type="box" pos="0 {_f(FINGER_HALF[1])} {_f(FINGER_Z)}" '
        f'size="{fh}" mass="0.05" friction="1.5 0.02 0.001" condim="4" rgba="0.3 0.3 0.3 1"/>',
        '</body>',
        f'<body name="{p}finger_r" gravcomp="1">',
        f'<joint name="{p}finger_r" type="slide" axis="0 -1 0" range="0 {_f(FINGER_OPEN)}" '
        f'damping="5" armature="0.01"/>',
        f'<geom name="{p}finger_r" type="box" pos="0 {_f(-FINGER_HALF[1])} {_f(FINGER_Z)}" '
        f'size="{fh}" mass="0.05" friction="1.5 0.02 0.001" condim="4" rgba="0.3 0.3 0.3 1"/>',
        '</body>',
        '</body>',
    ]
    lines += ["</body>"] * depth
    return "\n".join(lines)


def actuators_xml(arm: ArmSpec, kp: float, kv: float, gripper_force: float) -> str:
    """Joint servos ``force = kp (ctrl - q) - kv qdot`` (ctrl carries a velocity feed-forward
    term) and the gripper servo on the left finger (the right one follows by equality)."""
    m, p = arm.kin.model, arm.prefix
    out = [f'<general name="{p}act{j}" joint="{p}{m.names[j]}" gainprm="{_f(kp)}" '
           f'biastype="affine" biasprm="0 {_f(-kp)} {_f(-kv)}"/>' for j in range(1, m.njoints)]
    out.append(f'<position name="{p}gripper" joint="{p}finger_l" kp="400" kv="10" '
               f'ctrlrange="0 {_f(FINGER_OPEN)}" forcerange="{_f(-gripper_force)} '
               f'{_f(gripper_force)}"/>')
    return "\n".join(out)


def equalities_xml(arm: ArmSpec) -> str:
    p = arm.prefix
    return "\n".join([
        f'<joint name="{p}finger_couple" joint1="{p}finger_r" joint2="{p}finger_l" '
        f'polycoef="0 1 0 0 0"/>',
        f'<weld name="{p}grasp_lid" body1="{p}tcp" body2="lid" active="false"/>',
        f'<weld name="{p}grasp_block" body1="{p}tcp" body2="block" active="false"/>',
    ])


def _look_at(pos: np.ndarray, target: np.ndarray) -> str:
    f = target - pos
    f /= np.linalg.norm(f)
    x = np.cross(f, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, f)
    return _vec(np.concatenate([x, y]))


def scene_xml(arms: list[ArmSpec], physics_hz: float, kp: float, kv: float,
              gripper_force: float, width: int, height: int) -> str:
    """The whole MJCF document as a string."""
    cam_pos = np.array([0.85, 0.0, 0.5])
    outer = task.POT_INNER + task.POT_WALL
    fields = dict(
        timestep=_f(1.0 / physics_hz), offwidth=max(width, 640), offheight=max(height, 480),
        scene_cam_pos=_vec(cam_pos), scene_cam_xyaxes=_look_at(cam_pos, np.array([0.36, 0, 0.0])),
        pot_outer=_f(outer), wall_off=_f(task.POT_INNER + task.POT_WALL / 2),
        wall_half_t=_f(task.POT_WALL / 2), wall_z=_f(task.POT_HEIGHT / 2),
        lid_z=_f(task.LID_REST_Z), lid_half=_f(task.LID_HALF), lid_thick=_f(task.LID_THICK),
        handle_z=_f(task.HANDLE_CENTER_Z), handle_half=_vec(task.HANDLE_HALF),
        block_half=_f(task.BLOCK_HALF),
        arms="\n".join(arm_xml(a) for a in arms),
        equalities="\n".join(equalities_xml(a) for a in arms),
        actuators="\n".join(actuators_xml(a, kp, kv, gripper_force) for a in arms),
    )
    return SCENE_XML.read_text().format(**fields)
