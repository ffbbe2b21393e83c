"""Finite-difference limit checks of commands (numpy only).

The executor's commands form a sequence at the control period; their backward differences
``v = (x_k - x_{k-1}) / h``, ``a = (v_k - v_{k-1}) / h``, ``j = (a_k - a_{k-1}) / h`` (rotation
by the rotation vector of ``q_k * q_{k-1}^-1``) are what a robot tracking them sees, so
limits are checked on exactly these.
"""
from __future__ import annotations

import numpy as np

from hermite_vla_ros.executor.blend import MotionState
from hermite_vla_ros.executor.fastrot import rel_rotvec

LIMIT_TOL = 1e-3
"""Relative slack on the checks (sampling round-off of trajectories planned at the limits)."""


def finite_differences(last: MotionState, position: np.ndarray, quat: np.ndarray,
                       h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Velocity, acceleration, jerk (n, 6) of a new command ``h`` seconds after ``last``."""
    v = np.concatenate([(position - last.position) / h, rel_rotvec(quat, last.quat) / h], axis=-1)
    a = (v - last.velocity) / h
    return v, a, (a - last.acceleration) / h


def violations(v: np.ndarray, a: np.ndarray, j: np.ndarray, vmax: np.ndarray, amax: np.ndarray,
               jmax: np.ndarray) -> dict[str, bool]:
    """Which per-axis limits (flat (6n,) each) the differences exceed."""
    return {"velocity": bool((np.abs(v).reshape(-1) > vmax * (1 + LIMIT_TOL)).any()),
            "acceleration": bool((np.abs(a).reshape(-1) > amax * (1 + LIMIT_TOL)).any()),
            "jerk": bool((np.abs(j).reshape(-1) > jmax * (1 + LIMIT_TOL)).any())}
