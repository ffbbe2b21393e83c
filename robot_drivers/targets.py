"""The one target check every driver backend runs before sending (``Driver.command``).

Backends differ only in their :class:`TargetRules` (which arm sets they accept, how strict the
pose check is, how fault reasons are worded); the fault codes are ``workspace`` (position not
3 finite numbers inside the box, :mod:`robot_drivers.workspace`) and ``bad_target``. Units:
metres, quaternions ``x, y, z, w``, gripper 0 open .. 1 closed. Pure numpy.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from robot_drivers.workspace import WorkspaceBox
from vla_contracts.poses import EETarget

ARM_RULES = ("exact", "known", "own")
POSE_RULES = ("strict", "rotation", "box")
UNIT_TOL = 1e-3  # |1 - |q|| accepted by the strict rule
MIN_NORM = 1e-6  # smallest quaternion norm the rotation rule accepts


@dataclass(frozen=True)
class TargetRules:
    """How one backend's targets are checked.

    Attributes:
        label: backend name prefixing the arm-set errors (``franka: ...``; "" = none).
        arms: accepted target sets: ``exact`` (exactly the driver's arms), ``known`` (any
            subset of them), ``own`` (every driver arm present; other names ignored).
        pose: ``strict`` (finite position (3,), unit quaternion (4,) within ``UNIT_TOL``,
            gripper in [0, 1]; checked before the box), ``rotation`` (after the box: a
            finite quaternion (4,) of norm >= ``MIN_NORM``) or ``box`` (the box only).
        arm_in_reason: fault reasons start with ``arm '<name>': ``.
    """

    label: str = ""
    arms: Literal["exact", "known", "own"] = "exact"
    pose: Literal["strict", "rotation", "box"] = "box"
    arm_in_reason: bool = True

    def __post_init__(self) -> None:
        if self.arms not in ARM_RULES:
            raise ValueError(f"TargetRules.arms = {self.arms!r}: must be one of {list(ARM_RULES)}")
        if self.pose not in POSE_RULES:
            raise ValueError(f"TargetRules.pose = {self.pose!r}: must be one of {list(POSE_RULES)}")


def arms_error(rules: TargetRules, targets: Mapping[str, EETarget],
               arms: tuple[str, ...]) -> str | None:
    """Why ``targets`` does not name an accepted set of ``arms``, or None."""
    prefix = f"{rules.label}: " if rules.label else ""
    if rules.arms == "exact":
        if set(targets) != set(arms):
            return f"{prefix}command names arms {sorted(targets)}; this driver has {list(arms)}"
    elif rules.arms == "own":
        for arm in arms:
            if arm not in targets:
                return f"{prefix}no target for arm {arm!r}; got {sorted(targets)}"
    else:
        unknown = sorted(set(targets) - set(arms))
        if unknown:
            return f"{prefix}targets for unknown arms {unknown}; arms: {list(arms)}"
    return None


def target_fault(rules: TargetRules, arm: str, target: EETarget,
                 box: WorkspaceBox) -> tuple[str, str] | None:
    """(fault code, reason) when ``arm``'s target must not be sent, else None."""
    who = f"arm {arm!r}: " if rules.arm_in_reason else ""
    p = np.asarray(target.pose.position, float)
    q = np.asarray(target.pose.quat_xyzw, float)
    if rules.pose == "strict":
        g = target.gripper
        if (p.shape != (3,) or q.shape != (4,) or not np.all(np.isfinite(p))
                or not np.all(np.isfinite(q)) or abs(np.linalg.norm(q) - 1) > UNIT_TOL
                or not np.isfinite(g) or not 0.0 <= g <= 1.0):
            return "bad_target", (f"{who}target must be a finite position (3,), a unit quaternion "
                                  f"xyzw (4,) and a gripper in [0, 1]; got {p}, {q}, {g}")
    why = box.violation(p)
    if why is not None:
        return "workspace", f"{who}{why}"
    if rules.pose == "rotation" and (q.shape != (4,) or not np.all(np.isfinite(q))
                                     or np.linalg.norm(q) < MIN_NORM):
        what = f"{who}quaternion" if rules.arm_in_reason else "target quaternion"
        return "bad_target", f"{what} {q.tolist()} is not a rotation"
    return None
