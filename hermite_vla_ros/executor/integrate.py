"""Chunk integration of the executor in plain floats, bit for bit the shared implementation
(:func:`vla_contracts.deltas.integrate_chunk`, scipy's ``from_euler("xyz")``;
test/test_executor_fastrot.py). Shapes use ``n`` = number of arms, ``T`` = chunk steps."""
from __future__ import annotations

import numpy as np


def euler_xyz_to_quat_fast(euler: np.ndarray) -> np.ndarray:
    """:func:`vla_contracts.rotations.euler_xyz_to_quat` (scipy ``from_euler("xyz")``) bit for
    bit: scipy composes the elementary quaternions ``z * (y * x)`` with its product formula;
    these are that product's non-zero terms in the same order (the dropped terms are exact
    zeros), without scipy's per-call overhead. (..., 3) rad -> (..., 4) xyzw."""
    e = np.asarray(euler, dtype=np.float64)
    half = e / 2
    c, s = np.cos(half), np.sin(half)
    cx, cy, cz = c[..., 0], c[..., 1], c[..., 2]
    sx, sy, sz = s[..., 0], s[..., 1], s[..., 2]
    a0, a1, a2, a3 = cy * sx, cx * sy, -(sy * sx), cy * cx  # y * x
    out = np.empty(e.shape[:-1] + (4,))
    out[..., 0] = cz * a0 - sz * a1
    out[..., 1] = cz * a1 + sz * a0
    out[..., 2] = cz * a2 + a3 * sz
    out[..., 3] = cz * a3 - sz * a2
    return out


def integrate_chunk_fast(anchor_pos: np.ndarray, anchor_quat: np.ndarray, d_pos: np.ndarray,
                         d_euler: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`vla_contracts.deltas.integrate_chunk`, bit for bit (the same products in the same
    order), with the sequential quaternion composition in plain floats instead of one small
    numpy call per step (a chunk is integrated at every submission: ~20x faster for T = 50).
    Shapes: (n, 3), (n, 4), (T, n, 3), (T, n, 3) -> (T + 1, n, 3), (T + 1, n, 4), (T, n, 4)."""
    T = d_pos.shape[0]
    step_q = euler_xyz_to_quat_fast(d_euler)
    positions = np.empty((T + 1,) + anchor_pos.shape)
    positions[0] = anchor_pos
    positions[1:] = anchor_pos[None] + np.cumsum(d_pos, axis=0)
    quats = np.empty((T + 1,) + anchor_quat.shape)
    quats[0] = anchor_quat
    steps = step_q.tolist()
    for arm, q in enumerate(np.asarray(anchor_quat, dtype=np.float64).tolist()):
        bx, by, bz, bw = q
        rows = [q]
        for i in range(T):
            ax, ay, az, aw = steps[i][arm]
            bx, by, bz, bw = (aw * bx + ax * bw + ay * bz - az * by,
                              aw * by - ax * bz + ay * bw + az * bx,
                              aw * bz + ax * by - ay * bx + az * bw,
                              aw * bw - ax * bx - ay * by - az * bz)
            rows.append((bx, by, bz, bw))
        quats[:, arm] = rows
    return positions, quats, step_q
