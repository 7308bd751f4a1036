"""The replayer: MVN-like datagrams, every frame of a real take through a real listener, loops."""

from __future__ import annotations

import dataclasses
import math
import socket
import struct
import threading

import numpy as np
import pytest

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human.addresses import parse_host_port
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.listener import MvnListener
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.replayer import MvnReplayer, resampled


def synthetic_frames(n: int, rate_hz: float = 60.0) -> list[HumanFrame]:
    rng = np.random.default_rng(n)
    return [
        HumanFrame(
            time_s=i / rate_hz,
            positions_world_m=rng.uniform(-1, 2, (23, 3)),
            orientations_wxyz=rng.normal(size=(23, 4)),
            joint_angles_rad=rng.uniform(-3, 3, (22, 3)),
            com_world_m=rng.uniform(-1, 1, 3),
            sample=i,
        )
        for i in range(n)
    ]


def assert_same_frame(received: HumanFrame, sent: HumanFrame, sample: int) -> None:
    """Equal within what float32 on the wire keeps."""
    assert received.sample == sample
    assert received.time_s == round(sent.time_s * 1000) / 1000
    f32 = np.float32
    np.testing.assert_array_equal(received.positions_world_m, sent.positions_world_m.astype(f32))
    np.testing.assert_array_equal(received.orientations_wxyz, sent.orientations_wxyz.astype(f32))
    if sent.joint_angles_rad is None:
        assert received.joint_angles_rad is None
    else:  # radians -> degrees -> float32 -> radians
        np.testing.assert_allclose(
            received.joint_angles_rad, sent.joint_angles_rad, rtol=1e-6, atol=1e-7
        )
    if sent.com_world_m is None:
        assert received.com_world_m is None
    else:
        np.testing.assert_array_equal(received.com_world_m, sent.com_world_m.astype(f32))


def replay_with_ack(frames, listener: MvnListener, replayer: MvnReplayer, **play) -> dict:
    """Play, waiting after each frame until the listener has it complete; sample -> frame."""
    received = {}
    if hasattr(frames, "joint_angles"):  # a Take
        complete = frames.joint_angles is not None and frames.com is not None
    else:
        complete = all(f.joint_angles_rad is not None and f.com_world_m is not None for f in frames)

    def ack(sample: int, _frame: HumanFrame) -> None:
        got = listener.wait_for_sample(sample - 1 if sample else None, 5.0, complete=complete)
        assert got is not None, f"sample {sample} never arrived"
        received[sample] = got.frame

    replayer.play(frames, on_sample=ack, **play)
    return received


@pytest.mark.parametrize("name", ["test_mocap.mvnx", "Meri-020.mvnx"])
def test_every_frame_of_a_real_take_arrives_equal(real_takes_dir, name):
    take = read_mvnx(real_takes_dir / name)
    with MvnListener(port=0) as listener, MvnReplayer("127.0.0.1", listener.port) as replayer:
        received = replay_with_ack(take, listener, replayer, speed=50.0)
        stats = listener.stats()
    assert sorted(received) == list(range(take.num_frames))
    for i in range(take.num_frames):
        assert_same_frame(received[i], take.frame(i), i)
    assert (stats.lost, stats.duplicates, stats.stale, stats.rejected) == (0, 0, 0, 0)
    assert stats.samples == take.num_frames


