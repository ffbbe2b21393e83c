"""Cubic Hermite basis functions and their derivatives in the local coordinate u (numpy)."""
from __future__ import annotations

import numpy as np


def hermite_basis(u: np.ndarray) -> np.ndarray:
    """Return ``(h00, h10, h01, h11)(u)`` stacked on the last axis, shape ``u.shape + (4,)``."""
    u = np.asarray(u, dtype=np.float64)
    u2, u3 = u * u, u * u * u
    return np.stack(
        [2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2], axis=-1
    )


def hermite_basis_derivative(u: np.ndarray) -> np.ndarray:
    """Return ``d/du (h00, h10, h01, h11)(u)``, shape ``u.shape + (4,)``."""
    u = np.asarray(u, dtype=np.float64)
    u2 = u * u
    return np.stack([6 * u2 - 6 * u, 3 * u2 - 4 * u + 1, -6 * u2 + 6 * u, 3 * u2 - 2 * u], axis=-1)
