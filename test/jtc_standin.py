"""A model of ros2_controllers' joint_trajectory_controller (JTC) sampling, for the tests'
stand-in controller (ros2_control itself is not installed here).

What it reproduces (joint_trajectory_controller/src/trajectory.cpp): a new trajectory
replaces the running one; the controller's own state at that instant (positions,
velocities, accelerations) is the segment start, the points follow at their
``time_from_start`` after it; each segment is interpolated by the fields both ends carry:
positions only -> linear, + velocities -> cubic, + accelerations -> quintic; a header
stamp places the points after it, a zero stamp after the receipt. After the last
point it holds that point at rest. The state has velocities and accelerations always, so
the fields of the points decide.

Units: rad, rad/s, rad/s^2, seconds.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Knot:
    t: float  # absolute time (s)
    q: np.ndarray
    v: np.ndarray | None
    a: np.ndarray | None


def _segment(k0: Knot, k1: Knot, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """JTC's interpolate_between_points: (q, v, a) at ``t`` in [k0.t, k1.t]."""
    T = max(k1.t - k0.t, 1e-9)
    s = min(max(t - k0.t, 0.0), T)
    q0, q1 = k0.q, k1.q
    if k0.v is None or k1.v is None:  # linear
        v = (q1 - q0) / T
        return q0 + v * s, v, np.zeros_like(q0)
    v0, v1 = k0.v, k1.v
    if k0.a is None or k1.a is None:  # cubic
        c2 = (-3 * (q0 - q1) - (2 * v0 + v1) * T) / T ** 2
        c3 = (2 * (q0 - q1) + (v0 + v1) * T) / T ** 3
        return (q0 + v0 * s + c2 * s ** 2 + c3 * s ** 3, v0 + 2 * c2 * s + 3 * c3 * s ** 2,
                2 * c2 + 6 * c3 * s)
    a0, a1 = k0.a, k1.a  # quintic
    c3 = (20 * (q1 - q0) - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T ** 2) / (2 * T ** 3)
    c4 = (30 * (q0 - q1) + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T ** 2) / (2 * T ** 4)
    c5 = (12 * (q1 - q0) - (6 * v1 + 6 * v0) * T - (a0 - a1) * T ** 2) / (2 * T ** 5)
    q = q0 + v0 * s + 0.5 * a0 * s ** 2 + c3 * s ** 3 + c4 * s ** 4 + c5 * s ** 5
    v = v0 + a0 * s + 3 * c3 * s ** 2 + 4 * c4 * s ** 3 + 5 * c5 * s ** 4
    a = a0 + 6 * c3 * s + 12 * c4 * s ** 2 + 20 * c5 * s ** 3
    return q, v, a


class JtcModel:
    """One JTC's trajectory and its state, sampled at any time (s, one clock)."""

    def __init__(self, q0: np.ndarray) -> None:
        q0 = np.asarray(q0, dtype=float)
        self._knots = [Knot(-np.inf, q0, np.zeros_like(q0), np.zeros_like(q0))]

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ks = self._knots
        if len(ks) == 1 or t >= ks[-1].t:
            z = np.zeros_like(ks[-1].q)
            return ks[-1].q.copy(), z, z.copy()
        for k0, k1 in zip(ks, ks[1:]):
            if t < k1.t:
                return _segment(k0, k1, t)
        raise AssertionError("unreachable")

    def replace(self, t: float, points: list[tuple[float, np.ndarray, np.ndarray | None,
                                                   np.ndarray | None]],
                start: float | None = None) -> None:
        """New trajectory received at ``t``: ``points`` are (time_from_start s, q, v or None,
        a or None) after ``start`` (the header stamp on this clock; None: a zero stamp,
        start on receipt). Points already past at ``t`` are dropped (JTC would interpolate
        between past and future points; the bridge never sends such)."""
        q, v, a = self.sample(t)
        t_start = t if start is None else start
        self._knots = [Knot(t, q, v, a)] + [
            Knot(t_start + tf, np.asarray(pq, dtype=float),
                 None if pv is None else np.asarray(pv, dtype=float),
                 None if pa is None else np.asarray(pa, dtype=float))
            for tf, pq, pv, pa in points if t_start + tf > t]


def velocity_steps(v: np.ndarray) -> np.ndarray:
    """Largest joint velocity change between consecutive samples (rad/s), per sample."""
    return np.max(np.abs(np.diff(np.asarray(v), axis=0)), axis=1)
