"""Wilson score interval of a binomial proportion (Wilson 1927; Brown, Cai, DasGupta 2001)."""
from __future__ import annotations

import math

__all__ = ["Z95", "wilson_interval"]

Z95 = 1.959963984540054  # two-sided 95 % standard normal quantile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of ``successes`` out of ``n`` trials.

    ``(p + z^2 / 2n -+ z sqrt(p (1 - p) / n + z^2 / 4n^2)) / (1 + z^2 / n)`` with
    ``p = successes / n``; unlike the normal approximation it stays inside [0, 1] and is not
    empty at 0 or n successes.

    Args:
        successes: number of successes, 0 <= successes <= n.
        n: number of trials, >= 1.
        z: standard normal quantile (default: 95 % two-sided).

    Raises:
        ValueError: ``n < 1``, ``successes`` outside 0..n, or ``z <= 0``.
    """
    if int(n) != n or n < 1:
        raise ValueError(f"wilson_interval needs n >= 1 trials, got n={n}")
    if int(successes) != successes or not 0 <= successes <= n:
        raise ValueError(f"wilson_interval needs 0 <= successes <= n={n}, got {successes}")
    if not z > 0:
        raise ValueError(f"wilson_interval needs z > 0, got {z}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact bounds at 0 and n
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high
