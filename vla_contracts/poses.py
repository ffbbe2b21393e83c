"""Pose and per-tick target types every package exchanges (numpy only).

Units: metres and radians in the arm's base frame; quaternions are ``x, y, z, w`` (scipy's
order); gripper 0 = open, 1 = closed (docs/design.md, "Conventions").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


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
