"""Pose and per-tick target types every package exchanges (numpy only).

Units: metres and radians in the arm's base frame; quaternions are ``x, y, z, w`` (scipy's
order); gripper 0 = open, 1 = closed (docs/design.md, "Conventions").
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from vla_contracts.chunk_spec import STATE_GRIPPER_OFFSET, STATE_PER_ARM


@dataclass(frozen=True)
class Pose:
    """EE pose in the arm's base frame: ``position`` (3,) m, ``quat_xyzw`` (4,) unit."""

    position: np.ndarray
    quat_xyzw: np.ndarray


@dataclass(frozen=True)
class EETarget:
    """Absolute EE target for one control tick."""

    pose: Pose
    gripper: float


def observation_state(poses: Sequence[Pose], grippers: Sequence[float]) -> np.ndarray:
    """The policy's observation ``state`` vector: per arm (in the chunk's arm order) EE
    position xyz (m), quaternion xyzw, gripper (0 open .. 1 closed), as float32
    (``STATE_PER_ARM`` = 8 values per arm; vla_contracts/chunk_spec.py)."""
    if len(poses) != len(grippers):
        raise ValueError(f"need one gripper value per pose; got {len(poses)} poses and "
                         f"{len(grippers)} grippers")
    state = np.zeros(STATE_PER_ARM * len(poses), dtype=np.float32)
    for i, (pose, grip) in enumerate(zip(poses, grippers)):
        state[i * STATE_PER_ARM:i * STATE_PER_ARM + 3] = pose.position
        state[i * STATE_PER_ARM + 3:i * STATE_PER_ARM + 7] = pose.quat_xyzw
        state[i * STATE_PER_ARM + STATE_GRIPPER_OFFSET] = grip
    return state
