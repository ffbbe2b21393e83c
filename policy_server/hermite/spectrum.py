"""Spectrum of the Hermite basis matrix H for any (T, K): identifiability and conditioning."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from policy_server.hermite.grid import knot_grid


@dataclass(frozen=True)
class Spectrum:
    """Singular-value summary of H (``T x 4K``).

    Rank-deficient operators (a segment holds fewer than 4 timestamps) report
    ``sigma_min = 0`` and ``cond = inf``.
    """

    T: int
    K: int
    segment_samples: tuple[int, ...]
    sigma_min: float
    sigma_max: float
    cond: float
    identifiable: bool

    def as_dict(self) -> dict:
        d = asdict(self)
        d["segment_samples"] = list(self.segment_samples)
        return d


def spectrum(T: int, K: int) -> Spectrum:
    """Compute the spectrum of H for ``(T, K)`` (numpy SVD, float64)."""
    from policy_server.hermite.operator_np import hermite_operator

    grid = knot_grid(T, K)
    sv = np.linalg.svd(hermite_operator(T, K).H, compute_uv=False)
    sigma_max = float(sv[0])
    if grid.identifiable:
        sigma_min = float(sv[-1])
        cond = sigma_max / sigma_min
    else:
        sigma_min, cond = 0.0, math.inf
    return Spectrum(T, K, grid.segment_samples, sigma_min, sigma_max, cond, grid.identifiable)