def test_datagrams_are_what_mvn_analyze_sends():
    frames = synthetic_frames(3)
    frames[1] = dataclasses.replace(frames[1], time_s=0.0216)  # time code rounds to ms
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        raw.bind(("127.0.0.1", 0))
        raw.settimeout(5.0)
        with MvnReplayer("127.0.0.1", raw.getsockname()[1]) as replayer:
            stats = replayer.play(frames, speed=100.0)
        packets = [raw.recv(65535) for _ in range(9)]
    assert (stats.samples, stats.datagrams, stats.loops) == (3, 9, 1)
    for n, packet in enumerate(packets):
        fields = struct.unpack_from(">6sIBBIBBBBHH", packet)
        tag, sample, dgram, items, time_ms, char, bodies, props, fingers, _, size = fields
        kind, item_size = [(b"MXTP02", 32), (b"MXTP20", 20), (b"MXTP24", 12)][n % 3]
        assert (tag, sample, dgram, char, bodies, props, fingers) == (
            kind,
            n // 3,
            0x80,
            0,
            23,
            0,
            0,
        )
        assert time_ms == [0, 22, 33][n // 3]  # round(time_s * 1000)
        assert size == len(packet) - 24 == items * item_size
    pose, joints = packets[0], packets[1]
    assert [struct.unpack_from(">i", pose, 24 + 32 * k)[0] for k in range(23)] == list(range(1, 24))
    parent, child, *deg = struct.unpack_from(">ii3f", joints, 24 + 20 * 7)  # jRightShoulder
    assert (parent, child) == (256 * 8, 256 * 9)  # RightShoulder -> RightUpperArm, local point 0
    np.testing.assert_allclose(deg, np.degrees(frames[0].joint_angles_rad[7]), rtol=1e-6)


def test_frames_without_joint_angles_or_com_send_only_the_pose():
    frames = [
        dataclasses.replace(f, joint_angles_rad=None, com_world_m=None) for f in synthetic_frames(4)
    ]
    with MvnListener(port=0) as listener, MvnReplayer("127.0.0.1", listener.port) as replayer:
        received = replay_with_ack(frames, listener, replayer, speed=50.0)
        assert listener.stats().datagrams == 4
    for i, frame in enumerate(frames):
        assert_same_frame(received[i], frame, i)


def test_loop_keeps_counting_samples_and_restarts_time_codes():
    frames = synthetic_frames(5)
    with MvnListener(port=0) as listener, MvnReplayer("127.0.0.1", listener.port) as replayer:

        def ack_and_stop(sample: int, frame: HumanFrame) -> None:
            listener.wait_for_sample(sample - 1 if sample else None, 5.0, complete=True)
            received.append(listener.latest())
            if sample == 11:
                replayer.stop()

        received: list[HumanFrame] = []
        stats = replayer.play(frames, speed=50.0, loop=True, on_sample=ack_and_stop)
    assert (stats.samples, stats.loops) == (12, 2)
    assert [f.sample for f in received] == list(range(12))
    for n, frame in enumerate(received):
        assert_same_frame(frame, frames[n % 5], n)
    assert listener.stats().restarts == 0


def test_stop_from_another_thread_ends_a_looping_play():
    frames = synthetic_frames(3)
    with MvnListener(port=0) as listener, MvnReplayer("127.0.0.1", listener.port) as replayer:
        result = {}
        thread = threading.Thread(
            target=lambda: result.update(stats=replayer.play(frames, speed=10.0, loop=True))
        )
        thread.start()
        assert listener.wait_for_sample(5, timeout_s=5.0) is not None  # it went round twice
        replayer.stop()
        thread.join(5.0)
        assert not thread.is_alive()
    assert result["stats"].samples >= 6 and result["stats"].loops >= 2


def test_pacing_never_sends_ahead_of_the_frame_times():
    # a correctness bound, not a speed check: sends can be late, never early
    frames = synthetic_frames(7, rate_hz=50.0)  # 0.12 s of frames
    with MvnListener(port=0) as listener, MvnReplayer("127.0.0.1", listener.port) as replayer:
        stats = replayer.play(frames, speed=2.0)
    assert stats.duration_s >= 0.12 / 2.0 - 1e-3


def test_bad_targets_speeds_and_values_are_clear_errors():
    for text, words in [
        ("localhost", "expected HOST:PORT"),
        (":9763", "expected HOST:PORT"),
        ("127.0.0.1:abc", "'abc' is not a number"),
        ("127.0.0.1:0", "outside 1..65535"),
        ("127.0.0.1:65536", "outside 1..65535"),
        ("x" * 64 + ".example:9763", "cannot resolve host"),  # too long for DNS: no lookup
    ]:
        with pytest.raises(NaoImitationError, match=words):
            parse_host_port(text)
    assert parse_host_port("127.0.0.1:9763") == ("127.0.0.1", 9763)
    frames = synthetic_frames(2)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        raw.bind(("127.0.0.1", 0))
        with MvnReplayer.to(f"127.0.0.1:{raw.getsockname()[1]}") as replayer:
            for speed in (0.0, -1.0, math.nan, math.inf):
                with pytest.raises(NaoImitationError, match="speed"):
                    replayer.play(frames, speed=speed)
            bad = dataclasses.replace(frames[0], com_world_m=np.array([0.0, np.nan, 0.0]))
            with pytest.raises(NaoImitationError, match="centre of mass"):
                replayer.send_frame(bad, 0)
            early = dataclasses.replace(frames[0], time_s=-1.0)
            with pytest.raises(NaoImitationError, match="time code"):
                replayer.send_frame(early, 0)
            raw.setblocking(False)
            with pytest.raises(BlockingIOError):
                raw.recv(65535)  # nothing half-sent for the refused frames


def test_a_resampled_take_has_the_new_rate_over_the_same_span_and_passes_through_its_frames(
    real_takes_dir,
):
    take = read_mvnx(real_takes_dir / "left_arm_up.mvnx")
    fast = resampled(take, 240.0)
    assert fast.frame_rate == 240.0
    assert fast.num_frames == math.floor(take.duration_s * 240 + 1e-9) + 1
    np.testing.assert_allclose(np.diff(fast.times), 1 / 240, atol=1e-12)
    assert fast.times[0] == take.times[0] and fast.times[-1] <= take.times[-1]
    # Between two frames of the take: its interpolation; on a frame: that frame.
    for k in (0, 37, 401, fast.num_frames - 1):
        at = take.frame_at(float(fast.times[k]))
        np.testing.assert_allclose(fast.positions[k], at.positions_world_m)
        np.testing.assert_allclose(fast.orientations[k], at.orientations_wxyz)
        np.testing.assert_allclose(fast.joint_angles[k], at.joint_angles_rad)
        np.testing.assert_allclose(fast.com[k], at.com_world_m)
    np.testing.assert_allclose(fast.positions[0], take.positions[0])
    # Nothing moves faster than in the take: the hands' path is the same.
    hand = take.segment_names.index("RightHand")
    slow_path = np.linalg.norm(np.diff(take.positions[:, hand], axis=0), axis=1).sum()
    fast_path = np.linalg.norm(np.diff(fast.positions[:, hand], axis=0), axis=1).sum()
    assert fast_path == pytest.approx(slow_path, rel=0.02)
    with pytest.raises(NaoImitationError, match="frame rate"):
        resampled(take, 0.0)
