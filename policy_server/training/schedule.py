"""Learning-rate schedule: linear warm-up to ``lr``, then cosine decay to ``min_lr``."""
from __future__ import annotations

import math


def lr_at(step: int, total: int, lr: float, min_lr: float, warmup: int) -> float:
    """Learning rate for optimiser step ``step`` (0-based) of ``total``.

    Warm-up: ``lr * (step + 1) / warmup`` for ``step < warmup``; then
    ``min_lr + (lr - min_lr) * (1 + cos(pi * p)) / 2`` with ``p`` the fraction of the
    remaining steps done (``p = 1`` at the last step).
    """
    if step < warmup:
        return lr * (step + 1) / warmup
    span = max(1, total - warmup - 1)
    p = min(1.0, (step - warmup) / span)
    return min_lr + (lr - min_lr) * 0.5 * (1.0 + math.cos(math.pi * p))
