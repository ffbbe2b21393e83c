"""Absolute EE paths the executor follows: an integrated chunk, a constant hold pose, or any
pose function (:class:`FunctionPath`).

A chunk conditioned on an observation stamped ``s`` (seconds) has step ``i`` scheduled at
``s + (i + 1) * dt``. Integrated from an anchor pose ``(p_0, q_0)`` at time ``s``:
``p_{i+1} = p_i + d_i`` and ``q_{i+1} = from_euler("xyz", r_i) * q_i`` (vla_contracts/chunk_spec.py, vla_contracts/deltas.py).
Between step times the translation is linear, or (``cubic``) a C1 cubic Hermite curve through
the step positions with Catmull-Rom tangents (no velocity staircase at control rates above the
chunk rate; collinear equal steps stay exactly linear); rotation is geodesic. Before ``s`` it
is the anchor, after the last step the last pose. Shapes use ``n`` = number of arms.

Every path also answers in plain floats (:meth:`ChunkPath.samples_f`, :func:`samples_f`,
:func:`velocity_f`: per instant one row per arm, several instants per call, sin/cos from
the ``*_f`` row functions of :mod:`vla_contracts.rotations`): the seam planner's path samples
make no numpy calls.
The numpy methods (``sample``, ``velocity``) are built on them, with the arithmetic of the
former numpy implementations element for element (bit for bit:
test/test_executor_fastpath.py).
"""
from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from vla_contracts.deltas import integrate_chunk
from vla_contracts.rotations import Row, from_rotvecs_f, qmul_f, quat_to_rotvec, rel_rotvecs_f


@dataclass
class PoseSample:
    """Poses of every arm at one instant: position (n, 3) m, quat (n, 4) xyzw, gripper (n,);
    ``rows``: optionally the same position and quat as plain-float rows (the arrays are not
    changed after construction)."""

    position: np.ndarray
    quat: np.ndarray
    gripper: np.ndarray
    rows: tuple | None = field(default=None, repr=False, compare=False)


FloatSample = tuple[list[Row], list[Row], object]
"""One instant in plain floats: position rows (n x 3, m), xyzw rows (n x 4) and a gripper
token (:meth:`ChunkPath.gripper_at` turns it into the (n,) array)."""


class StepTimes:
    """Step timing of a chunk stamped ``stamp`` (s) with ``T`` steps of ``dt`` (s): step
    ``i`` is scheduled at ``stamp + (i + 1) dt`` (shared by :class:`ChunkPath` and the
    not yet integrated :class:`~hermite_vla_ros.executor.deferred.DeferredChunk`)."""

    stamp: float
    dt: float
    T: int

    @property
    def end_time(self) -> float:
        """Time of the last step (s)."""
        return self.stamp + self.T * self.dt

    def steps_before(self, t: float) -> int:
        """Number of steps scheduled strictly before time ``t`` (elapsed steps)."""
        u = (t - self.stamp) / self.dt
        return int(min(max(math.ceil(u - 1e-6) - 1, 0), self.T))


