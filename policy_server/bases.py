"""Trajectory bases behind one linear-operator interface: Hermite and the paper's ablations.

Every basis is a fixed ``T x n`` matrix ``B``: a chunk's smooth channels are ``a_c ~ B @ theta``
with ``theta`` of shape ``n x D_c``. Bases:

- ``hermite``: cubic Hermite on the rounded uniform knot grid (docs/method.md section 2), ``n = 4K``,
  target encoder = finite differences (:mod:`policy_server.hermite`).
- ``poly``: one global cubic polynomial in ``x = 2 i / (T - 1) - 1``, ``n = 4`` (K is unused).
- ``bernstein``: an independent cubic Bernstein polynomial on each Hermite segment, ``n = 4K``.
- ``bspline``: uniform cubic B-spline with K spans over the chunk (``s = K i / (T - 1)``),
  ``n = K + 3`` control points.

The non-Hermite target encoder is least squares (the minimum-norm solution when ``B`` is rank
deficient). DH tokens are grouped per segment: :attr:`LinearBasis.groups` splits the ``n``
coordinates into K ordered groups (Hermite: the 4 coordinates of segment k).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import torch

from policy_server.hermite import hermite_operator, knot_grid

BASIS_NAMES: tuple[str, ...] = ("hermite", "poly", "bernstein", "bspline")


@dataclass(frozen=True)
class LinearBasis:
    """A cached linear trajectory operator.

    Attributes:
        name: one of :data:`BASIS_NAMES`.
        T: chunk length (control steps).
        K: segments (groups of DH tokens).
        B: basis matrix, ``T x n`` (float64, read-only).
        groups: K tuples of coordinate indices (row indices of theta), in order.
    """

    name: str
    T: int
    K: int
    B: np.ndarray = field(repr=False)
    groups: tuple[tuple[int, ...], ...]
    _pinv: np.ndarray = field(repr=False)

    @property
    def n_coef(self) -> int:
        """Coordinates per channel (rows of theta)."""
        return int(self.B.shape[1])

    def decode(self, theta: np.ndarray) -> np.ndarray:
        """``B @ theta``: (..., n, D_c) -> (..., T, D_c)."""
        theta = np.asarray(theta, dtype=np.float64)
        if theta.ndim < 2 or theta.shape[-2] != self.n_coef:
            raise ValueError(
                f"{self.name} theta must have shape (..., {self.n_coef}, D_c), got {theta.shape}"
            )
        return self.B @ theta

    def encode(self, a: np.ndarray) -> np.ndarray:
        """Target coordinates of a chunk (..., T, D_c) -> (..., n, D_c).

        Hermite uses the finite-difference target encoder; the other bases least squares.
        """
        a = np.asarray(a, dtype=np.float64)
        if a.ndim < 2 or a.shape[-2] != self.T:
            raise ValueError(f"chunk must have shape (..., T={self.T}, D_c), got {a.shape}")
        if self.name == "hermite":
            return hermite_operator(self.T, self.K).encode(a)
        return self._pinv @ a

    def lstsq(self, a: np.ndarray) -> np.ndarray:
        """Least-squares (minimum-norm) coordinates ``pinv(B) @ a``."""
        a = np.asarray(a, dtype=np.float64)
        return self._pinv @ a

    def matrix(self, device: torch.device | str = "cpu",
               dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """``B`` as a torch tensor (cached per device and dtype)."""
        return _torch_matrix(self.name, self.T, self.K, str(torch.device(device)), dtype)

    def encode_torch(self, a: torch.Tensor) -> torch.Tensor:
        """Torch version of :meth:`encode` (same results in float64)."""
        if self.name == "hermite":
            from policy_server.hermite import operator_torch

            return operator_torch.encode(a, self.K)
        pinv = torch.tensor(np.array(self._pinv), dtype=a.dtype, device=a.device)
        return pinv @ a


def _bernstein(u: np.ndarray) -> np.ndarray:
    v = 1.0 - u
    return np.stack([v ** 3, 3 * u * v ** 2, 3 * u ** 2 * v, u ** 3], axis=-1)


def _bspline_weights(u: np.ndarray) -> np.ndarray:
    u2, u3 = u * u, u * u * u
    return np.stack(
        [(1 - u) ** 3, 3 * u3 - 6 * u2 + 4, -3 * u3 + 3 * u2 + 3 * u + 1, u3], axis=-1
    ) / 6.0


def _build(name: str, T: int, K: int) -> tuple[np.ndarray, tuple[tuple[int, ...], ...]]:
    grid = knot_grid(T, K)
    if name == "hermite":
        B = np.array(hermite_operator(T, K).H)
        return B, tuple(tuple(range(4 * k, 4 * k + 4)) for k in range(K))
    if name == "bernstein":
        B = np.zeros((T, 4 * K))
        for i, (k, u) in enumerate(zip(grid.segment_of, grid.local_u)):
            B[i, 4 * k: 4 * k + 4] = _bernstein(np.asarray(u))
        return B, tuple(tuple(range(4 * k, 4 * k + 4)) for k in range(K))
    if name == "poly":
        x = 2.0 * np.arange(T) / (T - 1) - 1.0
        B = np.stack([np.ones(T), x, x ** 2, x ** 3], axis=1)
        return B, _split(4, K)
    if name == "bspline":
        s = K * np.arange(T) / (T - 1)
        span = np.minimum(np.floor(s).astype(int), K - 1)
        u = s - span
        B = np.zeros((T, K + 3))
        w = _bspline_weights(u)
        for i in range(T):
            B[i, span[i]: span[i] + 4] = w[i]
        return B, _split(K + 3, K)
    raise ValueError(f"unknown basis {name!r}; available: {list(BASIS_NAMES)}")


def _split(n: int, K: int) -> tuple[tuple[int, ...], ...]:
    parts = np.array_split(np.arange(n), K)
    if any(len(p) == 0 for p in parts):
        raise ValueError(f"cannot split {n} coordinates into K={K} non-empty token groups")
    return tuple(tuple(int(i) for i in p) for p in parts)


@lru_cache(maxsize=64)
def make_basis(name: str, T: int, K: int) -> LinearBasis:
    """Build (once) the basis ``name`` for a T-step chunk with K segments.

    Raises:
        ValueError: unknown basis name (the available ones are listed) or invalid (T, K).
    """
    if name not in BASIS_NAMES:
        raise ValueError(f"unknown basis {name!r}; available: {list(BASIS_NAMES)}")
    B, groups = _build(name, T, K)
    pinv = np.linalg.pinv(B)
    for m in (B, pinv):
        m.setflags(write=False)
    return LinearBasis(name, T, K, B, groups, pinv)


@lru_cache(maxsize=64)
def _torch_matrix(name: str, T: int, K: int, device: str, dtype: torch.dtype) -> torch.Tensor:
    # Built outside inference mode even when first requested inside it: a cached inference
    # tensor could not be used by a later training step (autograd refuses them).
    with torch.inference_mode(False):
        return torch.tensor(np.array(make_basis(name, T, K).B), dtype=dtype, device=device)
