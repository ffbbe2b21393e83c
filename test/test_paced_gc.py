"""The executor node's paced garbage collection (hermite_vla_ros/nodes/paced_gc.py): the
automatic collection is off while a collector lives, ``step`` runs CPython's own collections
when they are due (and only then), cyclic garbage is reclaimed by them, and the automatic
collection comes back once the last collector is closed."""
from __future__ import annotations

import gc
import weakref

import pytest

from hermite_vla_ros.nodes.paced_gc import PacedCollector


YOUNG = 20_000  # far above what threads left by earlier tests allocate between two lines


class _Cyclic:
    def __init__(self) -> None:
        self.me = self


@pytest.fixture
def small_thresholds():
    old, enabled = gc.get_threshold(), gc.isenabled()
    gc.collect()
    gc.set_threshold(YOUNG, 2, 2)
    try:
        yield
    finally:
        gc.set_threshold(*old)
        if enabled:
            gc.enable()


def _allocate(n: int) -> list:
    return [[] for _ in range(n)]  # containers the collector counts, kept alive


def test_step_collects_only_when_due_and_reclaims_cycles(small_thresholds):
    collector = PacedCollector()
    try:
        assert not gc.isenabled()
        keep = []
        while gc.get_count()[0] >= YOUNG // 2:  # start well below the threshold
            gc.collect(0)
        assert not collector.step() and collector.collections == [0, 0, 0]
        garbage = _Cyclic()
        ref = weakref.ref(garbage)
        del garbage
        keep.append(_allocate(YOUNG))  # past threshold[0]: nothing collected automatically
        assert ref() is not None and gc.get_count()[0] >= YOUNG
        assert collector.step() and collector.collections == [1, 0, 0]
        assert ref() is None  # the cycle was reclaimed by the paced collection
        for _ in range(6):  # generation 1 after 2 of generation 0, generation 2 after 2 of 1
            keep.append(_allocate(YOUNG))
            assert collector.step()
        assert collector.collections[1] >= 1 and collector.collections[2] >= 1
        assert sum(collector.collections) == 7
    finally:
        collector.close()
    assert gc.isenabled()


def test_the_last_close_gives_the_collection_back(small_thresholds):
    first, second = PacedCollector(), PacedCollector()
    first.close()
    first.close()  # twice is once
    assert not gc.isenabled()  # the second still paces it
    second.close()
    assert gc.isenabled()


def test_collection_stays_off_if_it_was_off_before(small_thresholds):
    gc.disable()
    collector = PacedCollector()
    collector.close()
    assert not gc.isenabled()
