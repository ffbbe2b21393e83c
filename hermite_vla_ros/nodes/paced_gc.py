"""Python's cyclic garbage collection at moments the executor node chooses.

CPython collects its youngest generation whenever 700 more container objects were made than
freed, wherever that happens: inside a control tick too, even inside the seam tick. In the
executor node at 1 kHz those collections take a large share of a period and find no garbage
(``python -m hermite_vla_ros.bench.executor_node_timer``; figures:
docs/bench/executor_node.md). A collection that lands in a tick already near its period overruns it.

:class:`PacedCollector` turns the automatic collection off and runs the same collections
(same thresholds, same generations) at the node's chosen moment: once a tick's command is
out, as that period's one piece of deferred work. Nothing else changes: objects without
cycles are freed by reference counting at once, as always; cyclic garbage waits at most until
the next tick's deferred work. The oldest generation is collected when CPython would count it
due (``threshold[2]`` collections of the middle one); objects frozen at start-up
(:func:`hermite_vla_ros.nodes.node_main.freeze_startup_objects`) stay out of it.
"""
from __future__ import annotations

import gc
import threading

_LOCK = threading.Lock()
_open = 0  # collectors not closed yet (several nodes may share a process: tests)
_enabled_before = True


class PacedCollector:
    """Automatic garbage collection off for the process while one lives; :meth:`step`
    collects what is due. :meth:`close` turns the automatic collection back on (as it was
    before the first collector) once every collector is closed."""

    def __init__(self) -> None:
        global _open, _enabled_before
        self._threshold = gc.get_threshold()
        self.collections = [0, 0, 0]
        """Collections run, per generation."""
        self._closed = False
        with _LOCK:
            if _open == 0:
                _enabled_before = gc.isenabled()
            _open += 1
            gc.disable()

    def step(self) -> bool:
        """Collect the oldest generation that is due (CPython's rule: generation 0 after
        ``threshold[0]`` net allocations, each older one after ``threshold[g]`` collections
        of the one below). Returns whether a collection ran."""
        count = gc.get_count()
        if count[0] < self._threshold[0]:
            return False
        generation = 0
        for g in (1, 2):
            if self._threshold[g] and count[g] >= self._threshold[g]:
                generation = g
        gc.collect(generation)
        self.collections[generation] += 1
        return True

    def close(self) -> None:
        """Give the collection back to CPython when no other collector is open."""
        global _open
        with _LOCK:
            if self._closed:
                return
            self._closed = True
            _open -= 1
            if _open == 0 and _enabled_before:
                gc.enable()
