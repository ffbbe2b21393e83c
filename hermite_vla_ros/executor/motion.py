"""The executor's commanded motion: :class:`MotionState` (the last command with its
divided-difference velocity and acceleration) and the :class:`Path` interface every
reference follows (numpy only; positions m, quaternions xyzw, times s, ``n`` = arms)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hermite_vla_ros.executor.path import PoseSample


def floats(x: object) -> list[float]:
    """``x`` (any shape) as a flat list of Python floats."""
    return np.asarray(x, dtype=np.float64).reshape(-1).tolist()


class Path(Protocol):
    def sample(self, t: float) -> PoseSample: ...
    def velocity(self, t: float) -> np.ndarray: ...


@dataclass
class MotionState:
    """Commanded motion at time ``t``: position (n, 3), quat (n, 4), the divided-difference
    velocity ``(x_k - x_{k-1}) / p`` and acceleration ``2 (v_k - v_{k-1}) / (p + q)`` (n, 6)
    (linear then angular, base frame) over the last two steps ``steps = (p, q)`` (s; None:
    at rest before, held as long as the next step), gripper (n,), and, when the command came
    from a planned trajectory (``cont_source``), that trajectory's exact continuous velocity
    and acceleration (:meth:`continuous_f`), which a following transition starts from (so that
    the two join with continuous acceleration). ``brake``: the final limiter's braking
    certificates still followed (:mod:`hermite_vla_ros.executor.limiter`)."""

    t: float
    position: np.ndarray
    quat: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    gripper: np.ndarray
    cont_source: object | None = None  # planned trajectory with .state_f(t), evaluated lazily
    floats: tuple | None = field(default=None, repr=False, compare=False)
    """Optional plain-float copy (position rows, quat rows, velocity (6n), acceleration (6n))
    of the arrays above, equal to them (set by the limiter stage, read by the seam planner)."""
    steps: tuple[float | None, float | None] = (None, None)
    brake: dict | None = field(default=None, repr=False, compare=False)
    _cont_f: tuple[list[float], list[float]] | None = field(default=None, repr=False,
                                                            compare=False)

    def continuous_f(self) -> tuple[list[float], list[float]] | None:
        """(velocity, acceleration) of the planned trajectory at ``t`` as flat float lists (6n
        each), evaluated once; None without one."""
        if self.cont_source is None:
            return None
        if self._cont_f is None:
            state_f = getattr(self.cont_source, "state_f", None)
            c = state_f(self.t) if state_f is not None else self.cont_source.state(self.t)
            self._cont_f = (floats(c[0]), floats(c[1]))
        return self._cont_f

    def drop_continuous(self) -> None:
        """Forget the planned trajectory (the command left it)."""
        self.cont_source, self._cont_f = None, None

    def velocity_f(self) -> list[float]:
        """:attr:`velocity` flat (6n) as floats."""
        return self.floats[2] if self.floats is not None else floats(self.velocity)

    def acceleration_f(self) -> list[float]:
        """:attr:`acceleration` flat (6n) as floats."""
        return self.floats[3] if self.floats is not None else floats(self.acceleration)

    def slope_f(self) -> list[float]:
        """The velocity at ``t`` (flat 6n floats) of the quadratic through the last three
        commands, ``v + p a / 2``: the command's velocity to second order (its exact
        continuous one when it came from a planned trajectory is :meth:`continuous_f`)."""
        p = self.steps[0]
        if p is None:
            return list(self.velocity_f())
        hp = 0.5 * p
        return [v + hp * a for v, a in zip(self.velocity_f(), self.acceleration_f())]

    def at_rest(self) -> bool:
        """Velocity and acceleration at round-off level (1e-9, 1e-6)."""
        return bool(np.abs(self.velocity).max() <= 1e-9
                    and np.abs(self.acceleration).max() <= 1e-6)

    def pose(self) -> PoseSample:
        """The commanded poses and grippers as a (copied) :class:`PoseSample`."""
        return PoseSample(self.position.copy(), self.quat.copy(), self.gripper.copy())
