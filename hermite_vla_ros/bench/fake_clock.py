"""Drive the executor core on a fake clock against a scripted chunk source (no ROS, no policy).

The one request -> latency -> submit -> tick loop behind the synthetic runs: the benchmark
and executor tests (:func:`hermite_vla_ros.bench.synthetic.run_stream`) and the bag
simulator (:mod:`hermite_vla_ros.analysis.sim_record`). All times are seconds in the
executor's clock.

Per tick at ``now``: every answered request whose arrival time is ``<= now`` (1 ns
tolerance) is submitted, oldest arrival first; then the executor ticks (and runs its
``after_tick``, as the node does once the command is published); a tick that asks for
a chunk sends request ``k`` (0, 1, ...) to the source, which returns the chunk conditioned on
the observation at ``now`` and its arrival time.
"""
from __future__ import annotations

import heapq
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hermite_vla_ros.executor.core import ChunkExecutor
from hermite_vla_ros.executor.types import SubmitResult, TickCommand
from vla_contracts.poses import Pose

ARRIVAL_TOL_S = 1e-9
"""A chunk arriving this little after a tick (s, float noise) is submitted at that tick;
not with ``submit_at_arrival``, where a chunk is submitted at its own arrival time and so
only once that time has come."""


class ChunkSource(Protocol):
    """Answers the executor's requests (a policy stand-in)."""

    def answer(self, k: int, stamp: float) -> tuple[float, np.ndarray]:
        """Request number ``k`` sent at ``stamp`` (s): (arrival time s, chunk T x D)."""
        ...


@dataclass
class Submitted:
    """One chunk handed to :meth:`ChunkExecutor.submit`.

    Attributes:
        stamp: observation stamp (= request time, s).
        arrival: arrival time (s).
        chunk: the chunk (T, D).
        result: what ``submit`` answered.
        seconds: wall-clock compute time of the ``submit`` call (s).
        cpu_seconds: the calling thread's CPU time in it (s; without the time the thread
            waited for a core, which dominates wall-clock tails on a loaded machine).
    """

    stamp: float
    arrival: float
    chunk: np.ndarray
    result: SubmitResult
    seconds: float
    cpu_seconds: float = 0.0


@dataclass
class Tick:
    """One control tick: time ``now`` (s), the command, the wall-clock compute time of
    ``tick`` (s), the chunks submitted just before it, the thread CPU time of ``tick`` (s),
    and the wall-clock time of the ``after_tick`` that followed it (s)."""

    now: float
    cmd: TickCommand
    seconds: float
    submitted: list[Submitted] = field(default_factory=list)
    cpu_seconds: float = 0.0
    after_seconds: float = 0.0
    """wall-clock time of the :meth:`ChunkExecutor.after_tick` call that followed (s)"""


def fake_clock(ex: ChunkExecutor, times: Iterable[float], source: ChunkSource, *,
               measured: Callable[[], Mapping[str, Pose] | None] = lambda: None,
               max_chunks: int | None = None, submit_at_arrival: bool = False
               ) -> Iterator[Tick]:
    """Tick ``ex`` (reset and started by the caller) at ``times``, answering its requests.

    Args:
        ex: the executor.
        times: increasing tick times (s).
        source: chunk generator; called once per request, in request order.
        measured: latest measured pose per arm, read at every tick (default: none).
        max_chunks: stop answering requests after this many (watchdog scenarios).
        submit_at_arrival: submit at the chunk's own arrival time instead of the tick's
            (what a node receiving messages between ticks does).

    Yields:
        One :class:`Tick` per time, after the executor ticked.
    """
    inflight: list[tuple[float, float, int, np.ndarray]] = []  # (arrival, stamp, k, chunk)
    k = 0
    tol = 0.0 if submit_at_arrival else ARRIVAL_TOL_S
    for now in times:
        submitted = []
        while inflight and inflight[0][0] <= now + tol:
            arrival, stamp, _, chunk = heapq.heappop(inflight)
            c0, t0 = time.thread_time(), time.perf_counter()
            res = ex.submit(chunk, stamp, arrival if submit_at_arrival else now)
            t1, c1 = time.perf_counter(), time.thread_time()
            submitted.append(Submitted(stamp, arrival, chunk, res, t1 - t0, c1 - c0))
        meas = measured()
        c0, t0 = time.thread_time(), time.perf_counter()
        cmd = ex.tick(now, meas)
        t1, c1 = time.perf_counter(), time.thread_time()
        seconds, cpu = t1 - t0, c1 - c0
        t0 = time.perf_counter()
        ex.after_tick()  # what a node does once the command is published
        after = time.perf_counter() - t0
        if cmd.request_chunk and (max_chunks is None or k < max_chunks):
            arrival, chunk = source.answer(k, now)
            heapq.heappush(inflight, (arrival, now, k, chunk))
            k += 1
        yield Tick(now, cmd, seconds, submitted, cpu, after)
