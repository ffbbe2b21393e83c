"""Device state -> EE-delta chunks in the ChunkSpec conventions (docs/design.md). Pure numpy.

Per chunk step (``dt = 1 / chunk.rate_hz`` s) the driven arm gets ``dx dy dz`` =
``v * dt`` (m/step) and ``droll dpitch dyaw`` = ``w * dt`` (rad/step), where ``v`` is the
deadbanded translation deflection times ``max_speed_m_s`` (its norm capped there, so a
diagonal is not faster) and ``w`` the deadbanded rotation deflection times
``max_rot_speed_rad_s``; the gripper channel is the absolute target (0 open, 1 closed) that
each press of ``gripper`` toggles. Steps after ``motion_horizon_s`` hold (zero deltas). With
the deadman released every delta is zero. Other arms hold with their measured gripper.
The executor then applies its limits, workspace box and watchdog as for any policy chunk.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from hermite_vla_ros.teleop.config import EVENT_ROLES, DeviceState, TeleopConfig
from vla_contracts.chunk_spec import ChunkSpec


def deadband(axes: np.ndarray, band: float) -> np.ndarray:
    """Zero below ``band``, rescaled above it so the output rises continuously from 0 to 1 at
    full deflection; input clipped to [-1, 1]."""
    a = np.clip(np.asarray(axes, dtype=np.float64), -1.0, 1.0)
    mag = np.maximum(np.abs(a) - band, 0.0) / (1.0 - band)
    return np.sign(a) * mag


class TeleopMapper:
    """Turns device states into events and chunks for one driven arm."""

    def __init__(self, cfg: TeleopConfig, spec: ChunkSpec) -> None:
        self.cfg = cfg
        self.spec = spec
        self.arm = cfg.arm or spec.arms[0]
        self._held: frozenset[str] = frozenset()
        self._axes = np.zeros(6)
        self.gripper: float | None = None  # toggled target; None = take the measured one
        self.horizon_steps = max(1, min(spec.T, int(round(cfg.motion_horizon_s / spec.dt))))

    def update(self, state: DeviceState) -> list[str]:
        """Take one reading; returns the events pressed in it (rising edges of
        :data:`EVENT_ROLES`, in that order). A ``gripper`` press toggles the target."""
        pressed = state.buttons - self._held
        self._held = state.buttons
        self._axes = np.asarray(state.axes, dtype=np.float64)
        if "gripper" in pressed:
            current = 0.0 if self.gripper is None else self.gripper
            self.gripper = 0.0 if current >= 0.5 else 1.0
        return [r for r in EVENT_ROLES if r in pressed]

    def sync_gripper(self, measured: float | None) -> None:
        """Forget the toggled target: the next chunk holds ``measured`` (an episode start)."""
        self.gripper = None if measured is None else (1.0 if measured >= 0.5 else 0.0)

    def velocity(self) -> np.ndarray:
        """Commanded ``[vx vy vz] m/s`` and ``[wx wy wz] rad/s`` (6 values); zero without the
        deadman."""
        if "deadman" not in self._held:
            return np.zeros(6)
        a = deadband(self._axes, self.cfg.deadband)
        v = a[:3] * self.cfg.max_speed_m_s
        norm = float(np.linalg.norm(v))
        if norm > self.cfg.max_speed_m_s:
            v *= self.cfg.max_speed_m_s / norm
        return np.concatenate([v, a[3:] * self.cfg.max_rot_speed_rad_s])

    def chunk(self, grippers: Mapping[str, float]) -> np.ndarray:
        """The next ``T x D`` chunk; ``grippers`` = measured gripper per arm (0 where unknown).
        The driven arm's gripper is the toggled target (its measured value before a toggle)."""
        spec = self.spec
        out = np.zeros((spec.T, spec.D))
        for arm in spec.arms:
            s = spec.arm_slice(arm)
            g = float(grippers.get(arm, 0.0))
            if arm == self.arm:
                if self.gripper is None:
                    self.sync_gripper(grippers.get(arm))
                g = self.gripper if self.gripper is not None else g
                out[: self.horizon_steps, s.start: s.start + 6] = self.velocity() * spec.dt
            out[:, s.start + 6] = g
        return out
