"""When a tick waits for the stream's next pose: the plan never reaches past the period less the
work after the pose, reads the state just before the pose, and gives up on poses due too late."""

import pytest

from nao_imitation_env.realtime.pose_window import CATCH_UP_S, HISTORY, PoseWindow

T = 0.020  # 50 Hz ticks
M = 0.002


def trained(read_s: float, after_s: float) -> PoseWindow:
    window = PoseWindow(T, M)
    for _ in range(HISTORY):
        window.note(read_s, after_s)
    return window


def test_a_tick_reads_just_before_the_target_pose_and_waits_no_longer_than_its_work_allows():
    window = trained(read_s=0.0015, after_s=0.004)
    due = 10.0
    read_at, until = window.plan(due, due, (due + 0.006, 1 / 60))
    assert until == pytest.approx(due + T - 0.004 - M)
    assert read_at == pytest.approx(due + 0.006 - 0.0015 - M / 4)
    # A 240 Hz stream: the pose due within the read is not the target, the next one is.
    read_at, until = window.plan(due, due, (due + 0.001, 1 / 240))
    assert read_at == pytest.approx(due + 0.001 + 1 / 240 - 0.002)


def test_a_pose_expected_after_the_window_is_not_waited_for():
    window = trained(read_s=0.0015, after_s=0.004)
    due = 10.0
    assert window.plan(due, due, (due + 0.0145, 1 / 60)) is None
    assert window.plan(due, due, None) is None  # a silent stream, a take
    # Too close for the read: the target would be the next one, too late; the pose due
    # during the read is taken instead (the read comes first, at once).
    read_at, until = window.plan(due, due, (due + 0.0005, 1 / 60))
    assert read_at == due and due + 0.0005 < until
    # A tick that started a little late has a shorter window; one that started later than
    # CATCH_UP_S does not wait (it catches up), nor one whose window is gone.
    late = due + CATCH_UP_S - 1e-6
    assert window.plan(due, late, (late + 0.001, 1 / 60))[1] == pytest.approx(due + T - 0.004 - M)
    assert window.plan(due, late + 0.0002, (late + 0.001, 1 / 60)) is None
    short = trained(read_s=0.0015, after_s=0.0155)  # window ends 2.5 ms after the due time
    assert short.plan(due, due + 0.0015, (due + 0.0015, 1 / 60)) is not None
    assert short.plan(due, due + 0.0015, (due + 0.0026, 1 / 60)) is None


def test_the_window_shrinks_as_the_work_after_the_pose_grows():
    due = 10.0
    quick = trained(read_s=0.001, after_s=0.003).plan(due, due, (due + 0.012, 1 / 60))
    assert quick is not None and quick[1] == pytest.approx(due + T - 0.003 - M)
    slow = trained(read_s=0.001, after_s=0.010)
    assert slow.plan(due, due, (due + 0.012, 1 / 60)) is None
    assert slow.plan(due, due, (due + 0.006, 1 / 60))[1] == pytest.approx(due + T - 0.010 - M)
    # Before any tick was measured, half a period is kept for the work after the pose.
    assert PoseWindow(T, M).plan(due, due, (due + 0.001, 1 / 240))[1] == pytest.approx(
        due + T / 2 - M
    )


def test_a_margin_of_a_period_or_more_is_refused():
    with pytest.raises(ValueError, match="margin_s"):
        PoseWindow(T, T)


def test_ticks_without_a_controller_step_leave_the_work_budget_as_it_was():
    window = PoseWindow(T, M)
    for _ in range(HISTORY):
        window.note(0.001, None)  # standby ticks: a quick stand return, no controller
    assert window.budgets_s() == pytest.approx((0.001 + M / 4, T / 2))
    window.note(0.001, 0.006)
    assert window.budgets_s()[1] == pytest.approx(0.006)
