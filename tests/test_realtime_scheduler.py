"""The fixed-rate scheduler: due times on a grid, late ticks counted once, no catching up.

The clock is a simulated one (sleeping advances it), so the schedule is checked exactly."""

import pytest

from nao_imitation_env.realtime.scheduler import FixedRateScheduler


class SimClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        assert s > 0.0
        self.now += s


def test_ticks_are_due_on_the_period_grid_whatever_the_work_takes():
    clock = SimClock()
    sched = FixedRateScheduler(0.02, clock, clock.sleep)
    t0 = sched.start()
    dues = []
    for work in (0.001, 0.015, 0.0, 0.019):
        clock.now += work
        dues.append(sched.wait())
    assert dues == pytest.approx([t0 + 0.02 * k for k in range(1, 5)])
    assert sched.deadline_misses == 0
    assert sched.ticks == 5


def test_a_tick_less_than_a_period_late_starts_at_once_and_is_no_miss():
    clock = SimClock()
    sched = FixedRateScheduler(0.02, clock, clock.sleep)
    t0 = sched.start()
    clock.now += 0.035  # tick 1 was due at +0.02: 15 ms late
    assert sched.wait() == pytest.approx(t0 + 0.02)
    assert clock.now == pytest.approx(t0 + 0.035)
    assert sched.deadline_misses == 0
    assert sched.last_lateness_s == pytest.approx(0.015)


def test_a_tick_over_a_period_late_is_one_miss_and_the_schedule_skips_ahead():
    clock = SimClock()
    sched = FixedRateScheduler(0.02, clock, clock.sleep)
    t0 = sched.start()
    clock.now += 0.113  # a 113 ms stall: ticks due at 20, 40, 60, 80, 100 ms are gone
    due = sched.wait()
    assert due == pytest.approx(t0 + 0.12)  # the next boundary after now, not t0 + 0.02
    assert clock.now == pytest.approx(t0 + 0.12)
    assert sched.deadline_misses == 1
    assert sched.skipped_periods == 5
    # Afterwards the grid goes on: no bunched-up ticks to catch up.
    assert sched.wait() == pytest.approx(t0 + 0.14)
    assert clock.now == pytest.approx(t0 + 0.14)
    assert sched.deadline_misses == 1


def test_advance_gives_the_due_time_without_sleeping_and_counts_a_miss_alike():
    clock = SimClock()
    sched = FixedRateScheduler(0.02, clock, clock.sleep)
    t0 = sched.start()
    clock.now += 0.005
    assert sched.advance() == pytest.approx(t0 + 0.02)
    assert clock.now == pytest.approx(t0 + 0.005)  # a tick may start its work before it is due
    sched.sleep_until(t0 + 0.012)
    assert clock.now == pytest.approx(t0 + 0.012)
    sched.sleep_until(t0 + 0.001)  # past: at once
    assert clock.now == pytest.approx(t0 + 0.012)
    clock.now = t0 + 0.065  # the tick due at +40 ms could only start at +65 ms
    assert sched.advance() == pytest.approx(t0 + 0.08)
    assert sched.deadline_misses == 1 and sched.skipped_periods == 2  # the +40 and +60 slots


def test_a_bad_period_is_refused():
    with pytest.raises(ValueError):
        FixedRateScheduler(0.0)
