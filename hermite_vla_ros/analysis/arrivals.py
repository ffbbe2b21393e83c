"""Chunk arrival times for replay: recorder receive time -> executor clock, pinned to the
recorded handovers, and calibrated by replaying with the recorded strategy."""
from __future__ import annotations

import numpy as np

from vla_contracts.bags.reader import PoseSeries


def exec_time(cmd: PoseSeries, log_ns: np.ndarray) -> np.ndarray:
    """Map recorder receive times to executor stamps (ns) through the command stream."""
    order = np.argsort(cmd.log_ns, kind="stable")
    lx = (cmd.log_ns[order] - cmd.log_ns[order[0]]).astype(float)
    sy = (cmd.stamp_ns[order] - cmd.stamp_ns[0]).astype(float)
    sy = np.maximum.accumulate(sy)
    x = (np.asarray(log_ns) - cmd.log_ns[order[0]]).astype(float)
    y = np.interp(x, lx, sy)
    # outside the command stream: extrapolate with slope 1 (same clock rate)
    y = np.where(x < lx[0], sy[0] + (x - lx[0]), y)
    y = np.where(x > lx[-1], sy[-1] + (x - lx[-1]), y)
    return np.round(y).astype(np.int64) + int(cmd.stamp_ns[0])


def pin_arrivals(arrival: np.ndarray, seams: np.ndarray, period_ns: int,
                 valid: np.ndarray | None = None) -> np.ndarray:
    """Move estimated chunk arrivals to the side of a tick that the recorded handovers imply.

    A chunk whose estimate lies within ``[s - 1.5 period, s + period / 2)`` of a recorded
    handover ``s`` was taken over at ``s``: it must have arrived after the previous tick and
    before ``s``. Recorder receive times can put it on the wrong side of a tick (jitter, or a
    sim-time recorder that stamps everything received between two ticks with the earlier
    tick's time). A chunk is only moved when no other valid chunk (``valid``: passes the
    executor's content checks) was received in the same window (that one may be the chunk
    taken at ``s``).

    Returns:
        Adjusted arrival times, ns (executor clock).
    """
    out = np.asarray(arrival, dtype=np.int64).copy()
    if len(seams) == 0:
        return out
    raw = out.copy()
    for i, a in enumerate(raw):
        k = int(np.searchsorted(seams, a - period_ns // 2, side="left"))
        if k >= len(seams):
            continue
        s = int(seams[k])
        if not s - 1.5 * period_ns <= a < s + period_ns // 2:
            continue
        if valid is not None and not valid[i]:
            continue
        others = (raw >= s - 1.5 * period_ns) & (raw < s + period_ns // 2)
        if valid is not None:
            others &= valid
        others[i] = False
        if np.any(others):
            continue
        if a >= s:
            out[i] = s - 1000
        elif a <= s - period_ns:
            out[i] = s - period_ns + 1000
    return out



def calibrate(arrival: np.ndarray, replay_seams: list[tuple[int, int]], seams: np.ndarray,
              period_ns: int) -> int:
    """Move arrivals so a replay with the recorded strategy hands over where the run did.

    Args:
        arrival: chunk arrival times (ns, executor clock), changed in place.
        replay_seams: ``(tick stamp ns, chunk index)`` of each handover of that replay.
        seams: recorded handover stamps (ns).
        period_ns: control period.

    Returns:
        Number of chunks moved (0: the replay's handovers are the recorded ones, or none of
        the differences can be explained by one chunk's arrival).
    """
    recorded = set(int(s) for s in seams)
    produced = set(t for t, _ in replay_seams)
    free = np.array(sorted(recorded - produced), dtype=np.int64)
    moved = 0
    for t, i in replay_seams:
        if t in recorded or i < 0 or free.size == 0:
            continue
        k = int(np.argmin(np.abs(free - t)))
        s = int(free[k])
        if abs(s - t) > 3 * period_ns:
            continue
        new = s - period_ns + 1000 if t < s else s - 1000
        if (t < s and new > arrival[i]) or (t > s and new < arrival[i]):
            arrival[i] = new
            moved += 1
    return moved
