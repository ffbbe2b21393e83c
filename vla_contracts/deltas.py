"""The one implementation of the per-step EE delta math (chunk_spec.py conventions).

Per arm, step i's action is the delta from target i to target i + 1: ``dp = p_{i+1} - p_i``
(m, base frame) and ``drot = (droll, dpitch, dyaw)`` (rad) with
``R_{i+1} = Rotation.from_euler("xyz", drot) * R_i`` (left-multiplied, never added Euler
angles), followed by the absolute gripper target at step i. The last step of an episode holds
the pose (zero deltas), which is also how chunks are padded past an episode's end.

Used by the executor (integrating chunks), the demonstration recorder and the scripted expert
(applying and computing deltas) and training (deltas from recorded commands), so the four use
one convention and one implementation (integration with :func:`vla_contracts.rotations.quat_mul`,
the inverse with scipy; they agree to rounding, ~1e-15).
"""
from __future__ import annotations

import numpy as np

from vla_contracts.poses import Pose
from vla_contracts.rotations import euler_xyz_to_quat, qmul_f, quat_normalize

__all__ = ["apply_delta", "deltas_from_targets", "integrate_chunk", "integrate_deltas",
           "rotation_delta_euler"]


def integrate_chunk(anchor_pos: np.ndarray, anchor_quat: np.ndarray, d_pos: np.ndarray,
                    d_euler: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Integrate the per-step deltas of ``n`` arms from an anchor pose.

    Args:
        anchor_pos: (n, 3) start positions, m.
        anchor_quat: (n, 4) start orientations, xyzw.
        d_pos: (T, n, 3) translation deltas per step, m.
        d_euler: (T, n, 3) rotation deltas per step (droll, dpitch, dyaw), rad.

    Returns:
        ``(positions (T + 1, n, 3), quats (T + 1, n, 4), step_quats (T, n, 4))``: the poses
        after 0 .. T steps (row 0 is the anchor) and each step's rotation as a quaternion.
    """
    T = d_pos.shape[0]
    step_q = euler_xyz_to_quat(d_euler)
    positions = np.empty((T + 1,) + anchor_pos.shape)
    positions[0] = anchor_pos
    positions[1:] = anchor_pos[None] + np.cumsum(d_pos, axis=0)
    quats = np.empty((T + 1,) + anchor_quat.shape)
    quats[0] = anchor_quat
    # the sequential composition quats[i + 1] = quat_mul(step_q[i], quats[i]) in plain floats
    # (qmul_f: the same products in the same order, the same bits; one small numpy call per
    # step costs ~15x more, and the executor integrates every chunk it accepts)
    steps = step_q.tolist()
    for arm, q in enumerate(np.asarray(anchor_quat, dtype=np.float64).tolist()):
        rows = [q]
        for i in range(T):
            q = qmul_f(steps[i][arm], q)
            rows.append(q)
        quats[:, arm] = rows
    return positions, quats, step_q


def integrate_deltas(pos0: np.ndarray, quat0_xyzw: np.ndarray,
                     actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`deltas_from_targets` for one arm: the targets after each step.

    Args:
        pos0: (3,) start position, m.
        quat0_xyzw: (4,) start orientation (normalised here, as scipy's ``from_quat`` did).
        actions: (N, >= 6) per-step actions (dx dy dz droll dpitch dyaw [gripper]).

    Returns:
        ``(pos (N + 1, 3), quat (N + 1, 4))`` starting with the given pose.
    """
    a = np.asarray(actions, dtype=np.float64)
    pos, quat, _ = integrate_chunk(np.asarray(pos0, dtype=np.float64)[None],
                                   quat_normalize(quat0_xyzw)[None],
                                   a[:, None, 0:3], a[:, None, 3:6])
    return pos[:, 0], quat[:, 0]


def apply_delta(delta: np.ndarray, pose: Pose) -> Pose:
    """The pose after one step ``delta`` (>= 6 values: dx dy dz droll dpitch dyaw) from ``pose``."""
    pos, quat = integrate_deltas(pose.position, pose.quat_xyzw, np.asarray(delta)[None, :6])
    return Pose(position=pos[1], quat_xyzw=quat[1])


def rotation_delta_euler(quat_from: np.ndarray, quat_to: np.ndarray) -> np.ndarray:
    """``(droll, dpitch, dyaw)`` (..., 3) rad of the step taking ``quat_from`` to ``quat_to``
    (both (..., 4) xyzw): ``Rotation(quat_to) = from_euler("xyz", d) * Rotation(quat_from)``."""
    from scipy.spatial.transform import Rotation  # lazy, as in vla_contracts.rotations

    q_from = np.asarray(quat_from, dtype=np.float64)
    q_to = np.asarray(quat_to, dtype=np.float64)
    flat = (Rotation.from_quat(q_to.reshape(-1, 4))
            * Rotation.from_quat(q_from.reshape(-1, 4)).inv()).as_euler("xyz")
    return flat.reshape(q_to.shape[:-1] + (3,))


def deltas_from_targets(pos: np.ndarray, quat_xyzw: np.ndarray,
                        gripper: np.ndarray) -> np.ndarray:
    """One arm's absolute targets -> per-step actions.

    Args:
        pos: (N, 3) positions, m.
        quat_xyzw: (N, 4) orientations (scalar last).
        gripper: (N,) absolute gripper targets in [0, 1].

    Returns:
        float32 (N, 7): dx dy dz droll dpitch dyaw gripper; row N-1 has zero deltas.

    Raises:
        ValueError: the shapes do not match (the message lists them).
    """
    pos = np.asarray(pos, dtype=np.float64)
    n = pos.shape[0]
    if pos.shape != (n, 3) or np.shape(quat_xyzw) != (n, 4) or np.shape(gripper) != (n,):
        raise ValueError(f"need pos (N, 3), quat (N, 4), gripper (N,); got {pos.shape}, "
                         f"{np.shape(quat_xyzw)}, {np.shape(gripper)}")
    out = np.zeros((n, 7), dtype=np.float64)
    if n > 1:
        q = np.asarray(quat_xyzw, dtype=np.float64)
        out[:-1, :3] = pos[1:] - pos[:-1]
        out[:-1, 3:6] = rotation_delta_euler(q[:-1], q[1:])
    out[:, 6] = gripper
    return out.astype(np.float32)
