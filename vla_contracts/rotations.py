"""Vectorised unit-quaternion helpers (``x, y, z, w``, scipy's convention), numpy only.

``quat_mul(a, b)`` is the quaternion of ``Rotation(a) * Rotation(b)`` (apply ``b`` first).
All functions broadcast over leading axes. No scipy: :func:`euler_xyz_to_quat` gives scipy's
``from_euler("xyz")`` bit for bit without it (importing ``scipy.spatial`` costs 0.25-2.6 s,
this module is on every node's import path, and the executor validates every chunk with it).
"""
from __future__ import annotations

import numpy as np


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product ``a * b`` of quaternions (..., 4) xyzw."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bx, by, bz, bw = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = aw * bx + ax * bw + ay * bz - az * by
    out[..., 1] = aw * by - ax * bz + ay * bw + az * bx
    out[..., 2] = aw * bz + ax * by - ay * bx + az * bw
    out[..., 3] = aw * bw - ax * bx - ay * by - az * bz
    return out


def _norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm over the last axis, kept (what ``np.linalg.norm(..., keepdims)`` gives)."""
    return np.sqrt(np.add.reduce(x * x, axis=-1, keepdims=True))


def quat_conj(q: np.ndarray) -> np.ndarray:
    """Inverse of a unit quaternion (..., 4)."""
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def quat_from_rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) rad -> unit quaternions (..., 4)."""
    r = np.asarray(r, dtype=np.float64)
    angle = _norm(r)
    half = 0.5 * angle
    # sin(half)/angle with its Taylor series near 0
    small = angle < 1e-8
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([r * scale, np.cos(half)], axis=-1)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) -> rotation vectors (..., 3) rad, angle in [0, pi]."""
    q = np.asarray(q, dtype=np.float64)
    q = np.where(q[..., 3:4] < 0, -q, q)
    v = q[..., :3]
    s = _norm(v)
    angle = 2.0 * np.arctan2(s, q[..., 3:4])
    small = s < 1e-8
    scale = np.where(small, 2.0 / np.maximum(q[..., 3:4], 1e-12), angle / np.where(small, 1.0, s))
    return v * scale


def quat_normalize(q: np.ndarray) -> np.ndarray:
    """Normalise quaternions (..., 4); raises ValueError on a zero quaternion."""
    q = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise ValueError("quaternion of zero norm; expected a unit quaternion x, y, z, w")
    return q / n


def euler_xyz_to_quat(euler: np.ndarray) -> np.ndarray:
    """Per-step ``(droll, dpitch, dyaw)`` (..., 3) rad -> quaternion of
    ``Rotation.from_euler("xyz", ...)`` (the chunk convention, vla_contracts/chunk_spec.py),
    bit for bit: scipy composes the elementary quaternions ``z * (y * x)`` with its product
    formula; these are that product's non-zero terms in the same order (the dropped terms are
    exact zeros; test/test_executor_fastrot.py checks it against scipy)."""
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


def rel_rotvec(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Chart coordinate of ``q`` around ``q_ref``: ``r`` with ``q = exp(r) * q_ref`` (rad)."""
    return quat_to_rotvec(quat_mul(q, quat_conj(q_ref)))


def from_rel_rotvec(r: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rel_rotvec`: ``exp(r) * q_ref``."""
    return quat_mul(quat_from_rotvec(r), q_ref)
