"""Robust inference-latency estimate: a quantile over a sliding window of recent samples.

The window forgets warm-up spikes (the first, slow inferences of a fresh model) after
``window`` further chunks; the median (default) ignores isolated outliers inside it.
"""
from __future__ import annotations

import math
from collections import deque



def quantile(values, q: float) -> float:
    """``numpy.quantile(values, q)`` (its default linear method, bit for bit: numpy's
    ``_lerp`` from the nearer end) in plain floats, far cheaper than numpy on a chunk's
    arrival for a window of ten (docs/bench/executor_core.md)."""
    s = sorted(values)
    idx = q * (len(s) - 1)
    lo = math.floor(idx)
    hi = min(lo + 1, len(s) - 1)
    t = idx - lo
    a, b = s[lo], s[hi]
    d = b - a
    return b - d * (1 - t) if t >= 0.5 else a + d * t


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
        if math.isfinite(latency_s) and latency_s >= 0:
            self._seen += 1
            if self._seen <= self._warmup:
                return
            self._samples.append(float(latency_s))
            self._estimate = quantile(self._samples, self._q)

    @property
    def estimate(self) -> float:
        """Current estimate (s)."""
        return self._estimate if self._samples else self._initial

    @property
    def count(self) -> int:
        return len(self._samples)

    def clear(self) -> None:
        self._samples.clear()
        self._seen = 0


class RequestScheduler:
    """When to ask for the next chunk so that inference latency is hidden.

    One request per chunk in use, at ``start + W dt - (latency estimate + margin + lead)``; at
    once when nothing is running; repeated after ``timeout_s`` without an answer. The time
    from a request to the next accepted chunk feeds the latency estimator.

    Args:
        latency: the estimator to feed and read.
        horizon_s: ``W * dt`` (s).
        margin_s: extra lead (s).
        timeout_s: a request unanswered this long is repeated (s).
    """

    def __init__(self, latency: LatencyEstimator, horizon_s: float, margin_s: float,
                 timeout_s: float) -> None:
        self.latency = latency
        self._horizon = horizon_s
        self._margin = margin_s
        self._timeout = timeout_s
        self.clear()

    def clear(self) -> None:
        self._request_time: float | None = None
        self._requested_for = -1

    def answered(self, now: float) -> None:
        """A chunk was accepted at ``now``: measure the latency of the outstanding request."""
        if self._request_time is not None:
            self.latency.add(now - self._request_time)
            self._request_time = None

    def want(self, now: float, newest_seq: int | None, newest_start: float | None,
             extra_lead_s: float = 0.0) -> bool:
        """Whether to request now, given the newest chunk in use (None when none runs) and its
        nominal start (s; its horizon ends ``W dt`` later); ``extra_lead_s``: how long before
        that horizon end the next chunk takes over (a centred seam, ``executor.blend_lead``)."""
        if newest_seq is not None:
            lead = self.latency.estimate + self._margin + extra_lead_s
            if now < newest_start + self._horizon - lead - 1e-9:
                return False
        if self._request_time is not None:  # outstanding: repeat only after the timeout
            if now - self._request_time < self._timeout:
                return False
        elif newest_seq is not None and newest_seq == self._requested_for:
            return False  # answered (the answer runs next or was rejected and re-requested)
        self._request_time = now
        if newest_seq is not None:
            self._requested_for = newest_seq
        return True
