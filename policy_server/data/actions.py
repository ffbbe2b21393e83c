"""Absolute EE targets <-> per-step delta actions (ChunkSpec conventions), numpy + scipy.

Per arm, step i's action is the delta from target i to target i + 1: ``dp = p_{i+1} - p_i``
(m, base frame) and ``drot`` with ``R_{i+1} = Rotation.from_euler("xyz", drot) * R_i``
(left-multiplied), followed by the absolute gripper target at step i. The last step holds the
pose (zero deltas), which is also how chunks are padded past an episode's end.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def deltas_from_targets(pos: np.ndarray, quat_xyzw: np.ndarray,
                        gripper: np.ndarray) -> np.ndarray:
    """One arm's absolute targets -> per-step actions.

    Args:
        pos: (N, 3) positions, m.
        quat_xyzw: (N, 4) orientations (scalar last).
        gripper: (N,) absolute gripper targets in [0, 1].

    Returns:
        float32 (N, 7): dx dy dz droll dpitch dyaw gripper; row N-1 has zero deltas.
    """
    pos = np.asarray(pos, dtype=np.float64)
    n = pos.shape[0]
    if pos.shape != (n, 3) or np.shape(quat_xyzw) != (n, 4) or np.shape(gripper) != (n,):
        raise ValueError(f"need pos (N, 3), quat (N, 4), gripper (N,); got {pos.shape}, "
                         f"{np.shape(quat_xyzw)}, {np.shape(gripper)}")
    out = np.zeros((n, 7), dtype=np.float64)
    if n > 1:
        rot = Rotation.from_quat(np.asarray(quat_xyzw, dtype=np.float64))
        out[:-1, :3] = pos[1:] - pos[:-1]
        out[:-1, 3:6] = (rot[1:] * rot[:-1].inv()).as_euler("xyz")
    out[:, 6] = gripper
    return out.astype(np.float32)


def integrate_deltas(pos0: np.ndarray, quat0_xyzw: np.ndarray,
                     actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`deltas_from_targets` for one arm: the targets after each step.

    Returns:
        ``(pos (N + 1, 3), quat (N + 1, 4))`` starting with the given pose.
    """
    actions = np.asarray(actions, dtype=np.float64)
    pos = [np.asarray(pos0, dtype=np.float64)]
    rot = [Rotation.from_quat(quat0_xyzw)]
    for a in actions:
        pos.append(pos[-1] + a[:3])
        rot.append(Rotation.from_euler("xyz", a[3:6]) * rot[-1])
    return np.stack(pos), np.stack([r.as_quat() for r in rot])
