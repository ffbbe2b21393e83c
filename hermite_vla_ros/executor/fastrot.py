"""Quaternion helpers of the executor's per-tick path, bit for bit those of
:mod:`vla_contracts.rotations` (numpy only).

At 1 kHz every microsecond of a tick counts, and a tick composes a handful of quaternions
for one or two arms: as numpy calls on (n, 4) arrays each product costs ~20 small ufunc
calls. These do the same arithmetic in plain floats (the same products and sums in the
same order, so IEEE-754 gives the same bits); the transcendental functions (sin, cos,
arctan2) stay numpy's, called on arrays of the shapes the shared functions use (numpy's
arctan2 is not libm's), so every result equals the shared one bit for bit
(test/test_executor_fastrot.py).
"""
from __future__ import annotations

import math

import numpy as np

from vla_contracts import rotations as R

__all__ = ["quat_mul", "quat_from_rotvec", "quat_to_rotvec", "rel_rotvec", "from_rel_rotvec"]


def _small(x: np.ndarray) -> bool:
    return isinstance(x, np.ndarray) and x.ndim == 2 and x.dtype == np.float64


def quat_from_rotvec(r: np.ndarray) -> np.ndarray:
    """:func:`vla_contracts.rotations.quat_from_rotvec` for (n, 3) float64 (others: shared)."""
    if not (_small(r) and r.shape[1] == 3):
        return R.quat_from_rotvec(r)
    rows = r.tolist()
    angles = [math.sqrt(x * x + y * y + z * z) for x, y, z in rows]
    half = np.array(angles).reshape(-1, 1) * 0.5
    sines, cosines = np.sin(half).ravel().tolist(), np.cos(half).ravel().tolist()
    out = []
    for (x, y, z), ang, sn, cs in zip(rows, angles, sines, cosines):
        scale = 0.5 - ang * ang / 48.0 if ang < 1e-8 else sn / ang
        out.append((x * scale, y * scale, z * scale, cs))
    return np.array(out, dtype=np.float64)


def quat_to_rotvec(q: np.ndarray) -> np.ndarray:
    """:func:`vla_contracts.rotations.quat_to_rotvec` for (n, 4) float64 (others: shared)."""
    if not (_small(q) and q.shape[1] == 4):
        return R.quat_to_rotvec(q)
    rows = [(-x, -y, -z, -w) if w < 0 else (x, y, z, w) for x, y, z, w in q.tolist()]
    norms = [math.sqrt(x * x + y * y + z * z) for x, y, z, _ in rows]
    angles = (2.0 * np.arctan2(np.array(norms).reshape(-1, 1),
                               np.array([w for *_, w in rows]).reshape(-1, 1))).ravel().tolist()
    out = []
    for (x, y, z, w), s, ang in zip(rows, norms, angles):
        scale = 2.0 / max(w, 1e-12) if s < 1e-8 else ang / s
        out.append((x * scale, y * scale, z * scale))
    return np.array(out, dtype=np.float64)


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`vla_contracts.rotations.quat_mul` for two float64 arrays of one shape (n, 4) (or
    (4,)); other shapes go to the shared one."""
    if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape
            and a.ndim <= 2 and a.shape[-1] == 4 and a.dtype == np.float64
            and b.dtype == np.float64):
        return R.quat_mul(a, b)
    rows = []
    for (ax, ay, az, aw), (bx, by, bz, bw) in zip(a.reshape(-1, 4).tolist(),
                                                  b.reshape(-1, 4).tolist()):
        rows.append((aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz))
    return np.array(rows, dtype=np.float64).reshape(a.shape)


def rel_rotvec(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """:func:`vla_contracts.rotations.rel_rotvec`: ``r`` with ``q = exp(r) * q_ref`` (rad)."""
    return quat_to_rotvec(quat_mul(np.asarray(q, dtype=np.float64), R.quat_conj(q_ref)))


def from_rel_rotvec(r: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """:func:`vla_contracts.rotations.from_rel_rotvec`: ``exp(r) * q_ref``."""
    return quat_mul(quat_from_rotvec(np.asarray(r, dtype=np.float64)),
                    np.asarray(q_ref, dtype=np.float64))
