"""Knot grid of the Hermite operator: knots, spans, segment membership, local coordinates.

Pure Python (no numpy/torch) so both implementations share the exact integer layout.
Time is measured in control steps throughout.
"""
from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from functools import lru_cache


@dataclass(frozen=True)
class KnotGrid:
    """Rounded uniform knot grid for a T-step chunk split into K segments.

    Attributes:
        T: chunk length in control steps.
        K: number of Hermite segments.
        knots: ``i_k = round(k (T-1) / K)`` for k = 0..K (round half to even).
        spans: ``s_k = i_{k+1} - i_k`` for k = 0..K-1 (control steps; may differ by one).
        segment_of: segment index of every timestep 0..T-1 (T-1 belongs to segment K-1).
        local_u: local coordinate ``u_i = (i - i_k) / s_k`` of every timestep (T-1 has u = 1).
        segment_samples: how many timesteps each segment holds (its rows of H).
    """

    T: int
    K: int
    knots: tuple[int, ...]
    spans: tuple[int, ...]
    segment_of: tuple[int, ...]
    local_u: tuple[float, ...]
    segment_samples: tuple[int, ...]

    @property
    def n_coef(self) -> int:
        """Number of boundary coordinates per channel (4 per segment)."""
        return 4 * self.K

    @property
    def identifiable(self) -> bool:
        """True iff H has full column rank: every segment holds at least 4 timestamps."""
        return all(n >= 4 for n in self.segment_samples)


def _check(T: int, K: int) -> None:
    if not isinstance(T, int) or isinstance(T, bool) or T < 2:
        raise ValueError(f"T must be an integer >= 2 control steps, got {T!r}")
    if not isinstance(K, int) or isinstance(K, bool) or K < 1:
        raise ValueError(f"K must be an integer >= 1 segments, got {K!r}")
    if K > T - 1:
        raise ValueError(f"K={K} segments need at least K+1={K + 1} timesteps, got T={T}")


@lru_cache(maxsize=256)
def knot_grid(T: int, K: int) -> KnotGrid:
    """Build (and cache) the knot grid for ``(T, K)``.

    Raises:
        ValueError: T < 2, K < 1, or K > T - 1 (a segment would be empty).
    """
    _check(T, K)
    knots = tuple(round(Fraction(k * (T - 1), K)) for k in range(K + 1))
    spans = tuple(knots[k + 1] - knots[k] for k in range(K))
    segment_of: list[int] = []
    local_u: list[float] = []
    for i in range(T):
        if i == T - 1:
            k = K - 1
        else:
            k = max(j for j in range(K) if knots[j] <= i)
        segment_of.append(k)
        local_u.append((i - knots[k]) / spans[k])
    samples = tuple(segment_of.count(k) for k in range(K))
    return KnotGrid(T, K, knots, spans, tuple(segment_of), tuple(local_u), samples)
