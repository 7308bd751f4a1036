"""Python's cyclic garbage collection moved into the ticks' spare time.

CPython collects when allocations pass a threshold, wherever the program is: inside a controller
step, between a pose and its command (a young generation takes about 0.1 ms here, the middle one
about 1 ms, a full one tens of ms). While a :class:`SpareTimeCollector` is entered, the objects
made so far (models, solvers: they live as long as the session) are frozen out of the collector
(``gc.freeze``), automatic collection is off, and :meth:`SpareTimeCollector.collect`, called
after the tick's command has been handed over, runs the collection CPython would have run by
then: the oldest generation whose count has passed its threshold.
"""

from __future__ import annotations

import gc


class SpareTimeCollector:
    """A context manager (see the module docstring); restores collection as it was on exit."""

    def __init__(self) -> None:
        self._was_enabled = False

    def __enter__(self) -> SpareTimeCollector:
        self._was_enabled = gc.isenabled()
        gc.freeze()
        gc.disable()
        return self

    def collect(self) -> int:
        """The due collection (the generation collected, -1 for none)."""
        counts, thresholds = gc.get_count(), gc.get_threshold()
        if thresholds[0] <= 0 or counts[0] < thresholds[0]:
            return -1
        generation = 0
        while generation < 2 and counts[generation + 1] >= thresholds[generation + 1]:
            generation += 1
        gc.collect(generation)
        return generation

    def __exit__(self, *exc) -> None:
        gc.unfreeze()
        if self._was_enabled:
            gc.enable()