@dataclass
class ChunkPath(StepTimes):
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

    The arrays are not changed after construction (the float rows are cached from them).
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
    _rows: tuple | None = field(default=None, init=False, repr=False, compare=False)

    @classmethod
    def integrate(cls, seq: int, chunk: np.ndarray, stamp: float, dt: float,
                  anchor_pos: np.ndarray, anchor_quat: np.ndarray,
                  cubic: bool = False) -> "ChunkPath":
        """Integrate a validated chunk (T, 7n) from an anchor (n, 3) / (n, 4) at ``stamp``
        (``cubic``: C1 translation between steps, see the module docstring)."""
        T = chunk.shape[0]
        n = anchor_pos.shape[0]
        per_arm = chunk.reshape(T, n, 7)
        positions, quats, step_q = integrate_chunk(anchor_pos, anchor_quat, per_arm[:, :, 0:3],
                                                   per_arm[:, :, 3:6])
        tangents = None
        if cubic:
            tangents = np.empty_like(positions)
            tangents[1:-1] = 0.5 * (positions[2:] - positions[:-2])
            tangents[0] = positions[1] - positions[0]
            tangents[-1] = positions[-1] - positions[-2]
        path = cls(seq, float(stamp), float(dt), positions, quats, quat_to_rotvec(step_q),
                   np.clip(per_arm[:, :, 6], 0.0, 1.0), tangents=tangents)
        return path

    @property
    def T(self) -> int:
        return self.grippers.shape[0]

    def _step(self, j: int) -> tuple:
        """Step ``j``'s rows in plain floats (position rows, tangent rows or None, quat rows,
        step rotation-vector rows), cached per step, cut from one flat float list of the whole
        chunk (:meth:`_flat`: no numpy call on the tick that samples)."""
        rows = self._rows
        if rows is None:
            rows = self._flat()
        hit = rows[0].get(j)
        if hit is None:
            flat, n = rows[2], self.positions.shape[1]
            arms = [flat[(j * n + a) * 13:(j * n + a + 1) * 13] for a in range(n)]
            hit = rows[0][j] = ([r[0:3] for r in arms],
                                None if self.tangents is None else [r[3:6] for r in arms],
                                [tuple(r[6:10]) for r in arms], [r[10:13] for r in arms])
        return hit

    def prepare(self) -> None:
        """Build the float rows now unless built: the executor does it on a
        plain tick while the chunk waits, so that neither its submission nor the seam tick
        that first samples it pays for it."""
        if self._rows is None:
            self._flat()

    def _flat(self) -> tuple:
        """(per-step rows cache, instant memo, float64?, flat list of the (T + 1, n, 13)
        positions | tangents | quats | step rotvecs), built once."""
        n, T = self.positions.shape[1], self.T
        allf = np.empty((T + 1, n, 13))
        allf[:, :, 0:3] = self.positions
        allf[:, :, 3:6] = 0.0 if self.tangents is None else self.tangents
        allf[:, :, 6:10] = self.quats
        allf[:T, :, 10:13] = self.step_rotvecs
        allf[T, :, 10:13] = 0.0
        self._rows = ({}, {}, allf.reshape(-1).tolist())
        return self._rows

    def samples_f(self, times: list[float]) -> list[FloatSample]:
        """:meth:`sample` at each of ``times`` (s) in plain floats (one sin/cos call for all;
        the last few instants are remembered: the path does not change)."""
        rows = self._rows if self._rows is not None else self._flat()
        memo = rows[1]
        stamp, dt, T = self.stamp, self.dt, self.T
        out, rots, slots = [], [], []
        for t in times:
            hit = memo.get(t)
            if hit is not None:
                out.append(hit)
                continue
            u = (t - stamp) / dt
            j = int(min(max(math.floor(u), 0), T - 1))
            f = min(max(u - j, 0.0), 1.0)
            Pj, Tj, Qj, Rj = self._step(j)
            Pk, Tk = self._step(j + 1)[:2]
            if Tj is not None and 0.0 < f < 1.0:
                f2, f3 = f * f, f * f * f
                c0, c1, c2, c3 = 2 * f3 - 3 * f2 + 1, f3 - 2 * f2 + f, -2 * f3 + 3 * f2, f3 - f2
                pos = [[c0 * a + c1 * b + c2 * c + c3 * d for a, b, c, d in zip(pa, ta, pb, tb)]
                       for pa, ta, pb, tb in zip(Pj, Tj, Pk, Tk)]
            else:
                pos = [[a + f * (b - a) for a, b in zip(pa, pb)] for pa, pb in zip(Pj, Pk)]
            g = int(min(max(math.ceil(u - 1e-6) - 1, 0), T - 1))
            if f > 0:
                slots.append((len(out), len(rots), Qj, t))
                rots.extend([f * x, f * y, f * z] for x, y, z in Rj)
                out.append((pos, None, g))
            else:
                out.append(memo.setdefault(t, (pos, Qj, g)))
        if slots:
            qs = from_rotvecs_f(rots)
            for i, k, Qj, t in slots:
                pos, _, g = out[i]
                out[i] = memo[t] = (pos, [qmul_f(qs[k + a], q) for a, q in enumerate(Qj)], g)
        if len(memo) > 16:
            memo.clear()
        return out

    def gripper_at(self, token: object) -> np.ndarray:
        """The gripper array (n,) of a :data:`FloatSample` from :meth:`samples_f`."""
        return self.grippers[token].copy()

    def sample(self, t: float) -> PoseSample:
        """Pose of every arm at time ``t`` (s)."""
        pos, quat, g = self.samples_f([t])[0]
        return PoseSample(np.array(pos), np.array(quat), self.gripper_at(g), rows=(pos, quat))

    def velocity_f(self, t: float) -> list[float]:
        """:meth:`velocity` flat (6n,) in plain floats."""
        u = (t - self.stamp) / self.dt
        n = self.positions.shape[1]
        if u < -1e-9 or u >= self.T - 1e-9:
            return [0.0] * (6 * n)
        j = int(min(max(math.floor(u + 1e-9), 0), self.T - 1))
        Pj, _, _, Rj = self._step(j)
        dt, out = self.dt, []
        for pa, pb, r in zip(Pj, self._step(j + 1)[0], Rj):
            out += [(b - a) / dt for a, b in zip(pa, pb)]
            out += [x / dt for x in r]
        return out

    def velocity(self, t: float) -> np.ndarray:
        """Chart velocity (n, 6) at time ``t``: linear m/s then angular rad/s (base frame).

        At a step time the outgoing step's velocity is returned; outside the chunk, zero.
        """
        return np.array(self.velocity_f(t)).reshape(-1, 6)

