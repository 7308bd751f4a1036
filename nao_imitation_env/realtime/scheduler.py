"""A fixed-rate tick scheduler on the monotonic clock.

Tick ``k`` is due at ``t_0 + k T``. :meth:`FixedRateScheduler.advance` moves to the next due time
and returns it; :meth:`FixedRateScheduler.wait` also sleeps until then. A tick that could only
start more than one period after its due time is a *deadline miss*: it is counted, and the
schedule carries on from the next period boundary after now (the missed slots are skipped, so
late ticks never run back to back to catch up).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class FixedRateScheduler:
    """Ticks of period ``period_s`` on ``clock`` (seconds, monotonic).

    Attributes:
        deadline_misses: ticks that started more than one period late.
        skipped_periods: period slots skipped after those misses.
        ticks: ticks started.
    """

    def __init__(
        self,
        period_s: float,
        clock: Callable[[], float] = time.monotonic,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.period_s = float(period_s)
        self._clock = clock
        self._sleep = sleep
        self._t0: float | None = None
        self._k = 0
        self.ticks = 0
        self.deadline_misses = 0
        self.skipped_periods = 0
        #: How late the last tick started after its due time, s.
        self.last_lateness_s = 0.0

    def start(self) -> float:
        """Make now the due time of tick 0 and return it."""
        self._t0 = self._clock()
        self._k = 0
        self.ticks = 1
        self.last_lateness_s = 0.0
        return self._t0

    def wait(self) -> float:
        """Sleep until the next tick is due; returns its due time (clock seconds)."""
        due = self.advance()
        self.sleep_until(due)
        self.last_lateness_s = max(0.0, self._clock() - due)
        return due

    def sleep_until(self, t_s: float) -> None:
        """Sleep until the clock reads ``t_s`` (at once if it is past)."""
        while (left := t_s - self._clock()) > 0.0:
            self._sleep(left)

    def advance(self) -> float:
        """The next tick's due time (clock seconds), without sleeping; counts a deadline miss and
        skips the missed slots if now is more than a period past it."""
        if self._t0 is None:
            return self.start()
        self._k += 1
        due = self._t0 + self._k * self.period_s
        now = self._clock()
        if now - due > self.period_s:
            self.deadline_misses += 1
            k = math.ceil((now - self._t0) / self.period_s)
            self.skipped_periods += k - self._k
            self._k = k
            due = self._t0 + k * self.period_s
        self.ticks += 1
        return due
