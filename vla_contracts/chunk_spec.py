"""Layout of an action chunk: T steps x D channels, per-arm channel names, control period.

Conventions (shared by models, executor, drivers and analysis; docs/design.md):
- Smooth channels per arm are EE deltas in the base frame ``header.frame_id``:
  ``dx, dy, dz`` in metres per step and ``droll, dpitch, dyaw`` in radians per step, composed
  as the left-multiplied rotation ``R_{i+1} = Rotation.from_euler("xyz", [droll, dpitch, dyaw])
  * R_i`` (never by adding Euler angles).
- The non-smooth channel ``gripper`` is an absolute target in [0, 1]: 0 = open, 1 = closed.
- A bimanual chunk is the left arm's 7 channels then the right arm's.
- ``joint_names`` of an ``/action_chunk`` message are ``<arm>_<channel>``.
"""
from __future__ import annotations

from dataclasses import dataclass

from vla_contracts.param_schema import check_params, param

SMOOTH_CHANNELS: tuple[str, ...] = ("dx", "dy", "dz", "droll", "dpitch", "dyaw")
GRIPPER_CHANNEL = "gripper"
DEFAULT_CHANNELS: tuple[str, ...] = SMOOTH_CHANNELS + (GRIPPER_CHANNEL,)
STATE_PER_ARM = 8
"""Observation state width per arm: EE position xyz (3, m), quaternion xyzw (4), gripper (1)."""
STATE_GRIPPER_OFFSET = 7
"""Index of the gripper inside one arm's ``STATE_PER_ARM`` state values."""


@dataclass(frozen=True)
class ChunkSpec:
    """Chunk geometry and timing.

    Attributes:
        T: predicted steps per chunk.
        W: steps executed per chunk before the next one takes over (receding horizon).
        K: Hermite segments per chunk.
        rate_hz: chunk step rate (one step every ``1 / rate_hz`` seconds).
        arms: arm prefixes, ``("arm",)`` or ``("left", "right")``.
        channels: per-arm channel names, smooth ones first, then ``gripper``.
        frame_id: frame the EE deltas are expressed in.
    """

    T: int = param(50, ge=2)
    W: int = param(20, ge=1, allowed="in [1, chunk.T]")
    K: int = param(2, ge=1, allowed="in [1, chunk.T - 1]")
    rate_hz: float = param(30.0, gt=0)
    arms: tuple[str, ...] = param(("arm",), min_items=1, unique=True)
    channels: tuple[str, ...] = DEFAULT_CHANNELS
    frame_id: str = "base"

    def __post_init__(self) -> None:
        check_params(self, "chunk")
        if not self.W <= self.T:
            raise ValueError(f"chunk.W must be in [1, T={self.T}], got {self.W}")
        if not self.K <= self.T - 1:
            raise ValueError(f"chunk.K must be in [1, T-1={self.T - 1}], got {self.K}")
        if tuple(self.channels) != DEFAULT_CHANNELS:
            raise ValueError(
                f"chunk.channels must be {list(DEFAULT_CHANNELS)} (6 EE deltas then gripper), "
                f"got {list(self.channels)}"
            )

    @property
    def dt(self) -> float:
        """Control period of one chunk step, seconds."""
        return 1.0 / self.rate_hz

    @property
    def channels_per_arm(self) -> int:
        return len(self.channels)

    @property
    def D(self) -> int:
        """Total channels (7 per arm)."""
        return len(self.arms) * len(self.channels)

    @property
    def D_c(self) -> int:
        """Smooth channels (6 per arm)."""
        return len(self.arms) * len(SMOOTH_CHANNELS)

    @property
    def state_dim(self) -> int:
        """Observation state width: ``STATE_PER_ARM`` (8) per arm."""
        return STATE_PER_ARM * len(self.arms)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the D channels as published in ``/action_chunk`` (``<arm>_<channel>``)."""
        return tuple(f"{arm}_{ch}" for arm in self.arms for ch in self.channels)

    @property
    def smooth_index(self) -> tuple[int, ...]:
        """Column indices of the smooth channels in a T x D chunk."""
        n = len(self.channels)
        return tuple(a * n + c for a in range(len(self.arms)) for c in range(len(SMOOTH_CHANNELS)))

    @property
    def gripper_index(self) -> tuple[int, ...]:
        """Column index of each arm's gripper channel in a T x D chunk."""
        n = len(self.channels)
        return tuple(a * n + len(SMOOTH_CHANNELS) for a in range(len(self.arms)))

    def arm_slice(self, arm: str) -> slice:
        """Columns of one arm's 7 channels."""
        if arm not in self.arms:
            raise ValueError(f"unknown arm {arm!r}; configured arms: {list(self.arms)}")
        n = len(self.channels)
        a = self.arms.index(arm)
        return slice(a * n, (a + 1) * n)
