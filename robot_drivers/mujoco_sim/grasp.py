"""Labelled grasp assist of the MuJoCo stand-in (``driver.mujoco.grasp_assist``, off by
default): while an arm's gripper command is >= 0.5 and both of its finger pads touch the lid or
the block, that object is welded to the arm's TCP body at its current relative pose (no jump);
a gripper command below 0.5 releases it. Plain friction grasping needs none of this; the assist
is for policies that grip sloppily."""
from __future__ import annotations

import mujoco
import numpy as np


def fingers_touch(model: mujoco.MjModel, data: mujoco.MjData, finger_geoms: tuple[int, int],
                  body: int) -> bool:
    """Both finger geoms are in contact with some geom of ``body``."""
    touch = dict.fromkeys(finger_geoms, False)
    for c in data.contact[:data.ncon]:
        for g, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            if g in touch and model.geom_bodyid[other] == body:
                touch[g] = True
    return all(touch.values())


def activate_weld(model: mujoco.MjModel, data: mujoco.MjData, eq: int, body1: int,
                  body2: int) -> None:
    """Turn weld ``eq`` on with ``body2``'s current pose relative to ``body1``."""
    r1 = data.xmat[body1].reshape(3, 3)
    q1inv, rel_q = np.zeros(4), np.zeros(4)
    mujoco.mju_negQuat(q1inv, data.xquat[body1])
    mujoco.mju_mulQuat(rel_q, q1inv, data.xquat[body2])
    model.eq_data[eq, 3:6] = r1.T @ (data.xpos[body2] - data.xpos[body1])  # relpose position
    model.eq_data[eq, 6:10] = rel_q  # relpose quaternion (w x y z)
    data.eq_active[eq] = 1


def update_grasp_assist(model: mujoco.MjModel, data: mujoco.MjData, gripper_cmd: float,
                        welds: dict[str, int], objects: dict[str, int],
                        finger_geoms: tuple[int, int], tcp_body: int) -> None:
    """One control tick of the assist for one arm.

    Args:
        gripper_cmd: the arm's gripper command (0 open .. 1 closed).
        welds: object name -> weld equality id (``<arm>_grasp_<object>``).
        objects: object name -> body id.
        finger_geoms: the arm's two finger pad geom ids.
        tcp_body: the arm's TCP body id.
    """
    if gripper_cmd < 0.5:
        for eq in welds.values():
            data.eq_active[eq] = 0
        return
    if any(data.eq_active[eq] for eq in welds.values()):
        return
    for name, eq in welds.items():
        if fingers_touch(model, data, finger_geoms, objects[name]):
            activate_weld(model, data, eq, tcp_body, objects[name])
            return
