"""Human-teleoperation-like variability for the scripted expert (seeded, switchable).

Perfectly smooth minimum-jerk demonstrations hide what a smoothness prior is for, so the
expert can move more like a person holding a teleoperation device:

- **speed changes**: every straight segment gets its own speed factor, uniform in
  ``speed_range`` (x the expert's nominal speed);
- **corrective sub-movements**: with probability ``correction_p`` a segment first aims at a
  point ``correction_m`` (uniform range, m) off its end, then makes a short second min-jerk
  movement to the real end point (grasp and release points are still reached exactly);
- **hesitations**: with probability ``hesitation_p`` a segment starts after a pause of
  ``hesitation_s`` (uniform range, s);
- **tremor**: a sinusoid per axis of amplitude ``tremor_m`` (m, peak) at one frequency per
  phase, uniform in ``tremor_hz`` (Hz), random phase per axis, faded in and out over
  ``tremor_fade_s`` at the ends of a phase's plan so phases join without a step.

All draws come from one ``numpy.random.Generator`` seeded per episode (:class:`HumanMotion`),
so the same seed and scene give the same demonstration. ``HumanLike()`` with the defaults is
"on"; the expert uses none of this when given ``human=None``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["HumanLike", "HumanMotion"]


def _check_range(name: str, r: tuple[float, float], low: float) -> None:
    if len(r) != 2 or not low <= r[0] <= r[1]:
        raise ValueError(f"HumanLike.{name} must be (lo, hi) with {low} <= lo <= hi, got {r}")


@dataclass(frozen=True)
class HumanLike:
    """Variability settings (units in the names: m, s, Hz; probabilities per segment)."""

    speed_range: tuple[float, float] = (0.7, 1.3)
    correction_p: float = 0.3
    correction_m: tuple[float, float] = (0.004, 0.012)
    hesitation_p: float = 0.2
    hesitation_s: tuple[float, float] = (0.1, 0.4)
    tremor_m: float = 0.0015
    tremor_hz: tuple[float, float] = (4.0, 8.0)
    tremor_fade_s: float = 0.3

    def __post_init__(self) -> None:
        _check_range("speed_range", self.speed_range, 0.05)
        _check_range("correction_m", self.correction_m, 0.0)
        _check_range("hesitation_s", self.hesitation_s, 0.0)
        _check_range("tremor_hz", self.tremor_hz, 0.0)
        for name in ("correction_p", "hesitation_p"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"HumanLike.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.tremor_m < 0 or self.tremor_fade_s < 0:
            raise ValueError(f"HumanLike.tremor_m and tremor_fade_s must be >= 0, got "
                             f"{self.tremor_m}, {self.tremor_fade_s}")


class HumanMotion:
    """The seeded draws of one episode for :class:`~hermite_vla_ros.demos.expert.ScriptedExpert`.

    Args:
        settings: what to vary.
        seed: seed of this episode's generator.
    """

    def __init__(self, settings: HumanLike, seed: int) -> None:
        self.s = settings
        self.rng = np.random.default_rng(seed)

    def speed_factor(self) -> float:
        """Factor on the nominal speed of the next segment."""
        return float(self.rng.uniform(*self.s.speed_range))

    def hesitation_steps(self, dt: float) -> int:
        """Control steps to pause before the next segment (0 = none)."""
        if self.rng.random() >= self.s.hesitation_p:
            return 0
        return int(round(self.rng.uniform(*self.s.hesitation_s) / dt))

    def correction_point(self, start: np.ndarray, end: np.ndarray) -> np.ndarray | None:
        """An intermediate aim point off ``end`` (m), or None for a direct movement."""
        if self.rng.random() >= self.s.correction_p or np.linalg.norm(end - start) < 1e-3:
            return None
        d = self.rng.normal(size=3)
        d /= max(np.linalg.norm(d), 1e-9)
        return end + d * self.rng.uniform(*self.s.correction_m)

    def tremor(self, n: int, dt: float) -> np.ndarray:
        """(n, 3) position offsets (m) of one phase's plan: per-axis sinusoids at one
        frequency, random phases, faded in/out over ``tremor_fade_s`` at both ends."""
        if self.s.tremor_m == 0 or n < 2:
            return np.zeros((n, 3))
        f = self.rng.uniform(*self.s.tremor_hz)
        phase = self.rng.uniform(0, 2 * np.pi, size=3)
        t = np.arange(n) * dt
        wave = np.sin(2 * np.pi * f * t[:, None] + phase[None])
        fade_n = max(1, int(round(self.s.tremor_fade_s / dt)))
        ramp = np.clip(np.minimum(np.arange(n), np.arange(n)[::-1]) / fade_n, 0.0, 1.0)
        env = 0.5 - 0.5 * np.cos(np.pi * ramp)  # smooth 0 -> 1 -> 0
        return self.s.tremor_m * wave * env[:, None]
