"""Which pose a real-time tick waits for: every tick of a 50 Hz loop takes a pose of a 60 Hz
stream that arrives after its read, whatever the phase between the two, its work ends before the
next tick, and a pose due too late is given up on.

The ticks and the stream run on a simulated clock with fixed work times, so the schedule is
checked exactly."""

import math

import pytest

from nao_imitation_env.realtime.pose_window import CATCH_UP_S, HISTORY, PoseWindow

T = 0.020  # 50 Hz ticks
M = 0.002
READ, HANDOVER, AFTER = 0.0015, 0.0025, 0.004


def trained(read_s=READ, handover_s=HANDOVER, after_s=AFTER, period_s=T) -> PoseWindow:
    window = PoseWindow(period_s, M)
    for _ in range(HISTORY):
        window.note(read_s, handover_s, after_s)
    return window


def simulate(stream_period_s: float, phase_s: float, period_s: float = T, ticks: int = 300):
    """Ticks planned by a trained window against a stream of perfectly timed poses; per tick
    (due, read at, pose arrival, hand-over, end of work). A tick that does not wait reads at its
    due time; it takes the first pose after its read if one arrives by its window's end, else
    the newest."""
    window = trained(period_s=period_s)
    b = window.budgets
    read_work = b.read - 0.0005  # the read takes its quantile, without the slack

    def arrival(j: int) -> float:
        return phase_s + j * stream_period_s

    def newest(t: float) -> int:
        return math.floor((t - phase_s) / stream_period_s)

    now, rows = 0.0, []
    for k in range(1, ticks):
        due = k * period_s
        j = newest(now)
        plan = window.plan(due, now, (arrival(j + 1), stream_period_s))
        read_at = due if plan is None else max(now, plan.read_at_s)
        read_end = read_at + read_work + 1e-6
        j = newest(read_end) + 1
        if plan is None or arrival(j) > plan.until_s:
            j -= 1  # the newest, arrived before the read ended
        taken = max(read_end, arrival(j))
        rows.append((due, read_at, arrival(j), taken + b.handover, taken + b.after))
        now = taken + b.after
    return rows


@pytest.mark.parametrize("stream_hz", [60.0, 59.0, 61.0])
@pytest.mark.parametrize("phase_ms", [0.0, 1.3, 4.9, 8.1, 12.7, 16.0])
def test_at_50_hz_every_tick_takes_a_pose_of_a_60_hz_stream_after_its_read(stream_hz, phase_ms):
    rows = simulate(1.0 / stream_hz, phase_ms / 1e3)
    poses = [pose for _, _, pose, _, _ in rows]
    assert len(set(poses)) == len(poses)  # one new pose per tick
    for due, read_at, pose, handover, end in rows[3:]:
        assert pose >= read_at + READ - 0.0005  # fresh: only the controller after it
        assert handover - pose == pytest.approx(HANDOVER)
        assert end <= due + T - M + 1e-9  # the tick's work ends before the next one is due
        assert handover >= due - 0.0045  # about at its due time, never a period early


def test_at_50_hz_with_a_240_hz_stream_the_first_pose_after_the_due_time_less_the_handover():
    window = trained()
    due = 10.0
    plan = window.plan(due, due - 0.010, (due - 0.0049, 1 / 240))
    # Poses at due - 4.9 ms + j 4.17 ms; the first at or after due - 2.5 ms: due - 0.73 ms.
    target = due - 0.0049 + 1 / 240
    assert plan.read_at_s == pytest.approx(target - READ - 0.0005)
    assert plan.until_s == pytest.approx(due + T - AFTER - M)
    # Planned late (the previous tick ran long), the target leaves room for the read.
    plan = window.plan(due, due + 0.001, (due - 0.0049, 1 / 240))
    assert plan.read_at_s == pytest.approx(due - 0.0049 + 2 / 240 - READ - 0.0005)


def test_at_100_hz_a_tick_whose_window_holds_no_pose_does_not_wait():
    rows = simulate(1.0 / 60.0, 0.0031, period_s=0.010)
    waited = [read_at < due or read_at > due + 1e-9 for due, read_at, *_ in rows]
    assert 0.3 < sum(waited) / len(waited) < 0.8  # about 6 of 10 ticks have a pose to take
    for (due, read_at, pose, _, end), w in zip(rows, waited, strict=True):
        if w:  # the pose arrived after the read began (at worst during it)
            assert pose >= read_at
        assert end <= due + 0.010 - M + 1e-9


def test_no_plan_without_a_stream_for_a_late_tick_or_when_the_window_is_gone():
    window = trained()
    due = 10.0
    assert window.plan(due, due, None) is None  # a silent stream, a take
    late = due + CATCH_UP_S + 1e-6
    assert window.plan(due, late, (late + 0.001, 1 / 60)) is None
    slow = trained(after_s=0.019)  # the window ends before the tick could start
    assert slow.plan(due, due + 0.0015, (due + 0.0016, 1 / 60)) is None
    # Nothing expected in the window: the next pose is expected after it ends.
    assert window.plan(due, due - 0.008, (due + 0.0145, 1 / 15)) is None


def test_the_newest_pose_arrived_in_the_window_is_taken_at_once_when_no_later_one_fits():
    window = trained()
    due = 10.0
    opens = due - AFTER - M
    now = opens + 0.001
    plan = window.plan(due, now, (opens + 0.0005 + 0.025, 0.025))  # 40 Hz: the next is too late
    assert plan.read_at_s == pytest.approx(now)
    assert window.plan(due, now, (opens - 0.0005 + 0.025, 0.025)) is None  # that one was earlier


def test_the_spare_work_ends_before_the_earliest_read_of_the_next_tick():
    window = trained()
    due = 10.0
    earliest = min(
        window.plan(due, due - 0.015, (due - 0.015 + s, 1 / 60)).read_at_s
        for s in (0.0001 * i for i in range(170))
    )
    assert window.spare_until_s(due) == pytest.approx(earliest, abs=2e-4)


def test_budgets_follow_the_controller_ticks_only_and_a_margin_of_a_period_is_refused():
    window = PoseWindow(T, M)
    assert (window.budgets.handover, window.budgets.after) == (T / 4, T / 2)
    for _ in range(HISTORY):
        window.note(0.001, None, None)  # standby ticks: a quick stand return, no controller
    assert window.budgets.read == pytest.approx(0.0015)
    assert window.budgets.after == T / 2
    window.note(0.001, 0.002, 0.006)
    assert (window.budgets.handover, window.budgets.after) == pytest.approx((0.002, 0.006))
    with pytest.raises(ValueError, match="margin_s"):
        PoseWindow(T, T)
