"""Short history of commanded poses, for anchoring a chunk at its observation stamp."""
from __future__ import annotations

import bisect
from collections import deque

import numpy as np

from vla_contracts.rotations import from_rotvecs_f, qmul_f, rel_rotvecs_f


class PoseHistory:
    """Commanded poses ``(t, position (n, 3), quat (n, 4))`` of the last ``horizon_s`` seconds."""

    def __init__(self, horizon_s: float) -> None:
        self._horizon = float(horizon_s)
        self._t: deque[float] = deque()
        self._p: deque[np.ndarray] = deque()
        self._q: deque[np.ndarray] = deque()

    def clear(self) -> None:
        self._t.clear()
        self._p.clear()
        self._q.clear()

    def add(self, t: float, position: np.ndarray, quat: np.ndarray) -> None:
        """Append a commanded pose at time ``t`` (s, non-decreasing)."""
        self._t.append(float(t))
        self._p.append(position.copy())
        self._q.append(quat.copy())
        while len(self._t) > 2 and self._t[1] < t - self._horizon:
            self._t.popleft()
            self._p.popleft()
            self._q.popleft()

    @property
    def oldest(self) -> float | None:
        return self._t[0] if self._t else None

    def at(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Pose at time ``t``: interpolated between records, clamped to the first/last one.

        Raises:
            LookupError: the history is empty.
        """
        if not self._t:
            raise LookupError("no commanded pose recorded yet")
        ts = self._t
        if t <= ts[0]:
            return self._p[0].copy(), self._q[0].copy()
        if t >= ts[-1]:
            return self._p[-1].copy(), self._q[-1].copy()
        k = bisect.bisect_right(ts, t)
        t0, t1 = ts[k - 1], ts[k]
        f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        # the numpy form p0 + f (p1 - p0), exp(f log(q1 q0*)) q0 in plain floats, element for
        # element (rotations' *_f rows): a chunk's submission pays a few numpy calls instead of thirty
        p0, p1 = self._p[k - 1].tolist(), self._p[k].tolist()
        q0, q1 = self._q[k - 1].tolist(), self._q[k].tolist()
        p = [[a + f * (b - a) for a, b in zip(ra, rb)] for ra, rb in zip(p0, p1)]
        rel = [tuple(f * x for x in r) for r in rel_rotvecs_f(list(zip(q1, q0)))]
        q = [qmul_f(e, r) for e, r in zip(from_rotvecs_f(rel), q0)]
        return np.array(p, dtype=np.float64), np.array(q, dtype=np.float64)
