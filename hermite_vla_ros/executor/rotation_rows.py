"""Quaternion arithmetic of the executor's per-tick path on rows of plain floats (one tuple
per arm and instant): :mod:`vla_contracts.rotations` (the numpy implementation everything
else uses) written out for one or two arms, bit for bit its results (numpy only at import).

At 1 kHz every microsecond of a tick counts, and a tick composes a handful of quaternions for
one or two arms: as numpy calls on (n, 4) arrays each product is ~20 small ufunc calls, two
orders of magnitude slower than a float row in a cold seam tick (docs/bench/executor_core.md).
The products and
sums are those of the shared functions in the same order, so IEEE-754 gives the same bits;
sin, cos and arctan2 are the math module's where numpy's float64 loops give the same results
(libm's: :data:`LIBM`, checked on probe values at import), else numpy's, one call per row set
(test/test_executor_fastrot.py checks every function against the shared one).
"""
from __future__ import annotations

import math

import numpy as np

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
    """:func:`vla_contracts.rotations.quat_mul` of two xyzw quaternions as float tuples."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def from_rotvecs_f(rows: list[Row]) -> list[Row]:
    """:func:`vla_contracts.rotations.quat_from_rotvec` of rotation vectors (rad) as float
    rows -> xyzw rows."""
    angles = [math.sqrt(x * x + y * y + z * z) for x, y, z in rows]
    sines, cosines = _sin_cos([a * 0.5 for a in angles])
    out = []
    for (x, y, z), ang, sn, cs in zip(rows, angles, sines, cosines):
        scale = 0.5 - ang * ang / 48.0 if ang < 1e-8 else sn / ang
        out.append((x * scale, y * scale, z * scale, cs))
    return out


def to_rotvecs_f(quats: list[Row]) -> list[Row]:
    """:func:`vla_contracts.rotations.quat_to_rotvec` of xyzw float rows -> rotation vector
    rows (rad)."""
    rows = [(-x, -y, -z, -w) if w < 0 else (x, y, z, w) for x, y, z, w in quats]
    norms = [math.sqrt(x * x + y * y + z * z) for x, y, z, _ in rows]
    angles = _atan2(norms, [r[3] for r in rows])
    out = []
    for (x, y, z, w), s, ang in zip(rows, norms, angles):
        scale = 2.0 / max(w, 1e-12) if s < 1e-8 else 2.0 * ang / s
        out.append((x * scale, y * scale, z * scale))
    return out


def rel_rotvecs_f(pairs: list[tuple[Row, Row]]) -> list[Row]:
    """:func:`vla_contracts.rotations.rel_rotvec` ``(q, q_ref)`` for every pair of xyzw rows
    (``q * conj(q_ref)`` written out: the conjugate's negations are exact)."""
    prods = []
    for (ax, ay, az, aw), (bx, by, bz, bw) in pairs:
        cx, cy, cz = -bx, -by, -bz
        prods.append((aw * cx + ax * bw + ay * cz - az * cy,
                      aw * cy - ax * cz + ay * bw + az * cx,
                      aw * cz + ax * cy - ay * cx + az * bw,
                      aw * bw - ax * cx - ay * cy - az * cz))
    return to_rotvecs_f(prods)
