"""Privileged simulator state: the scene objects' poses as one observation vector (numpy).

The ``state`` observation mode (``model.observation: state``) feeds the policy, besides the
proprioception, the poses of the task's objects as the simulator knows them. This is
**privileged simulator state**: a real arm has no such measurement, so a checkpoint trained on
it runs only on the MuJoCo stand-in.

Layout (``objects`` observation key, also the ``objects`` array of an episode): per object in
the model's ``objects`` order, position xyz (m) then quaternion xyzw with ``w >= 0``, in the
base frame of the first arm of ``chunk.arms`` (whose axes are the world axes on the stand-in),
``OBJECT_POSE_DIM`` = 7 values per object, float32.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

OBJECT_POSE_DIM = 7
TASK_OBJECTS: tuple[str, ...] = ("pot", "lid", "block")

__all__ = ["OBJECT_POSE_DIM", "TASK_OBJECTS", "object_state"]


def object_state(poses: Mapping[str, object], names: Sequence[str]) -> np.ndarray:
    """Pack ``poses`` (name -> object with ``position`` (3,) m and ``quat_xyzw`` (4,)) of the
    objects ``names`` into float32 ``(7 * len(names),)``; quaternions get ``w >= 0``.

    Raises:
        ValueError: an object of ``names`` is missing (the available ones are listed) or a
            value is not finite.
    """
    missing = [n for n in names if n not in poses]
    if missing:
        raise ValueError(f"object poses lack {missing}; need {list(names)}, got {sorted(poses)}")
    out = np.zeros(OBJECT_POSE_DIM * len(names), dtype=np.float32)
    for i, name in enumerate(names):
        p = poses[name]
        q = np.asarray(p.quat_xyzw, dtype=np.float64)
        q = -q if q[3] < 0 else q
        out[i * OBJECT_POSE_DIM:i * OBJECT_POSE_DIM + 3] = np.asarray(p.position, float)
        out[i * OBJECT_POSE_DIM + 3:(i + 1) * OBJECT_POSE_DIM] = q
    if not np.all(np.isfinite(out)):
        raise ValueError(f"object poses of {list(names)} are not finite: {out}")
    return out
