"""Uniform B-bin quantisation of Hermite coordinates (DH tokens), numpy and torch.

``q = round((clip(theta, lo, hi) - lo) / (hi - lo) * (B - 1))`` and
``theta_hat = q / (B - 1) * (hi - lo) + lo``; lo/hi are per-coordinate training-set ranges.
The reconstruction error inside [lo, hi] is at most half a bin, ``(hi - lo) / (2 (B - 1))``.
"""
from __future__ import annotations

from typing import TypeVar

import numpy as np

ArrayT = TypeVar("ArrayT")

_EPS = 1e-12


def _check_bins(bins: int) -> None:
    if not isinstance(bins, int) or bins < 2:
        raise ValueError(f"bins must be an integer >= 2, got {bins!r}")


def quantize(theta, lo, hi, bins: int = 256):
    """Quantise to integer tokens in ``[0, bins-1]`` (numpy -> int64, torch -> long)."""
    _check_bins(bins)
    if _is_torch(theta):
        import torch

        width = torch.clamp(hi - lo, min=_EPS)
        x = (torch.minimum(torch.maximum(theta, lo), hi) - lo) / width * (bins - 1)
        return torch.round(x).long()
    theta, lo, hi = (np.asarray(v, dtype=np.float64) for v in (theta, lo, hi))
    width = np.maximum(hi - lo, _EPS)
    return np.round((np.clip(theta, lo, hi) - lo) / width * (bins - 1)).astype(np.int64)


def dequantize(q, lo, hi, bins: int = 256):
    """Map integer tokens back to coordinates (the bin centres' values)."""
    _check_bins(bins)
    if _is_torch(q):
        return q.to(lo.dtype) / (bins - 1) * (hi - lo) + lo
    q, lo, hi = np.asarray(q), np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    return q.astype(np.float64) / (bins - 1) * (hi - lo) + lo


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")
