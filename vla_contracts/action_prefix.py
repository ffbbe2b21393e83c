"""The committed action prefix of real-time chunking (RTC), as passed to ``Policy.infer`` and
carried on the wire as the optional observation key :data:`PREFIX_KEY`. Pure numpy.

Real-time chunking (Black et al. 2025, "Real-Time Execution of Action Chunking Flow
Policies"): while the next chunk is computed the executor keeps running the previous one, so
the new chunk's first steps are already decided. The policy node sends the previous chunk's
steps that overlap the new chunk, re-indexed onto the new chunk's time grid (row ``i`` is
the step the new chunk would run at ``obs_stamp + (i + 1) dt``), in the chunk's own units
(:mod:`vla_contracts.chunk_spec`: EE deltas per step, absolute gripper), with
``frozen_steps`` = how many of them will execute before the new chunk can take over (from
the latency estimate). The flow sampler conditions on it:

- ``hard``: the frozen rows are replaced by the prefix (noised to the current flow time) at
  every denoising step; the returned chunk equals the prefix exactly on them.
- ``guided``: the paper's guided inpainting: soft weights (1 on the frozen rows, decaying
  exponentially over the rest of the overlap, 0 after it), guidance through the
  vector-Jacobian product of the denoised estimate, weight clipped at ``max_guidance``.

Wire form (a msgpack map)::

    {"actions": float32 (P, D), "frozen_steps": int, "mode": "guided" | "hard",
     "max_guidance": float}

Servers that do not know the key ignore it: the client sends it only to a server whose
metadata lists ``rtc`` (:func:`supports_rtc`).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

PREFIX_KEY = "action_prefix"
"""Observation key of the prefix (optional; absent = plain sampling)."""
RTC_MODES: tuple[str, ...] = ("guided", "hard")
"""Sampler modes a prefix can ask for (``off`` = no prefix is sent)."""
RTC_SETTINGS: tuple[str, ...] = ("off",) + RTC_MODES
"""Values of the ``policy.rtc`` option."""
DEFAULT_MAX_GUIDANCE = 5.0
"""The paper's clipped guidance weight beta."""
MAX_ABS = 1e6


class PrefixError(ValueError):
    """A malformed action prefix; the message names the field and what is allowed."""


