"""Injected inference delay (``policy.inject_delay_*``): a controlled, seeded latency added at
the policy node so that an evaluation runs at a chosen latency whatever the machine's load.
Pure core: no rclpy.

The delay is counted on the node clock, which is sim time under ``use_sim_time`` (the
lock-step stand-in): a chunk held "60 ms" is released once the simulation has advanced 60 ms,
on a fast machine or a loaded one alike. Two modes:

- ``floor`` (default): the chunk is published no earlier than D after its request reached the
  node. When inference takes less than D (the usual case when D is chosen above the natural
  latency) the request -> chunk latency is D, independent of load; a slower inference is not
  shortened (counted as an overrun).
- ``add``: D is added after inference finishes (latency = natural + D; the natural part still
  depends on load).

Distributions (D in ms, drawn per request when it arrives, from a generator seeded by
``policy.seed`` and the episode number, so a run is reproducible): ``fixed`` (D = ``inject_delay_ms``),
``uniform`` (``inject_delay_ms`` +- ``inject_delay_spread_ms``), ``normal`` (mean
``inject_delay_ms``, standard deviation ``inject_delay_spread_ms``, clipped at 0).

:func:`parse_delay` reads the command-line form of ``hermite-vla eval --delay-ms``: ``60``,
``uniform:40:80`` (low:high ms) or ``normal:60:10`` (mean:std ms).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

__all__ = ["DELAY_DISTS", "DELAY_MODES", "DELAY_FORMS", "DelaySpec", "parse_delay",
           "DelayInjector"]

DELAY_DISTS = ("fixed", "uniform", "normal")
DELAY_MODES = ("floor", "add")
DELAY_FORMS = "'<ms>' (e.g. 60), 'uniform:<low>:<high>' (ms) or 'normal:<mean>:<std>' (ms)"
_NUM = r"(\d+(?:\.\d*)?|\.\d+)"
_FIXED = re.compile(rf"^{_NUM}$")
_DIST = re.compile(rf"^(uniform|normal):{_NUM}:{_NUM}$")


@dataclass(frozen=True)
class DelaySpec:
    """One injected-delay setting in config terms.

    Attributes:
        ms: the fixed delay, the uniform centre or the normal mean (ms, >= 0).
        dist: ``fixed``, ``uniform`` or ``normal``.
        spread_ms: uniform half-width or normal standard deviation (ms, >= 0; 0 for fixed).
    """

    ms: float
    dist: str = "fixed"
    spread_ms: float = 0.0

    def __post_init__(self) -> None:
        if self.dist not in DELAY_DISTS:
            raise ValueError(f"injected delay distribution {self.dist!r}: must be one of "
                             f"{list(DELAY_DISTS)}")
        for name, v in (("delay", self.ms), ("spread", self.spread_ms)):
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"injected {name} must be a finite number of ms >= 0, got {v}")
        if self.dist == "fixed" and self.spread_ms:
            raise ValueError(f"a fixed injected delay has no spread, got spread "
                             f"{self.spread_ms} ms (use dist uniform or normal)")
        if self.dist == "uniform" and self.spread_ms > self.ms:
            raise ValueError(f"uniform injected delay {self.ms - self.spread_ms:g}.."
                             f"{self.ms + self.spread_ms:g} ms reaches below 0 ms")

    @property
    def label(self) -> str:
        """The command-line form: ``60``, ``uniform:40:80``, ``normal:60:10``."""
        if self.dist == "uniform":
            return f"uniform:{self.ms - self.spread_ms:g}:{self.ms + self.spread_ms:g}"
        if self.dist == "normal":
            return f"normal:{self.ms:g}:{self.spread_ms:g}"
        return f"{self.ms:g}"

    @property
    def mean_ms(self) -> float:
        """The nominal delay (ms): the value, the uniform centre, the normal mean."""
        return self.ms

    def params(self) -> dict[str, object]:
        """The ``policy.inject_delay_*`` entries of a platform YAML for this setting."""
        return {"inject_delay_ms": float(self.ms), "inject_delay_dist": self.dist,
                "inject_delay_spread_ms": float(self.spread_ms)}


def parse_delay(text: str) -> DelaySpec:
    """``"60"`` -> fixed 60 ms; ``"uniform:40:80"`` -> uniform on [40, 80] ms;
    ``"normal:60:10"`` -> normal, mean 60 ms, std 10 ms (clipped at 0).

    Raises:
        ValueError: any other form (the message lists the valid ones), or a range below 0 /
            low > high.
    """
    t = str(text).strip()
    m = _FIXED.match(t)
    if m:
        return DelaySpec(float(m.group(1)))
    m = _DIST.match(t)
    if not m:
        raise ValueError(f"--delay-ms item {text!r}: must be {DELAY_FORMS}")
    kind, a, b = m.group(1), float(m.group(2)), float(m.group(3))
    if kind == "uniform":
        if b < a:
            raise ValueError(f"--delay-ms item {text!r}: uniform:<low>:<high> needs low <= high")
        return DelaySpec((a + b) / 2, "uniform", (b - a) / 2)
    return DelaySpec(a, "normal", b)


class DelayInjector:
    """Draws the injected delay of each inference and says when its chunk may be published.

    Args:
        spec: the setting (``DelaySpec.ms == 0`` with ``fixed``: nothing is injected).
        mode: ``floor`` or ``add`` (module docstring).
        seed: generator seed (``policy.seed``); each episode reseeds with (seed, episode).
    """

    def __init__(self, spec: DelaySpec, mode: str = "floor", seed: int = 0) -> None:
        if mode not in DELAY_MODES:
            raise ValueError(f"injected delay mode {mode!r}: must be one of {list(DELAY_MODES)}")
        self.spec, self.mode, self.seed = spec, mode, int(seed)
        self.episode = 0
        self.overruns = 0  # floor mode: inferences that took longer than their delay
        self._rng = np.random.default_rng([self.seed, 0])

    @property
    def active(self) -> bool:
        return self.spec.ms > 0 or self.spec.spread_ms > 0

    def new_episode(self) -> None:
        """Reseed for the next episode (the draws of an episode do not depend on earlier
        episodes' inference counts)."""
        self.episode += 1
        self._rng = np.random.default_rng([self.seed, self.episode])

    def draw_s(self) -> float:
        """One delay (s)."""
        s = self.spec
        if s.dist == "uniform":
            ms = self._rng.uniform(s.ms - s.spread_ms, s.ms + s.spread_ms)
        elif s.dist == "normal":
            ms = max(0.0, self._rng.normal(s.ms, s.spread_ms))
        else:
            ms = s.ms
        return float(ms) * 1e-3

    def release_at(self, delay_s: float, received_s: float, done_s: float) -> float:
        """Node-clock time (s) at which the chunk may be published: ``received + delay``
        (floor; an overrun when ``done`` is already later) or ``done + delay`` (add)."""
        if self.mode == "add":
            return done_s + delay_s
        if done_s > received_s + delay_s:
            self.overruns += 1
        return received_s + delay_s
