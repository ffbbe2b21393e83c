"""Vectorised unit-quaternion helpers (``x, y, z, w``, scipy's convention), numpy only, and
the same on rows of plain floats (``*_f``, the executor's per-tick path, bit for bit).

``quat_mul(a, b)`` is the quaternion of ``Rotation(a) * Rotation(b)`` (apply ``b`` first).
All functions broadcast over leading axes. No scipy: :func:`euler_xyz_to_quat` gives scipy's
``from_euler("xyz")`` bit for bit without it (importing ``scipy.spatial`` costs 0.25-2.6 s,
this module is on every node's import path, and the executor validates every chunk with it).
"""
from __future__ import annotations

import math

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


# ------------------------------------------------------------------ plain-float rows
# The functions above written out on rows of plain floats (one tuple per arm and instant) for
# one or two arms, bit for bit their results: the executor's 1 kHz tick and the chunk
# integration of vla_contracts.deltas. As numpy calls on (n, 4) arrays each product is ~20
# small ufunc calls, two orders of magnitude slower than a float row in a cold seam tick
# (docs/bench/executor_core.md). The products and sums are those of the array functions in the
# same order, so IEEE-754 gives the same bits; sin, cos and arctan2 are the math module's where
# numpy's float64 loops give the same results (libm's: LIBM, checked on probe values at
# import), else numpy's, one call per row set (test/test_executor_fastrot.py checks every
# function against the array one).

Row = tuple[float, ...]


def _libm_is_numpys() -> bool:
    """True when numpy's float64 sin, cos and arctan2 equal the math module's on probe
    values over the ranges the executor uses (they are libm's on x86-64 without AVX-512)."""
    rng = np.random.default_rng(12345)
    x = np.concatenate([rng.uniform(-s, s, 64) for s in (1e-9, 1e-4, 1e-2, 0.3, 3.2)])
    y = np.abs(np.concatenate([x[1:], x[:1]])) + 0.5
    return (np.sin(x).tolist() == [math.sin(v) for v in x.tolist()]
            and np.cos(x).tolist() == [math.cos(v) for v in x.tolist()]
            and np.arctan2(np.abs(x), y).tolist()
            == [math.atan2(a, b) for a, b in zip(np.abs(x).tolist(), y.tolist())])


LIBM = _libm_is_numpys()
"""Whether the float helpers call the math module (see above)."""


def _sin_cos(half: list[float]) -> tuple[list[float], list[float]]:
    if LIBM:
        return [math.sin(v) for v in half], [math.cos(v) for v in half]
    a = np.array(half)
    return np.sin(a).tolist(), np.cos(a).tolist()


def _atan2(ys: list[float], xs: list[float]) -> list[float]:
    if LIBM:
        return [math.atan2(a, b) for a, b in zip(ys, xs)]
    return np.arctan2(np.array(ys), np.array(xs)).tolist()


def qmul_f(a: Row, b: Row) -> Row:
    """:func:`quat_mul` of two xyzw quaternions as float tuples."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def from_rotvecs_f(rows: list[Row]) -> list[Row]:
    """:func:`quat_from_rotvec` of rotation vectors (rad) as float rows -> xyzw rows."""
    angles = [math.sqrt(x * x + y * y + z * z) for x, y, z in rows]
    sines, cosines = _sin_cos([a * 0.5 for a in angles])
    out = []
    for (x, y, z), ang, sn, cs in zip(rows, angles, sines, cosines):
        scale = 0.5 - ang * ang / 48.0 if ang < 1e-8 else sn / ang
        out.append((x * scale, y * scale, z * scale, cs))
    return out


def to_rotvecs_f(quats: list[Row]) -> list[Row]:
    """:func:`quat_to_rotvec` of xyzw float rows -> rotation vector rows (rad)."""
    rows = [(-x, -y, -z, -w) if w < 0 else (x, y, z, w) for x, y, z, w in quats]
    norms = [math.sqrt(x * x + y * y + z * z) for x, y, z, _ in rows]
    angles = _atan2(norms, [r[3] for r in rows])
    out = []
    for (x, y, z, w), s, ang in zip(rows, norms, angles):
        scale = 2.0 / max(w, 1e-12) if s < 1e-8 else 2.0 * ang / s
        out.append((x * scale, y * scale, z * scale))
    return out


def rel_rotvecs_f(pairs: list[tuple[Row, Row]]) -> list[Row]:
    """:func:`rel_rotvec` ``(q, q_ref)`` for every pair of xyzw rows (``q * conj(q_ref)``: the
    conjugate's negations are exact)."""
    return to_rotvecs_f([qmul_f(a, (-bx, -by, -bz, bw)) for a, (bx, by, bz, bw) in pairs])
