"""Hermite operator, torch implementation, computed with torch ops (not copied from numpy).

Matrices are cached per ``(T, K, device, dtype)`` so they live on the accelerator once.
Shapes and conventions match :mod:`policy_server.hermite.operator_np`.
"""
from __future__ import annotations

import torch

from policy_server.hermite.grid import knot_grid

_CACHE: dict[tuple[int, int, str, torch.dtype], tuple[torch.Tensor, torch.Tensor]] = {}


def _basis(u: torch.Tensor) -> torch.Tensor:
    u2, u3 = u * u, u * u * u
    return torch.stack([2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2], -1)


def _basis_dot(u: torch.Tensor) -> torch.Tensor:
    u2 = u * u
    return torch.stack([6 * u2 - 6 * u, 3 * u2 - 4 * u + 1, -6 * u2 + 6 * u, 3 * u2 - 2 * u], -1)


def basis_matrices(
    T: int, K: int, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Return cached ``(H, H_dot)``, each ``T x 4K``, on ``device`` with ``dtype``."""
    key = (T, K, str(torch.device(device)), dtype)
    if key not in _CACHE:
        grid = knot_grid(T, K)
        seg = torch.tensor(grid.segment_of, dtype=torch.long)
        knots = torch.tensor(grid.knots, dtype=torch.float64)
        spans = (knots[1:] - knots[:-1])[seg]
        i = torch.arange(T, dtype=torch.float64)
        u = (i - knots[seg]) / spans
        cols = 4 * seg[:, None] + torch.arange(4)[None, :]
        H = torch.zeros(T, 4 * K, dtype=torch.float64)
        H_dot = torch.zeros(T, 4 * K, dtype=torch.float64)
        H.scatter_(1, cols, _basis(u))
        H_dot.scatter_(1, cols, _basis_dot(u) / spans[:, None])
        _CACHE[key] = (H.to(device=device, dtype=dtype), H_dot.to(device=device, dtype=dtype))
    return _CACHE[key]


def decode(theta: torch.Tensor, T: int, K: int) -> torch.Tensor:
    """``H @ theta``: (..., 4K, D_c) -> (..., T, D_c), on theta's device and dtype."""
    H, _ = basis_matrices(T, K, theta.device, theta.dtype)
    return H @ theta


def velocity(theta: torch.Tensor, T: int, K: int) -> torch.Tensor:
    """Per-step velocity of the decoded trajectory, (..., T, D_c)."""
    _, H_dot = basis_matrices(T, K, theta.device, theta.dtype)
    return H_dot @ theta


def encode(a: torch.Tensor, K: int) -> torch.Tensor:
    """Finite-difference target encoder: chunk (..., T, D_c) -> theta (..., 4K, D_c)."""
    grid = knot_grid(a.shape[-2], K)
    rows = []
    for k in range(K):
        i0, i1, s = grid.knots[k], grid.knots[k + 1], grid.spans[k]
        rows += [a[..., i0, :], (a[..., i0 + 1, :] - a[..., i0, :]) * s,
                 a[..., i1, :], (a[..., i1, :] - a[..., i1 - 1, :]) * s]
    return torch.stack(rows, dim=-2)


def lstsq(a: torch.Tensor, K: int) -> torch.Tensor:
    """Least-squares coordinates ``(H^T H)^-1 H^T a`` (raises ValueError when rank deficient)."""
    T = a.shape[-2]
    grid = knot_grid(T, K)
    if not grid.identifiable:
        raise ValueError(
            f"H is rank deficient for T={T}, K={K} (segment samples {grid.segment_samples}; "
            "every segment needs >= 4)"
        )
    H, _ = basis_matrices(T, K, a.device, a.dtype)
    return torch.linalg.solve(H.T @ H, H.T @ a)


def svdvals(T: int, K: int) -> torch.Tensor:
    """Singular values of H (float64, descending)."""
    H, _ = basis_matrices(T, K, "cpu", torch.float64)
    return torch.linalg.svdvals(H)
