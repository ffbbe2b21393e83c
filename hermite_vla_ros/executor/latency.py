"""Robust inference-latency estimate: a quantile over a sliding window of recent samples.

The window forgets warm-up spikes (the first, slow inferences of a fresh model) after
``window`` further chunks; the median (default) ignores isolated outliers inside it.
"""
from __future__ import annotations

from collections import deque

import numpy as np


class LatencyEstimator:
    """Sliding-window quantile of request->chunk latencies (s).

    Args:
        initial_s: estimate returned before any sample (s).
        window: number of recent samples kept.
        quantile: quantile in [0, 1] used as the estimate.
        warmup: number of first samples ignored (warm-up spikes).
    """

    def __init__(self, initial_s: float, window: int, quantile: float, warmup: int = 0) -> None:
        self._initial = float(initial_s)
        self._warmup = int(warmup)
        self._seen = 0
        self._q = float(quantile)
        self._samples: deque[float] = deque(maxlen=int(window))

    def add(self, latency_s: float) -> None:
        """Record one measured latency (s); negative or non-finite samples are ignored."""
        if np.isfinite(latency_s) and latency_s >= 0:
            self._seen += 1
            if self._seen <= self._warmup:
                return
            self._samples.append(float(latency_s))

    @property
    def estimate(self) -> float:
        """Current estimate (s)."""
        if not self._samples:
            return self._initial
        return float(np.quantile(np.fromiter(self._samples, float), self._q))

    @property
    def count(self) -> int:
        return len(self._samples)

    def clear(self) -> None:
        self._samples.clear()
        self._seen = 0
