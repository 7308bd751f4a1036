"""The live source over real UDP on loopback: newest pose, its arrival, the N-pose calibration,
rejected datagrams, allowed senders; and a take played against the clock."""

import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.replayer import MvnReplayer, held_then_played
from nao_imitation_env.realtime.live_source import LiveSource, TakeReplay
from nao_imitation_env.retarget.calibration import HumanCalibration


@pytest.fixture(scope="module")
def take(real_takes_dir):
    return read_mvnx(real_takes_dir / "left_arm_up.mvnx")


def wait_for(predicate, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(0.002)
    return False


def test_newest_complete_pose_with_its_arrival_time_and_the_calibration_window(take):
    frames = held_then_played(take, 1.5)
    source = LiveSource("127.0.0.1", 0, calibration_s=0.3)
    sender = MvnReplayer("127.0.0.1", source.address[1])
    try:
        assert source.poll(time.monotonic()) is None and source.calibration() is None
        before = time.monotonic()
        for k in range(5):
            sender.send_frame(frames[k], k)
        assert wait_for(lambda: (p := source.poll(0.0)) is not None and p.frame.sample == 4)
        pose = source.poll(time.monotonic())
        assert before <= pose.arrival_s <= time.monotonic()
        assert pose.frame.joint_angles_rad is not None and pose.frame.com_world_m is not None
        assert source.calibration() is None  # the N-pose window is not over yet
        time.sleep(0.35)
        sender.send_frame(frames[5], 5)  # the first pose after the window closes it
        assert wait_for(lambda: source.calibration() is not None)
        expected = HumanCalibration.from_frames([take.frame(0)])
        got = source.calibration()
        assert got.pelvis_height_m == pytest.approx(expected.pelvis_height_m, abs=1e-6)
        np.testing.assert_allclose(got.heading_world, expected.heading_world, atol=1e-6)
    finally:
        sender.close()
        source.close()


def test_a_pose_without_joint_angles_is_taken_once_superseded(take):
    source = LiveSource("127.0.0.1", 0)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sender = MvnReplayer("127.0.0.1", source.address[1])
    try:
        f = take.frame(0)
        for k in range(3):
            pose_only = sender.datagrams(f, k, 10 * k)[0]  # type 02 alone
            sock.sendto(pose_only, source.address)
        assert wait_for(lambda: (p := source.poll(0.0)) is not None and p.frame.sample == 1)
        time.sleep(0.05)
        assert source.poll(0.0).frame.sample == 1  # sample 2 may still get its parts
    finally:
        sock.close()
        sender.close()
        source.close()


def test_garbage_and_truncated_datagrams_are_counted_and_ignored(take):
    source = LiveSource("127.0.0.1", 0)
    sender = MvnReplayer("127.0.0.1", source.address[1])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        good = sender.datagrams(take.frame(3), 3, 50)
        bad = [b"hello", good[0][:30], b"MXTP02" + b"\xff" * 40, good[1][:-7]]
        for packet in [bad[0], good[0], bad[1], good[1], bad[2], good[2], bad[3]]:
            sock.sendto(packet, source.address)
        assert wait_for(lambda: source.stats().datagrams == 7)
        assert source.datagrams_rejected == 4
        pose = source.poll(0.0)
        assert pose is not None and pose.frame.sample == 3
        np.testing.assert_allclose(
            pose.frame.positions_world_m, take.frame(3).positions_world_m, atol=1e-6
        )
    finally:
        sock.close()
        sender.close()
        source.close()


def test_only_allowed_senders_drive_the_source(take):
    source = LiveSource("127.0.0.1", 0, senders=["127.0.0.2", "127.0.0.3"])
    socks = {}
    try:
        packets = MvnReplayer("127.0.0.1", source.address[1])
        for host in ("127.0.0.1", "127.0.0.2", "127.0.0.3"):
            socks[host] = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            socks[host].bind((host, 0))
        for k, host in enumerate(("127.0.0.2", "127.0.0.1", "127.0.0.3", "127.0.0.1")):
            for packet in packets.datagrams(take.frame(k), k, 10 * k):
                socks[host].sendto(packet, source.address)
        assert wait_for(lambda: source.stats().datagrams == 12)
        assert source.stats().rejected_sender == 6
        assert source.poll(0.0).frame.sample == 2
        packets.close()
    finally:
        for s in socks.values():
            s.close()
        source.close()


def test_a_take_replay_holds_the_first_frame_then_plays_and_ends(take):
    replay = TakeReplay(take, speed=2.0, hold_s=1.0, period_s=0.02)
    t = 50.0
    first = replay.poll(t)
    held = replay.poll(t + 0.5)
    assert held.frame.sample != first.frame.sample  # a new frame each tick, as a stream
    np.testing.assert_array_equal(held.frame.positions_world_m, take.frame(0).positions_world_m)
    assert not replay.finished(t + 1.0 + take.duration_s / 2.0 - 0.01)
    middle = replay.poll(t + 1.0 + 1.0)  # 1 s at 2x: take time 2 s
    np.testing.assert_allclose(
        middle.frame.positions_world_m, take.frame_at(take.start_s + 2.0).positions_world_m
    )
    assert replay.finished(t + 1.0 + take.duration_s / 2.0)
    assert replay.calibration() is not None


def test_a_window_that_shows_no_standing_person_is_reported_and_the_next_one_is_tried(take):
    import dataclasses

    source = LiveSource("127.0.0.1", 0, calibration_s=0.2)
    sender = MvnReplayer("127.0.0.1", source.address[1])
    first = take.frame(0)
    heap = dataclasses.replace(first, positions_world_m=np.zeros_like(first.positions_world_m))
    try:
        for k, frame in enumerate([heap, heap]):
            sender.send_frame(frame, k)
        time.sleep(0.25)
        sender.send_frame(heap, 2)  # closes the first window: nobody stands there
        assert wait_for(lambda: source.calibration_problem is not None or source.calibration())
        assert source.calibration() is None
        assert "hip joints" in source.calibration_problem
        for k in range(3, 6):
            sender.send_frame(first, k)
        time.sleep(0.25)
        sender.send_frame(first, 6)
        assert wait_for(lambda: source.calibration() is not None)
        assert source.calibration_problem is None
    finally:
        sender.close()
        source.close()


def test_the_stream_forecasts_its_next_pose_and_a_wait_ends_at_a_pose_or_at_its_bound(take):
    frames = held_then_played(take, 1.0)
    source = LiveSource("127.0.0.1", 0)
    sender = MvnReplayer("127.0.0.1", source.address[1])
    rate_hz = 100.0
    try:
        assert source.forecast(time.monotonic()) is None  # nothing known yet
        start = time.monotonic()
        for k in range(12):  # paced from the start, as the replayer paces a take
            time.sleep(max(0.0, start + k / rate_hz - time.monotonic()))
            sender.send_frame(frames[k], k)
        assert wait_for(lambda: source.poll(0.0).frame.sample == 11)
        last = source.poll(0.0)
        expected_s, period_s = source.forecast(last.arrival_s + 0.002)
        assert period_s == pytest.approx(1 / rate_hz, rel=0.5)
        assert expected_s == pytest.approx(last.arrival_s + period_s)

        # A pose that arrives while the loop waits ends the wait: it is the newer one.
        threading.Timer(0.05, sender.send_frame, (frames[12], 12)).start()
        asked = time.monotonic()
        pose = source.wait_for_pose(asked, asked + 5.0)
        assert pose.frame.sample == 12 and pose.arrival_s > asked
        # A silent stream: the wait ends at its bound with the pose there was; two periods
        # after the last pose the stream forecasts nothing (a loop would not wait).
        asked = time.monotonic()
        assert source.wait_for_pose(asked, asked + 0.1) is pose
        assert time.monotonic() >= asked + 0.1
        assert source.forecast(pose.arrival_s + 2.1 * period_s) is None
    finally:
        sender.close()
        source.close()


def test_a_take_replay_is_never_waited_for(take):
    replay = TakeReplay(take, hold_s=0.0)
    assert replay.forecast(0.0) is None
    assert replay.wait_for_pose(0.0, 5.0).arrival_s == 5.0  # the pose at the bound, at once


def test_a_take_replay_announces_the_takes_next_lift_and_a_live_stream_none():
    from nao_imitation_env.balance.phase import SupportPhase
    from nao_imitation_env.control.weight_shift import LiftPreview

    knee = read_mvnx(Path(__file__).resolve().parents[1] / "mocap/demo/knee_raise_fast.mvnx")
    lifts = LiftPreview.of_take(knee)
    stance = next(SupportPhase(p) for p in lifts.phases if p != SupportPhase.DOUBLE)
    lift_at_s = lifts.start_s + lifts.sample_s * int(np.argmax(lifts.phases != 0))
    speed, hold_s, t = 1.0, 1.0, 20.0  # its 1 s single support: long enough to prepare
    replay = TakeReplay(knee, speed=speed, hold_s=hold_s, lifts=lifts)
    plain = TakeReplay(knee, speed=speed, hold_s=hold_s)
    replay.poll(t), plain.poll(t)
    # 0.2 s of robot time before the human lifts: announced (lead 0.4 s), not without lifts.
    before_s = t + hold_s + (lift_at_s - knee.start_s) / speed - 0.2
    assert replay.lift_ahead(before_s) == stance
    assert plain.lift_ahead(before_s) is None
    assert replay.lift_ahead(t + 0.5) is None  # holding the first frame, long before
    assert replay.lift_ahead(t + hold_s + knee.duration_s / speed) is None  # the take is over
    # The swing foot ahead, as evaluation passes it: the same as the preview's at that take time.
    lifted_s = t + hold_s + (lift_at_s - knee.start_s) / speed + 0.1  # in the single support
    expected = lifts.swing_ahead(knee.start_s + (lifted_s - t - hold_s) * speed, speed)
    got = replay.swing_ahead(lifted_s)
    assert expected is not None and got is not None and got.phase == stance
    assert np.array_equal(got.position_support_m, expected.position_support_m)
    assert plain.swing_ahead(lifted_s) is None
    assert replay.swing_ahead(t + hold_s + knee.duration_s / speed) is None
    source = LiveSource("127.0.0.1", 0)
    try:
        assert source.lift_ahead(time.monotonic()) is None
        assert source.swing_ahead(time.monotonic()) is None
    finally:
        source.close()
