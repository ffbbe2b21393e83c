"""Split a recording into episodes at ``/episode`` events and map seams onto control ticks.

Episode events are plain strings (``start <n>``, ``end <n> success stages=<k>``,
``end <n> failure stages=<k>``; ``end <n> discard stages=<k>`` marks a teleoperated
demonstration its demonstrator discarded) without a header, so splitting uses the recorder's receive
time (``log_ns``) of every message; seams are matched to command ticks by header stamp.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

_START = re.compile(r"^start\s+(\d+)\s*$")
_END = re.compile(r"^end\s+(\d+)\s+(success|failure|discard)(?:\s+stages=(\d+))?\s*$")


@dataclass(frozen=True)
class Episode:
    """One episode: receive-time window ``[start_ns, end_ns]`` and its outcome.

    ``outcome`` is ``success``, ``failure``, ``discard`` (a demonstration the demonstrator
    discarded: left out of training), ``unfinished`` (no end event before the bag
    ends) or ``whole_bag`` (the bag has no episode events).
    """

    index: int
    start_ns: int
    end_ns: int
    outcome: str
    stages: int | None


def parse_episodes(events: list[tuple[int, str]], first_ns: int, last_ns: int,
                   notes: list[str]) -> list[Episode]:
    """Episodes from ``(log_ns, text)`` events; a bag without events is one episode.

    Args:
        events: ``/episode`` messages in receive order.
        first_ns / last_ns: receive-time range of the command stream.
        notes: gets one line per event that could not be parsed or paired.
    """
    if not events:
        return [Episode(0, first_ns, last_ns, "whole_bag", None)]
    out: list[Episode] = []
    open_ep: tuple[int, int] | None = None
    for log_ns, text in events:
        s, e = _START.match(text.strip()), _END.match(text.strip())
        if s:
            if open_ep is not None:
                notes.append(f"episode {open_ep[0]} has no end event before 'start {s.group(1)}'"
                             "; closed there")
                out.append(Episode(open_ep[0], open_ep[1], log_ns, "unfinished", None))
            open_ep = (int(s.group(1)), log_ns)
        elif e:
            n = int(e.group(1))
            if open_ep is None or open_ep[0] != n:
                notes.append(f"/episode {text!r} without a matching 'start {n}'; ignored")
                continue
            stages = int(e.group(3)) if e.group(3) else None
            out.append(Episode(n, open_ep[1], log_ns, e.group(2), stages))
            open_ep = None
        else:
            notes.append(f"/episode {text!r} is not 'start <n>' or "
                         "'end <n> success|failure|discard stages=<k>'; ignored")
    if open_ep is not None:
        out.append(Episode(open_ep[0], open_ep[1], max(last_ns, open_ep[1]), "unfinished", None))
    return out


def match_seams(tick_ns: np.ndarray, seam_ns: np.ndarray, notes: list[str],
                label: str = "command") -> np.ndarray:
    """Tick index of each seam stamp (exact stamp, else the first tick at or after it within
    half a median period). Unmatched seams are reported in ``notes`` and dropped.

    Returns:
        Sorted unique int64 tick indices.
    """
    if len(seam_ns) == 0 or len(tick_ns) == 0:
        return np.zeros(0, dtype=np.int64)
    period = float(np.median(np.diff(tick_ns))) if len(tick_ns) > 1 else 0.0
    idx = np.searchsorted(tick_ns, seam_ns, side="left")
    idx_c = np.clip(idx, 0, len(tick_ns) - 1)
    prev = np.clip(idx - 1, 0, len(tick_ns) - 1)
    err_next = np.abs(tick_ns[idx_c] - seam_ns)
    err_prev = np.abs(tick_ns[prev] - seam_ns)
    best = np.where(err_prev < err_next, prev, idx_c)
    err = np.minimum(err_prev, err_next)
    ok = err <= 0.5 * period
    if not np.all(ok):
        notes.append(f"{int((~ok).sum())} of {len(seam_ns)} seams match no {label} tick within "
                     f"half a period ({period / 1e6:.1f} ms); left out")
    return np.unique(best[ok]).astype(np.int64)


def leading_hold_ticks(seam_idx: np.ndarray, n_ticks: int) -> int:
    """How many leading ticks to drop as the executor holding still before its first chunk.

    Those zero-motion ticks would pull the interior median (and jerk statistics) towards zero.
    Keeps the two ticks before the first seam (the seam step needs them) and returns 0 when
    trimming would leave fewer than 4 ticks.
    """
    lead = int(max(seam_idx[0] - 2, 0)) if seam_idx.size else 0
    return lead if lead and n_ticks - lead >= 4 else 0