@dataclass(frozen=True)
class ActionPrefix:
    """The committed prefix of one request.

    Attributes:
        actions: (P, D) float32, the previous chunk's steps on the new chunk's time grid, in
            chunk units (m / rad per step, gripper 0..1); 1 <= P <= T.
        frozen_steps: rows that will execute before the new chunk takes over (0..P).
        mode: ``guided`` or ``hard`` (:data:`RTC_MODES`).
        max_guidance: guidance weight clip beta (> 0; ``guided`` only).
    """

    actions: np.ndarray
    frozen_steps: int
    mode: str = "guided"
    max_guidance: float = DEFAULT_MAX_GUIDANCE

    def __post_init__(self) -> None:
        a = np.asarray(self.actions)
        if a.ndim != 2 or a.shape[0] < 1 or a.shape[1] < 1 or a.dtype.kind not in "fiu":
            raise PrefixError(f"{PREFIX_KEY}.actions must be a real (P, D) array with P >= 1, "
                              f"got {a.dtype} {list(a.shape)}")
        if not np.isfinite(a).all() or np.abs(a).max() > MAX_ABS:
            raise PrefixError(f"{PREFIX_KEY}.actions must be finite with |value| <= {MAX_ABS:g}")
        object.__setattr__(self, "actions", a.astype(np.float32))
        if isinstance(self.frozen_steps, bool) or not isinstance(self.frozen_steps,
                                                                  (int, np.integer)):
            raise PrefixError(f"{PREFIX_KEY}.frozen_steps must be an int, got "
                              f"{type(self.frozen_steps).__name__}")
        if not 0 <= int(self.frozen_steps) <= a.shape[0]:
            raise PrefixError(f"{PREFIX_KEY}.frozen_steps = {self.frozen_steps}: must be in "
                              f"[0, P = {a.shape[0]}]")
        object.__setattr__(self, "frozen_steps", int(self.frozen_steps))
        if self.mode not in RTC_MODES:
            raise PrefixError(f"{PREFIX_KEY}.mode = {self.mode!r}: must be one of "
                              f"{list(RTC_MODES)}")
        beta = self.max_guidance
        if isinstance(beta, bool) or not isinstance(beta, (int, float, np.floating)) \
                or not np.isfinite(beta) or beta <= 0:
            raise PrefixError(f"{PREFIX_KEY}.max_guidance = {beta!r}: must be a finite "
                              "number > 0")
        object.__setattr__(self, "max_guidance", float(beta))

    @property
    def length(self) -> int:
        """P, the overlap length (steps)."""
        return int(self.actions.shape[0])

    def to_wire(self) -> dict[str, Any]:
        return {"actions": self.actions, "frozen_steps": self.frozen_steps, "mode": self.mode,
                "max_guidance": self.max_guidance}

    @classmethod
    def from_wire(cls, value: Any) -> "ActionPrefix":
        """Parse the wire form (or pass an :class:`ActionPrefix` through).

        Raises:
            PrefixError: not a map with exactly the keys above, or a bad field.
        """
        if isinstance(value, ActionPrefix):
            return value
        keys = ["actions", "frozen_steps", "mode", "max_guidance"]
        if not isinstance(value, Mapping):
            raise PrefixError(f"{PREFIX_KEY} must be a map with keys {keys}, got "
                              f"{type(value).__name__}")
        missing = [k for k in keys[:2] if k not in value]
        extra = sorted(str(k) for k in value if k not in keys)
        if missing or extra:
            raise PrefixError(f"{PREFIX_KEY} has missing keys {missing} / unknown keys {extra}; "
                              f"allowed: {keys} (mode and max_guidance optional)")
        if not isinstance(value["actions"], np.ndarray):
            raise PrefixError(f"{PREFIX_KEY}.actions must be a numpy array, got "
                              f"{type(value['actions']).__name__}")
        return cls(value["actions"], value["frozen_steps"], value.get("mode", "guided"),
                   value.get("max_guidance", DEFAULT_MAX_GUIDANCE))


def check_head(variant: str, setting: str, rtc_heads: Sequence[str]) -> None:
    """Refuse RTC for a head whose sampler is not a flow ODE.

    Args:
        variant: the policy's head (``model.variant``).
        setting: ``off`` or a mode of :data:`RTC_MODES`.
        rtc_heads: the heads that take a prefix (the server's head registry,
            ``policy_server.models.heads.registry.rtc_head_names``, or its metadata
            ``rtc.heads``).

    Raises:
        PrefixError: ``variant`` is not one of ``rtc_heads`` while ``setting`` is on.
    """
    if setting != "off" and variant not in rtc_heads:
        raise PrefixError(f"real-time chunking (rtc = {setting!r}) needs a flow-based head "
                          f"{list(rtc_heads)}; the policy's head {variant!r} is not sampled "
                          "by a flow ODE (its sampler takes no prefix), so set rtc: off")


def supports_rtc(metadata: Mapping[str, Any]) -> bool:
    """Whether a policy (or server) advertises RTC prefixes in its metadata."""
    rtc = metadata.get("rtc")
    return isinstance(rtc, Mapping) and bool(rtc.get("modes"))


def soft_weights(length: int, frozen: int, horizon: int) -> np.ndarray:
    """The paper's soft mask over a ``horizon``-step chunk (eq. 5, with H - s = ``length``):
    1 for ``i < frozen``, ``c_i (e^c_i - 1) / (e - 1)`` with
    ``c_i = (length - i) / (length - frozen + 1)`` for ``frozen <= i < length``, 0 after."""
    w = np.zeros(horizon, dtype=np.float64)
    n = min(length, horizon)
    w[:min(frozen, n)] = 1.0
    i = np.arange(frozen, n)
    c = (length - i) / (length - frozen + 1.0)
    w[frozen:n] = c * np.expm1(c) / np.expm1(1.0)
    return w
