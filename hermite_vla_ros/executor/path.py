"""Absolute EE paths the executor follows: an integrated chunk, a constant hold pose, or any
pose function (:class:`FunctionPath`).

A chunk conditioned on an observation stamped ``s`` (seconds) has step ``i`` scheduled at
``s + (i + 1) * dt``. Integrated from an anchor pose ``(p_0, q_0)`` at time ``s``:
``p_{i+1} = p_i + d_i`` and ``q_{i+1} = from_euler("xyz", r_i) * q_i`` (vla_contracts/chunk_spec.py, vla_contracts/deltas.py).
Between step times the translation is linear, or (``cubic``) a C1 cubic Hermite curve through
the step positions with Catmull-Rom tangents (no velocity staircase at control rates above the
chunk rate; collinear equal steps stay exactly linear); rotation is geodesic. Before ``s`` it
is the anchor, after the last step the last pose. Shapes use ``n`` = number of arms.
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from hermite_vla_ros.executor.fastrot import quat_from_rotvec, quat_mul, rel_rotvec
from vla_contracts.rotations import quat_to_rotvec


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


@dataclass
class PoseSample:
    """Poses of every arm at one instant: position (n, 3) m, quat (n, 4) xyzw, gripper (n,)."""

    position: np.ndarray
    quat: np.ndarray
    gripper: np.ndarray


@dataclass
class ChunkPath:
    """One accepted chunk integrated into absolute poses.

    Attributes:
        seq: acceptance sequence number (1, 2, ...).
        stamp: observation stamp the chunk was conditioned on (s).
        dt: chunk step period (s).
        positions: (T + 1, n, 3) poses at ``stamp + j * dt``, j = 0 (anchor) .. T.
        quats: (T + 1, n, 4).
        step_rotvecs: (T, n, 3) rotation of each step as a rotation vector (rad).
        grippers: (T, n) absolute gripper target of each step.
        t_start: time of the first tick taken from this chunk (None until it is used).
        tangents: (T + 1, n, 3) per-step position tangents for cubic interpolation (None =
            linear).
    """

    seq: int
    stamp: float
    dt: float
    positions: np.ndarray
    quats: np.ndarray
    step_rotvecs: np.ndarray
    grippers: np.ndarray
    t_start: float | None = field(default=None)
    tangents: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def integrate(cls, seq: int, chunk: np.ndarray, stamp: float, dt: float,
                  anchor_pos: np.ndarray, anchor_quat: np.ndarray,
                  cubic: bool = False) -> "ChunkPath":
        """Integrate a validated chunk (T, 7n) from an anchor (n, 3) / (n, 4) at ``stamp``
        (``cubic``: C1 translation between steps, see the module docstring)."""
        T = chunk.shape[0]
        n = anchor_pos.shape[0]
        per_arm = chunk.reshape(T, n, 7)
        positions, quats, step_q = integrate_chunk_fast(anchor_pos, anchor_quat, per_arm[:, :, 0:3],
                                                   per_arm[:, :, 3:6])
        tangents = None
        if cubic:
            tangents = np.empty_like(positions)
            tangents[1:-1] = 0.5 * (positions[2:] - positions[:-2])
            tangents[0] = positions[1] - positions[0]
            tangents[-1] = positions[-1] - positions[-2]
        return cls(seq, float(stamp), float(dt), positions, quats, quat_to_rotvec(step_q),
                   np.clip(per_arm[:, :, 6], 0.0, 1.0), tangents=tangents)

    @property
    def T(self) -> int:
        return self.grippers.shape[0]

    @property
    def end_time(self) -> float:
        """Time of the last step (s)."""
        return self.stamp + self.T * self.dt

    def steps_before(self, t: float) -> int:
        """Number of steps scheduled strictly before time ``t`` (elapsed steps)."""
        u = (t - self.stamp) / self.dt
        return int(min(max(math.ceil(u - 1e-6) - 1, 0), self.T))

    def sample(self, t: float) -> PoseSample:
        """Pose of every arm at time ``t`` (s)."""
        u = (t - self.stamp) / self.dt
        j = int(min(max(math.floor(u), 0), self.T - 1))
        f = min(max(u - j, 0.0), 1.0)
        if self.tangents is not None and 0.0 < f < 1.0:
            f2, f3 = f * f, f * f * f
            pos = ((2 * f3 - 3 * f2 + 1) * self.positions[j] + (f3 - 2 * f2 + f) * self.tangents[j]
                   + (-2 * f3 + 3 * f2) * self.positions[j + 1] + (f3 - f2) * self.tangents[j + 1])
        else:
            pos = self.positions[j] + f * (self.positions[j + 1] - self.positions[j])
        quat = quat_mul(quat_from_rotvec(f * self.step_rotvecs[j]), self.quats[j]) if f > 0 \
            else self.quats[j].copy()
        g = int(min(max(math.ceil(u - 1e-6) - 1, 0), self.T - 1))
        return PoseSample(pos, quat, self.grippers[g].copy())

    def velocity(self, t: float) -> np.ndarray:
        """Chart velocity (n, 6) at time ``t``: linear m/s then angular rad/s (base frame).

        At a step time the outgoing step's velocity is returned; outside the chunk, zero.
        """
        u = (t - self.stamp) / self.dt
        if u < -1e-9 or u >= self.T - 1e-9:
            return np.zeros((self.positions.shape[1], 6))
        j = int(min(max(math.floor(u + 1e-9), 0), self.T - 1))
        lin = (self.positions[j + 1] - self.positions[j]) / self.dt
        return np.concatenate([lin, self.step_rotvecs[j] / self.dt], axis=-1)


@dataclass
class HoldPath:
    """A constant pose (used when holding and as the old side of a seam from rest)."""

    pose: PoseSample
    seq: int = 0

    def sample(self, t: float) -> PoseSample:
        return PoseSample(self.pose.position.copy(), self.pose.quat.copy(),
                          self.pose.gripper.copy())

    def velocity(self, t: float) -> np.ndarray:
        return np.zeros((self.pose.position.shape[0], 6))


class FunctionPath:
    """Adapter giving a pose function ``f(t) -> PoseSample`` the path interface
    (``velocity`` by a forward difference over ``eps`` seconds)."""

    def __init__(self, f: Callable[[float], PoseSample], eps: float = 1e-4) -> None:
        self._f = f
        self._eps = eps

    def sample(self, t: float) -> PoseSample:
        return self._f(t)

    def velocity(self, t: float) -> np.ndarray:
        a, b = self._f(t), self._f(t + self._eps)
        lin = (b.position - a.position) / self._eps
        ang = rel_rotvec(b.quat, a.quat) / self._eps
        return np.concatenate([lin, ang], axis=-1)


class LandingPath:
    """The constant-acceleration extension of a path through its state at ``t_land`` (s):
    ``p(t) = p_L + v_L d + a_L d^2 / 2`` with ``d = t - t_land``, ``q(t) = exp(d w_L) q_L``,
    gripper the path's at ``t_land``; ``v_L``, ``a_L``, ``w_L`` from forward differences over
    ``h`` (the motion the path continues with after ``t_land``; second order in ``h``).

    A seam planned onto this reference (instead of the chunk itself) arrives at the chunk's
    landing pose, velocity and acceleration without copying the chunk's own step-to-step
    wiggles inside the seam window (they are the noise floor of the windowed seam metric)."""

    def __init__(self, path: "ChunkPath | HoldPath | FunctionPath", t_land: float,
                 h: float) -> None:
        self.t_land = float(t_land)
        s0, s1, s2 = (path.sample(t_land + k * h) for k in (0, 1, 2))
        self._pose = s0
        self._a = (s2.position - 2 * s1.position + s0.position) / (h * h)
        self._v = (s1.position - s0.position) / h - 0.5 * h * self._a
        self._w = rel_rotvec(s1.quat, s0.quat) / h

    def sample(self, t: float) -> PoseSample:
        d = t - self.t_land
        q = quat_mul(quat_from_rotvec(d * self._w), self._pose.quat) if d != 0.0 \
            else self._pose.quat.copy()
        return PoseSample(self._pose.position + d * self._v + (0.5 * d * d) * self._a, q,
                          self._pose.gripper.copy())

    def velocity(self, t: float) -> np.ndarray:
        return np.concatenate([self._v + (t - self.t_land) * self._a, self._w], axis=-1)
