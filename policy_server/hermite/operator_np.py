"""Hermite operator, numpy implementation (float64): basis matrix, encoder, decoder, LS.

Shapes: a chunk ``a`` is ``T x D_c`` (smooth channels only); boundary coordinates ``theta``
are ``4K x D_c`` with per-segment column order ``(p_s, v_s, p_e, v_e)``. Velocities are in the
segment's local coordinate u (per-step velocity = v / s_k).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from policy_server.hermite.basis import hermite_basis, hermite_basis_derivative
from policy_server.hermite.grid import KnotGrid, knot_grid


def _placed_rows(grid: KnotGrid, values: np.ndarray) -> np.ndarray:
    """Place per-timestep 4-vectors into the columns of each timestep's segment (T x 4K)."""
    out = np.zeros((grid.T, grid.n_coef), dtype=np.float64)
    for i, k in enumerate(grid.segment_of):
        out[i, 4 * k : 4 * k + 4] = values[i]
    return out


@dataclass(frozen=True)
class HermiteOperator:
    """Cached linear Hermite operator for one ``(T, K)``.

    Attributes:
        grid: the knot layout.
        H: basis matrix, ``T x 4K``; ``a_hat = H @ theta``.
        H_dot: velocity rows, ``T x 4K``; per-step velocity ``H_dot @ theta`` (units / step).
        pinv: ``(H^T H)^-1 H^T`` (least-squares map, ``4K x T``); only when identifiable.
    """

    grid: KnotGrid
    H: np.ndarray = field(repr=False)
    H_dot: np.ndarray = field(repr=False)
    pinv: np.ndarray | None = field(repr=False)

    @property
    def T(self) -> int:
        return self.grid.T

    @property
    def K(self) -> int:
        return self.grid.K

    def _check_chunk(self, a: np.ndarray) -> np.ndarray:
        a = np.asarray(a, dtype=np.float64)
        if a.ndim < 2 or a.shape[-2] != self.T:
            raise ValueError(f"chunk must have shape (..., T={self.T}, D_c), got {a.shape}")
        return a

    def _check_theta(self, theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=np.float64)
        if theta.ndim < 2 or theta.shape[-2] != self.grid.n_coef:
            raise ValueError(
                f"theta must have shape (..., 4K={self.grid.n_coef}, D_c), got {theta.shape}"
            )
        return theta

    def decode(self, theta: np.ndarray) -> np.ndarray:
        """``H @ theta``: boundary coordinates (..., 4K, D_c) -> chunk (..., T, D_c)."""
        return self.H @ self._check_theta(theta)

    def velocity(self, theta: np.ndarray) -> np.ndarray:
        """Per-step velocity of the decoded trajectory (..., T, D_c), units per control step."""
        return self.H_dot @ self._check_theta(theta)

    def encode(self, a: np.ndarray) -> np.ndarray:
        """Finite-difference target encoder: chunk (..., T, D_c) -> theta (..., 4K, D_c)."""
        a = self._check_chunk(a)
        rows = []
        for k in range(self.K):
            i0, i1, s = self.grid.knots[k], self.grid.knots[k + 1], self.grid.spans[k]
            rows += [a[..., i0, :], (a[..., i0 + 1, :] - a[..., i0, :]) * s,
                     a[..., i1, :], (a[..., i1, :] - a[..., i1 - 1, :]) * s]
        return np.stack(rows, axis=-2)

    def lstsq(self, a: np.ndarray) -> np.ndarray:
        """Least-squares coordinates ``(H^T H)^-1 H^T a``.

        Raises:
            ValueError: H is rank deficient (some segment holds fewer than 4 timestamps).
        """
        if self.pinv is None:
            raise ValueError(
                f"H is rank deficient for T={self.T}, K={self.K} (segment samples "
                f"{self.grid.segment_samples}; every segment needs >= 4)"
            )
        return self.pinv @ self._check_chunk(a)

    def project(self, a: np.ndarray) -> np.ndarray:
        """Orthogonal projection ``P_H a`` onto the span of H."""
        return self.H @ self.lstsq(a)


@lru_cache(maxsize=128)
def hermite_operator(T: int, K: int) -> HermiteOperator:
    """Build (once) and return the cached numpy Hermite operator for ``(T, K)``."""
    grid = knot_grid(T, K)
    u = np.asarray(grid.local_u)
    spans = np.asarray([grid.spans[k] for k in grid.segment_of], dtype=np.float64)
    H = _placed_rows(grid, hermite_basis(u))
    H_dot = _placed_rows(grid, hermite_basis_derivative(u) / spans[:, None])
    pinv = np.linalg.solve(H.T @ H, H.T) if grid.identifiable else None
    for m in (H, H_dot) + ((pinv,) if pinv is not None else ()):
        m.setflags(write=False)
    return HermiteOperator(grid, H, H_dot, pinv)
