"""Garbage collection in the ticks' spare time: off while inside, done when due, restored."""

import gc
import weakref

from nao_imitation_env.realtime.spare_gc import SpareTimeCollector


class Node:
    def __init__(self) -> None:
        self.other = self


def test_cycles_are_collected_only_when_asked_and_collection_is_restored_after():
    assert gc.isenabled()
    with SpareTimeCollector() as collector:
        assert not gc.isenabled()
        assert collector.collect() in (-1, 0)  # nothing made yet, or one young collection
        cycles = [Node() for _ in range(gc.get_threshold()[0] + 10)]
        alive = weakref.WeakSet(cycles)
        del cycles
        assert len(alive) > 0  # unreachable, but nobody collected them
        assert collector.collect() >= 0
        assert len(alive) == 0
        assert collector.collect() == -1  # not due again yet
    assert gc.isenabled() and gc.get_freeze_count() == 0
