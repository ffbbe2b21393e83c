"""Per-channel quantile normalisation of actions and state (docs/method.md section 3).

Each channel's 1st and 99th training-set percentiles map to -1 and +1 (an affine map, so
values outside the range stay representable). Non-smooth channels (the gripper, an absolute
target in [0, 1]) use the fixed range [0, 1] instead of quantiles: a mostly-open gripper would
otherwise get a degenerate range. The statistics are float64 and travel with the checkpoint.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

MIN_WIDTH = 1e-6  # a constant channel gets this width (units of the channel) around its value


@dataclass(frozen=True)
class QuantileNormalizer:
    """Affine per-channel map ``x -> 2 (x - lo) / (hi - lo) - 1``.

    Attributes:
        lo: per-channel value mapped to -1 (float64, shape ``(C,)``).
        hi: per-channel value mapped to +1 (float64, shape ``(C,)``), ``hi > lo``.
    """

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        lo = np.asarray(self.lo, dtype=np.float64).reshape(-1)
        hi = np.asarray(self.hi, dtype=np.float64).reshape(-1)
        if lo.shape != hi.shape:
            raise ValueError(f"normaliser lo/hi shapes differ: {lo.shape} vs {hi.shape}")
        if not np.all(np.isfinite(lo)) or not np.all(np.isfinite(hi)) or np.any(hi <= lo):
            raise ValueError("normaliser needs finite lo < hi in every channel")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @property
    def channels(self) -> int:
        return int(self.lo.shape[0])

    @classmethod
    def fit(
        cls,
        data: np.ndarray,
        fixed: dict[int, tuple[float, float]] | None = None,
        q: tuple[float, float] = (1.0, 99.0),
    ) -> "QuantileNormalizer":
        """Compute the statistics from samples ``data`` of shape ``(N, C)`` (or ``(..., C)``).

        Args:
            data: training-set values; all leading axes are pooled.
            fixed: channel index -> fixed ``(lo, hi)`` (the gripper: ``(0, 1)``).
            q: lower and upper percentiles.

        Raises:
            ValueError: empty or non-finite data.
        """
        x = np.asarray(data, dtype=np.float64)
        x = x.reshape(-1, x.shape[-1])
        if x.shape[0] == 0:
            raise ValueError("cannot fit a normaliser on zero samples")
        if not np.all(np.isfinite(x)):
            raise ValueError("cannot fit a normaliser on NaN / inf values")
        lo, hi = np.percentile(x, q[0], axis=0), np.percentile(x, q[1], axis=0)
        narrow = (hi - lo) < MIN_WIDTH
        mid = 0.5 * (lo + hi)
        lo = np.where(narrow, mid - MIN_WIDTH / 2, lo)
        hi = np.where(narrow, mid + MIN_WIDTH / 2, hi)
        for c, (flo, fhi) in (fixed or {}).items():
            lo[c], hi[c] = flo, fhi
        return cls(lo, hi)

    def _params(self, x):
        if isinstance(x, torch.Tensor):
            lo = torch.as_tensor(self.lo, dtype=x.dtype, device=x.device)
            hi = torch.as_tensor(self.hi, dtype=x.dtype, device=x.device)
            return lo, hi
        return self.lo, self.hi

    def _check(self, x) -> None:
        if x.shape[-1] != self.channels:
            raise ValueError(
                f"normaliser has {self.channels} channels, input has shape {tuple(x.shape)}"
            )

    def normalize(self, x):
        """Raw -> normalised (numpy or torch, any leading shape)."""
        self._check(x)
        lo, hi = self._params(x)
        return 2.0 * (x - lo) / (hi - lo) - 1.0

    def denormalize(self, y):
        """Normalised -> raw (numpy or torch, any leading shape)."""
        self._check(y)
        lo, hi = self._params(y)
        return (y + 1.0) * 0.5 * (hi - lo) + lo

    def to_arrays(self, prefix: str) -> dict[str, np.ndarray]:
        return {f"{prefix}.lo": self.lo.copy(), f"{prefix}.hi": self.hi.copy()}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], prefix: str) -> "QuantileNormalizer":
        try:
            return cls(arrays[f"{prefix}.lo"], arrays[f"{prefix}.hi"])
        except KeyError as exc:
            raise ValueError(
                f"normalisation stats lack {exc.args[0]!r}; present: {sorted(arrays)}"
            ) from None


@dataclass(frozen=True)
class Stats:
    """Everything data-dependent a checkpoint needs besides weights.

    Attributes:
        action: normaliser of the D action channels (gripper fixed to [0, 1]).
        state: normaliser of the ``8 * n_arms`` state channels.
        theta_lo: per basis coordinate, per smooth channel, lower quantisation bound
            (normalised units, shape ``(n_coef, D_c)``; DH tokens).
        theta_hi: matching upper bound.
    """

    action: QuantileNormalizer
    state: QuantileNormalizer
    theta_lo: np.ndarray
    theta_hi: np.ndarray

    def to_arrays(self) -> dict[str, np.ndarray]:
        out = {**self.action.to_arrays("action"), **self.state.to_arrays("state")}
        out["theta.lo"] = np.asarray(self.theta_lo, dtype=np.float64)
        out["theta.hi"] = np.asarray(self.theta_hi, dtype=np.float64)
        # safetensors.numpy writes the raw buffer: non-contiguous arrays would be scrambled
        return {k: np.ascontiguousarray(v) for k, v in out.items()}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "Stats":
        missing = {"theta.lo", "theta.hi"} - set(arrays)
        if missing:
            raise ValueError(f"normalisation stats lack {sorted(missing)}; present: {sorted(arrays)}")
        return cls(
            QuantileNormalizer.from_arrays(arrays, "action"),
            QuantileNormalizer.from_arrays(arrays, "state"),
            np.asarray(arrays["theta.lo"], dtype=np.float64),
            np.asarray(arrays["theta.hi"], dtype=np.float64),
        )
