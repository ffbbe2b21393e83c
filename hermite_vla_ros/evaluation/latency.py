"""Per-episode inference latency and chunk age of a stack run, read from its bag.

One source of truth that replays: everything comes from the recorded messages.

- ``latency_sim_ms``: observation -> chunk, sim time: the recorder's receive time of each
  ``/action_chunk`` minus its ``header.stamp`` (the observation stamp the policy node gives
  it). Includes the observation's age at the request, queueing, inference and any injected
  delay. The recorder's clock is ``/clock`` (sim time, one control period per tick), so each
  value is exact to about one period (33 ms at 30 Hz).
- ``latency_wall_ms``: request received -> chunk published at the policy node, wall clock
  (its ``/diagnostics`` ``e2e_ms``); ``infer_wall_ms``: the policy call alone (``infer_ms``).
- ``chunk_age_ms``: chunk age at execution, sim time: each ``/executor/seam`` stamp (the first
  tick run from a new chunk) minus the observation stamp of the newest chunk the recorder had
  received by then (the chunk the executor took over; a chunk the executor refused is not
  told apart).
- ``inject_delay_ms``: the injected delay drawn for each chunk (policy ``/diagnostics``; 0
  without injection).

Each is summarised as ``{"p50", "p99", "max", "n"}`` (ms; None when the episode has none).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from hermite_vla_ros.analysis.metrics import tail_summary
from vla_contracts import topics as T
from vla_contracts.bags.episodes import parse_episodes
from vla_contracts.bags.reader import decode_stamp
from vla_contracts.bags.source import (UNDECODABLE, ReadNotes, SkippedMessages, iter_raw,
                                       list_topics)

__all__ = ["LATENCY_KEYS", "LATENCY_UNITS", "episode_latency", "percentiles"]

POLICY_STATUS = "policy_node"
LATENCY_UNITS = {
    "latency_sim_ms": "observation stamp -> chunk received by the recorder, sim ms",
    "latency_wall_ms": "request received -> chunk published at the policy node, wall ms",
    "infer_wall_ms": "policy call, wall ms",
    "chunk_age_ms": "observation stamp -> first tick executed from the chunk, sim ms",
    "inject_delay_ms": "injected delay drawn per chunk, ms (node clock)",
}
LATENCY_KEYS = tuple(LATENCY_UNITS)


def percentiles(values) -> dict[str, float | int | None]:
    """``{"p50", "p99", "max", "n"}`` of ``values`` (ms); None entries when empty."""
    s = tail_summary([x for x in values if x is not None and np.isfinite(x)])
    if s["n"] == 0:
        return {"p50": None, "p99": None, "max": None, "n": 0}
    return {k: s[k] for k in ("p50", "p99", "max", "n")}


def _policy_values(msg) -> dict[str, str] | None:
    for st in msg.status:
        if st.name == POLICY_STATUS and st.message.startswith("chunk "):
            return {kv.key: kv.value for kv in st.values}
    return None


def _float(d: dict[str, str], key: str) -> float | None:
    try:
        return float(d[key])
    except (KeyError, ValueError):
        return None


def episode_latency(bag: str | Path, notes: ReadNotes | None = None
                    ) -> dict[int, dict[str, dict]]:
    """``/episode`` index -> ``{key: percentiles(...)}`` for every key of
    :data:`LATENCY_KEYS` (module docstring), from the bag ``bag``.

    Args:
        notes: collects what the reader recovered from a damaged bag, the messages it
            skipped because they do not decode, and ``/episode`` events that pair into no
            episode.

    Raises:
        vla_contracts.bags.source.BagError: the bag cannot be read.
    """
    notes = notes if notes is not None else ReadNotes()
    topics = list_topics(bag, notes)
    want = {T.ACTION_CHUNK, T.SEAM, T.EPISODE, T.DIAGNOSTICS} & set(topics)
    chunks: list[tuple[int, int]] = []  # (log_ns, obs stamp ns)
    seams: list[tuple[int, int]] = []  # (log_ns, stamp ns)
    events: list[tuple[int, str]] = []
    diag: list[tuple[int, dict[str, str]]] = []
    skipped = SkippedMessages()
    for raw in iter_raw(bag, want, notes):
        try:
            if raw.topic == T.ACTION_CHUNK:
                chunks.append((raw.log_ns, decode_stamp(raw.data, raw.decode)[0]))
            elif raw.topic == T.SEAM:
                seams.append((raw.log_ns, decode_stamp(raw.data, raw.decode)[0]))
            elif raw.topic == T.EPISODE:
                events.append((raw.log_ns, str(raw.decode(raw.data).data)))
            elif raw.topic == T.DIAGNOSTICS:
                vals = _policy_values(raw.decode(raw.data))
                if vals is not None:
                    diag.append((raw.log_ns, vals))
        except UNDECODABLE as exc:  # a damaged payload: left out, and said where
            skipped.add(raw, exc)
    skipped.note(notes)
    chunks.sort()
    seams.sort()
    events.sort(key=lambda e: e[0])
    logs = [c[0] for c in chunks] + [s[0] for s in seams] + [d[0] for d in diag]
    if not logs:
        return {}
    episodes = parse_episodes(events, min(logs), max(logs), notes.messages)
    c_log = np.array([c[0] for c in chunks], dtype=np.int64)
    c_obs = np.array([c[1] for c in chunks], dtype=np.int64)
    out: dict[int, dict[str, dict]] = {}
    for ep in episodes:
        def inside(log_ns: int) -> bool:
            return ep.start_ns <= log_ns <= ep.end_ns

        sim = [(lg - ob) * 1e-6 for lg, ob in chunks if inside(lg)]
        ages = []
        for lg, st in seams:
            if not inside(lg):
                continue
            k = int(np.searchsorted(c_log, st, side="right")) - 1  # newest chunk received by st
            if k >= 0 and inside(int(c_log[k])):
                ages.append((st - int(c_obs[k])) * 1e-6)
        vals = [v for lg, v in diag if inside(lg)]
        out[ep.index] = {
            "latency_sim_ms": percentiles(sim),
            "latency_wall_ms": percentiles([_float(v, "e2e_ms") for v in vals]),
            "infer_wall_ms": percentiles([_float(v, "infer_ms") for v in vals]),
            "chunk_age_ms": percentiles(ages),
            "inject_delay_ms": percentiles([_float(v, "inject_delay_ms") or 0.0 for v in vals]),
        }
    return out