def _to_float(s: PoseSample) -> FloatSample:
    if s.rows is not None:
        return s.rows[0], s.rows[1], s.gripper
    return (np.asarray(s.position, dtype=np.float64).tolist(),
            [tuple(q) for q in np.asarray(s.quat, dtype=np.float64).tolist()], s.gripper)


def samples_f(path: object, times: list[float]) -> list[FloatSample]:
    """``path.sample`` at ``times`` (s) in plain floats, for any path (a gripper token that
    :func:`gripper_of` resolves)."""
    fast = getattr(path, "samples_f", None)
    if fast is not None:
        return fast(times)
    return [_to_float(path.sample(t)) for t in times]


def gripper_of(path: object, token: object) -> np.ndarray:
    """The gripper array (n,) of a :data:`FloatSample` of ``path``."""
    at = getattr(path, "gripper_at", None)
    return at(token) if at is not None else token


def velocity_f(path: object, t: float) -> list[float]:
    """``path.velocity(t)`` flat (6n,) in plain floats, for any path."""
    fast = getattr(path, "velocity_f", None)
    if fast is not None:
        return fast(t)
    return np.asarray(path.velocity(t), dtype=np.float64).reshape(-1).tolist()


@dataclass
class HoldPath:
    """A constant pose (used when holding and as the old side of a seam from rest)."""

    pose: PoseSample
    seq: int = 0

    def sample(self, t: float) -> PoseSample:
        return PoseSample(self.pose.position.copy(), self.pose.quat.copy(),
                          self.pose.gripper.copy())

    def samples_f(self, times: list[float]) -> list[FloatSample]:
        one = _to_float(self.pose)
        return [(one[0], one[1], self.pose.gripper.copy()) for _ in times]

    def velocity(self, t: float) -> np.ndarray:
        return np.zeros((self.pose.position.shape[0], 6))


class FunctionPath:
    """Adapter giving a pose function ``f(t) -> PoseSample`` the path interface
    (``velocity`` by a forward difference over ``eps`` seconds).

    ``rows``: optionally the same function in plain floats, ``rows(times)`` -> the samples
    with gripper tokens ``(path, token)`` (resolved by ``path.gripper_at``), or None where it
    does not apply at the moment (then ``f`` is used); it must give exactly what ``f``
    gives."""

    def __init__(self, f: Callable[[float], PoseSample], eps: float = 1e-4,
                 rows: Callable[[list[float]], list[FloatSample] | None] | None = None) -> None:
        self._f = f
        self._eps = eps
        self._rows = rows

    def sample(self, t: float) -> PoseSample:
        return self._f(t)

    def samples_f(self, times: list[float]) -> list[FloatSample]:
        """:meth:`sample` at ``times`` (s) in plain floats."""
        got = self._rows(times) if self._rows is not None else None
        return got if got is not None else [_to_float(self._f(t)) for t in times]

    def gripper_at(self, token: object) -> np.ndarray:
        """The gripper array (n,) of a :data:`FloatSample` from :meth:`samples_f`."""
        if isinstance(token, tuple):
            return token[0].gripper_at(token[1])
        return token

    def velocity_f(self, t: float) -> list[float]:
        """:meth:`velocity` flat (6n,) in plain floats."""
        (pa, qa, _), (pb, qb, _) = self.samples_f([t, t + self._eps])
        eps, out = self._eps, []
        for ra, rb, w in zip(pa, pb, rel_rotvecs_f(list(zip(qb, qa)))):
            out += [(b - a) / eps for a, b in zip(ra, rb)]
            out += [x / eps for x in w]
        return out

    def velocity(self, t: float) -> np.ndarray:
        return np.array(self.velocity_f(t)).reshape(-1, 6)

