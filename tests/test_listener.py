"""The MVN listener over real UDP on loopback: loss, duplicates, reordering, split samples,
garbage, other characters, other senders, sender restarts and counter wrap-around."""

from __future__ import annotations

import socket
import struct
import threading
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human import mxtp
from nao_imitation_env.human.listener import MvnListener, serial_diff
from nao_imitation_env.human.segments import JOINTS
from nao_imitation_env.human.source import HumanSource

WRAP = 2**32


def values(sample: int, character: int = 0):
    """Distinct, reproducible pose values for a sample number (and character)."""
    rng = np.random.default_rng([sample, character])
    quats = rng.normal(size=(23, 4))
    return (
        rng.uniform(-1, 2, (23, 3)),
        quats / np.linalg.norm(quats, axis=1, keepdims=True),
        rng.uniform(-2, 2, (22, 3)),
        rng.uniform(-1, 1, 3),
    )


def datagrams(sample, time_ms=None, character=0, parts="pjc", content=None) -> list[bytes]:
    """Type 02 (p), 20 (j) and 24 (c) datagrams of one sample, encoded like MVN sends them."""
    positions, quats, joints, com = values(sample, character) if content is None else content
    common = dict(
        sample_counter=sample % WRAP,
        time_code_ms=(sample * 17 if time_ms is None else time_ms) % WRAP,
        character_id=character,
    )
    out = []
    if "p" in parts:
        out.append(mxtp.encode(mxtp.PoseQuaternion(np.arange(1, 24), positions, quats), **common))
    if "j" in parts:
        out.append(mxtp.encode(mxtp.JointAngles.from_body(joints), **common))
    if "c" in parts:
        out.append(mxtp.encode(mxtp.CenterOfMass(com), **common))
    return out


def assert_frame_is(frame, sample, character=0, joints_of=None, com_of=None):
    """``frame`` carries the pose of ``sample`` (and joints / CoM of the given samples)."""
    positions, quats, _, _ = values(sample, character)
    assert frame.sample == sample % WRAP
    np.testing.assert_array_equal(frame.positions_world_m, positions.astype(np.float32))
    np.testing.assert_array_equal(frame.orientations_wxyz, quats.astype(np.float32))
    if joints_of is not None:
        joints = values(joints_of, character)[2]
        np.testing.assert_allclose(frame.joint_angles_rad, joints, rtol=1e-6, atol=1e-7)
    if com_of is not None:
        np.testing.assert_array_equal(frame.com_world_m, values(com_of, character)[3].astype("f4"))


class Sender:
    """A plain UDP socket on loopback that counts what it sent."""

    def __init__(self, port: int, host: str = "127.0.0.1"):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.target = ("127.0.0.1", port)
        self.sent = 0

    def send(self, *packets: bytes) -> None:
        for packet in packets:
            self.sock.sendto(packet, self.target)
            self.sent += 1

    def close(self) -> None:
        self.sock.close()


def wait_until(predicate, what: str, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        time.sleep(0.002)


def delivered(listener: MvnListener, sender: Sender, total: int | None = None) -> None:
    """Wait until the listener has taken in every datagram sent so far."""
    total = sender.sent if total is None else total
    wait_until(lambda: listener.stats().datagrams >= total, f"{total} datagrams")


@pytest.fixture
def stream():
    """(listener, sender, published pose sample numbers in publication order)."""
    published: list[int] = []

    def record(sample):
        if not published or published[-1] != sample.frame.sample:
            published.append(sample.frame.sample)

    listener = MvnListener(port=0, on_sample=record)
    sender = Sender(listener.port)
    yield listener, sender, published
    sender.close()
    listener.close()


def test_pose_is_merged_with_the_newest_joint_angles_and_com(stream):
    listener, sender, _ = stream
    assert listener.latest() is None and isinstance(listener, HumanSource)
    sender.send(*datagrams(0, parts="p"))
    frame = listener.wait_for_frame(timeout_s=5)
    assert frame is not None and frame.joint_angles_rad is None and frame.com_world_m is None
    assert_frame_is(frame, 0)
    assert frame.time_s == 0.0
    sender.send(*datagrams(0, parts="jc"))
    sample = listener.wait_for_sample(timeout_s=5, complete=True)
    assert_frame_is(sample.frame, 0, joints_of=0, com_of=0)
    sender.send(*datagrams(1, parts="p"))  # no joint angles yet for 1: those of 0 stay
    frame = listener.wait_for_frame(after_sample=0, timeout_s=5)
    assert_frame_is(frame, 1, joints_of=0, com_of=0)
    assert frame.time_s == pytest.approx(0.017)
    assert listener.latest(now_s=123.0) is frame  # HumanSource: the newest, whatever the time
    assert not frame.positions_world_m.flags.writeable  # consumers cannot corrupt the slot


def test_loss_duplicates_and_reordering_never_go_backwards(stream):
    listener, sender, published = stream
    for sample in (0, 1, 2):
        sender.send(*datagrams(sample))
    sender.send(*datagrams(4))  # 3 is late
    sender.send(*datagrams(4))  # a duplicate of every datagram of 4
    sender.send(*datagrams(3))  # arrives after 4: stale
    sender.send(*datagrams(5))
    delivered(listener, sender)
    stats = listener.stats()
    assert published == [0, 1, 2, 4, 5]
    assert (stats.samples, stats.lost, stats.duplicates, stats.stale) == (5, 1, 3, 3)
    assert stats.rejected == 0 and stats.restarts == 0
    assert_frame_is(listener.latest(), 5, joints_of=5, com_of=5)


def split_pose(sample: int, sizes=(8, 8, 7), order=None) -> list[bytes]:
    """The type 02 datagram of a sample split into several, with datagram counter indices."""
    positions, quats, _, _ = values(sample)
    ids = np.arange(1, 24)
    bounds = np.cumsum((0,) + tuple(sizes))
    out = []
    for index, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        pose = mxtp.PoseQuaternion(ids[a:b], positions[a:b], quats[a:b])
        out.append(
            mxtp.encode(
                pose,
                sample_counter=sample,
                time_code_ms=sample * 17,
                datagram_index=index,
                is_last=index == len(sizes) - 1,
            )
        )
    return out if order is None else [out[i] for i in order]


def test_split_samples_are_reassembled_in_any_order(stream):
    listener, sender, published = stream
    a = split_pose(10, order=(2, 0, 1))
    b = split_pose(11, sizes=(12, 11))
    sender.send(
        a[0], b[0], a[1], *datagrams(10, parts="jc"), a[2], b[1], *datagrams(11, parts="jc")
    )
    delivered(listener, sender)
    assert published == [10, 11]
    assert_frame_is(listener.latest(), 11, joints_of=11, com_of=11)
    sender.send(split_pose(12)[0], split_pose(12)[0])  # 12: one part twice, never completed
    sender.send(*split_pose(13), *datagrams(13, parts="jc"))
    sender.send(split_pose(12)[1])  # too late: 13 is complete
    delivered(listener, sender)
    stats = listener.stats()
    assert published == [10, 11, 13]
    assert (stats.incomplete, stats.duplicates, stats.stale, stats.lost) == (1, 1, 1, 1)
    assert_frame_is(listener.latest(), 13, joints_of=13, com_of=13)


def test_garbage_is_counted_and_the_stream_goes_on(stream):
    listener, sender, published = stream
    good = datagrams(0, parts="p")[0]
    nan_pose = bytearray(good)
    nan_pose[24 + 4 : 24 + 8] = struct.pack(">f", float("nan"))
    garbage = [
        b"",
        b"hello world",
        good[:-5],  # truncated
        b"XXXX" + good[4:],  # bad magic
        good[:22] + b"\x00\x01" + good[24:],  # payload size field wrong
        np.random.default_rng(1).bytes(700),
        bytes(nan_pose),
    ]
    ignored = [
        struct.pack(">6sIBBIBBBBHH", b"MXTP13", 0, 0x80, 1, 0, 0, 23, 0, 0, 0, 5) + b"12345",
        struct.pack(">6sIBBIBBBBHH", b"MXTP25", 0, 0x80, 1, 0, 0, 23, 0, 0, 0, 12)
        + b"00:00:00.000",
    ]
    sender.send(*garbage, *ignored, *datagrams(1))
    delivered(listener, sender)
    stats = listener.stats()
    assert (stats.rejected_malformed, stats.ignored, stats.samples) == (len(garbage), 2, 1)
    assert "non-finite float nan in item 0 (at byte offset 28)" in stats.last_error
    assert published == [1] and listener._thread.is_alive()


def test_other_characters_are_filtered_out():
    with MvnListener(port=0) as first, MvnListener(port=0, character_id=1) as second:
        to_first, to_second = Sender(first.port), Sender(second.port)
        for sample in range(3):
            for character in (1, 0):
                packets = datagrams(sample, character=character)
                to_first.send(*packets)
                to_second.send(*packets)
        delivered(first, to_first)
        delivered(second, to_second)
        assert_frame_is(first.latest(), 2, character=0, joints_of=2, com_of=2)
        assert_frame_is(second.latest(), 2, character=1, joints_of=2, com_of=2)
        assert first.stats().rejected_character == second.stats().rejected_character == 9
        to_first.close()
        to_second.close()


def test_wrong_sender_address_and_port_are_rejected():
    with MvnListener(port=0) as probe:
        trusted = Sender(probe.port)
    trusted_port = trusted.sock.getsockname()[1]
    by_port = MvnListener(port=0, sender=f"127.0.0.1:{trusted_port}")
    by_host = MvnListener(port=0, sender="127.0.0.1")
    try:
        for listener in (by_port, by_host):
            trusted.target = ("127.0.0.1", listener.port)
            other_port = Sender(listener.port)
            other_host = Sender(listener.port, host="127.0.0.2")  # all of 127/8 is loopback
            trusted.send(*datagrams(5))
            other_port.send(*datagrams(6, character=0))
            other_host.send(*datagrams(7))
            delivered(listener, trusted, 9)
            stats = listener.stats()
            expected = 6 if listener is by_port else 3
            assert stats.rejected_sender == expected
            assert_frame_is(listener.latest(), 5 if listener is by_port else 6, joints_of=None)
            other_port.close()
            other_host.close()
    finally:
        trusted.close()
        by_port.close()
        by_host.close()


def send_new_stream_until_accepted(listener, sender, first_sample=0, limit=60):
    """A restarted sender: samples from ``first_sample`` at about 100 Hz until accepted."""
    for sample in range(first_sample, first_sample + limit):
        sender.send(*datagrams(sample, time_ms=(sample - first_sample) * 10))
        delivered(listener, sender)
        if listener.stats().restarts:
            return sample
        time.sleep(0.01)
    pytest.fail("restart never accepted")


@pytest.mark.parametrize(
    "old_first, old_count",
    [(5000, 5), (0, 50)],  # a big backwards jump; back near 0 with the time code near 0
)
def test_sender_restart_is_accepted_after_a_short_guard(stream, old_first, old_count):
    listener, sender, published = stream
    for sample in range(old_first, old_first + old_count):
        sender.send(*datagrams(sample))
    delivered(listener, sender)
    last = send_new_stream_until_accepted(listener, sender)
    stats = listener.stats()
    assert stats.restarts == 1
    latest = listener.latest_sample()
    assert latest.stream == 1
    assert_frame_is(latest.frame, last, joints_of=last, com_of=last)
    sender.send(*datagrams(last + 1, time_ms=(last + 1) * 10))
    frame = listener.wait_for_sample(after_sample=last, timeout_s=5, complete=True).frame
    assert_frame_is(frame, last + 1, joints_of=last + 1, com_of=last + 1)
    new = published[published.index(old_first + old_count - 1) + 1 :]
    assert new == sorted(new) and new[0] <= last  # the new stream, in order, nothing old mixed in


def test_a_few_repeated_old_datagrams_do_not_reset_the_stream():
    published = []
    # a long quiet guard, so a busy test machine cannot make the burst look like a pause
    listener = MvnListener(
        port=0, restart_quiet_s=2.0, on_sample=lambda s: published.append(s.frame.sample)
    )
    sender = Sender(listener.port)
    packets = [p for sample in range(20) for p in datagrams(sample)]
    replayed = [p for sample in range(5) for p in datagrams(sample)]  # old samples again
    newer = [p for sample in range(20, 25) for p in datagrams(sample)]
    sender.send(*packets, *replayed, *newer)
    delivered(listener, sender)
    stats = listener.stats()
    assert stats.restarts == 0 and stats.stale == len(replayed)
    assert sorted(set(published)) == published[::3] == list(range(25))  # p, j, c of each
    sender.close()
    listener.close()


def test_sample_counter_wrap_around_is_just_the_next_sample(stream):
    listener, sender, published = stream
    samples = [WRAP - 3, WRAP - 2, WRAP - 1, WRAP, WRAP + 1, WRAP + 2]
    for sample in samples:
        sender.send(*datagrams(sample, time_ms=100_000 + sample % 1000))
    delivered(listener, sender)
    stats = listener.stats()
    assert published == [s % WRAP for s in samples]
    assert (stats.lost, stats.stale, stats.restarts, stats.samples) == (0, 0, 0, 6)
    assert_frame_is(listener.latest(), WRAP + 2, joints_of=WRAP + 2, com_of=WRAP + 2)


def test_a_sender_restarting_at_a_higher_counter_is_a_restart_not_a_loss(stream):
    listener, sender, published = stream
    for sample in (3_000_000_000, 3_000_000_001):
        sender.send(*datagrams(sample))
    delivered(listener, sender)
    last = send_new_stream_until_accepted(listener, sender, first_sample=7)  # 1.29e9 "newer"
    stats = listener.stats()
    assert published[:2] == [3_000_000_000, 3_000_000_001] and published[-1] == last
    assert (stats.restarts, stats.lost, stats.stale) == (1, 0, 0)
    assert listener.latest_sample().stream == 1
    assert_frame_is(listener.latest(), last, joints_of=last, com_of=last)


def by_hand(kind: bytes, sample: int, body: bytes, items: int, legacy: bool, fingers=0) -> bytes:
    """A datagram packed with struct from the specification's layout (not the project encoder)."""
    if legacy:
        return struct.pack(">6sIBBIB7x", kind, sample, 0x80, items, sample * 4, 0) + body
    return (
        struct.pack(
            ">6sIBBIBBBBHH", kind, sample, 0x80, items, sample * 4, 0, 23, 0, fingers, 0, len(body)
        )  # fmt: skip
        + body
    )


@pytest.mark.parametrize("legacy", [False, True])
def test_datagrams_of_a_foreign_encoder_with_fingers_and_big_extras(stream, legacy):
    """What another MVN encoder may send: 23 body + 40 finger segments in the pose (2 KB), joint
    angles with local point ids and finger joints, a 36-byte CoM, time codes, and a 6 KB
    datagram of a type this listener does not use."""
    listener, sender, published = stream
    rng = np.random.default_rng(9)
    for sample in range(3):
        positions, quats, joints, com = values(sample)
        fingers = rng.normal(size=(40, 7)).astype(np.float32)
        pose = b"".join(struct.pack(">i3f4f", k + 1, *positions[k], *quats[k]) for k in range(23))
        pose += b"".join(struct.pack(">i7f", 24 + k, *fingers[k]) for k in range(40))
        items = [
            (256 * (parent + 1) + 2, 256 * (child + 1) + 1, np.degrees(joints[index]))
            for index, (_, parent, child) in enumerate(JOINTS)
        ] + [(256 * 15 + 1, 256 * 30, (5.0, 6.0, 7.0))]
        angles = b"".join(struct.pack(">ii3f", a, b, *deg) for a, b, deg in items[::-1])
        full_com = struct.pack(">9f", *com, 0.1, 0.2, 0.3, 1.0, 2.0, 3.0)
        sender.send(
            by_hand(b"MXTP02", sample, pose, 63, legacy, fingers=40),
            by_hand(b"MXTP25", sample, b"00:00:0%d.000" % sample, 1, legacy),
            by_hand(b"MXTP20", sample, angles, len(items), legacy, fingers=40),
            by_hand(b"MXTP13", sample, bytes(6000), 1, legacy),
            by_hand(b"MXTP24", sample, full_com, 1, legacy),
        )
    delivered(listener, sender)
    stats = listener.stats()
    assert stats.bytes > 3 * 6000 and stats.rejected == 0
    assert (stats.samples, stats.ignored) == (3, 6)  # types 25 and 13 are not used
    assert published == [0, 1, 2]
    assert_frame_is(listener.latest(), 2, joints_of=2, com_of=2)
    assert listener.latest().time_s == 0.008


def test_only_the_newest_frame_is_kept_for_a_slow_consumer(stream):
    listener, sender, _ = stream
    for sample in range(100):
        sender.send(*datagrams(sample))
    delivered(listener, sender)
    assert_frame_is(listener.latest(), 99, joints_of=99, com_of=99)
    assert listener.wait_for_frame(after_sample=99, timeout_s=0.05) is None  # no backlog
    assert listener.stats().samples == 100


def test_centimetre_senders_can_be_read():
    positions, quats, joints, com = values(3)
    with MvnListener(port=0, position_unit="cm") as listener:
        sender = Sender(listener.port)
        pose = mxtp.PoseQuaternion(np.arange(1, 24), positions, quats)
        sender.send(mxtp.encode(pose, sample_counter=3, position_unit="cm"))
        frame = listener.wait_for_frame(timeout_s=5)
        np.testing.assert_allclose(frame.positions_world_m, positions, rtol=1e-6)
        sender.close()


def test_bad_addresses_and_busy_ports_give_clear_errors():
    with MvnListener(port=0) as listener:
        with pytest.raises(
            NaoImitationError, match=f"cannot listen on UDP 127.0.0.1:{listener.port}"
        ):
            MvnListener(port=listener.port)
    with pytest.raises(NaoImitationError, match="outside 0..65535"):
        MvnListener(port=70000)
    with pytest.raises(NaoImitationError, match="cannot resolve host"):
        MvnListener(bind="x" * 64 + ".example")  # a label longer than DNS allows
    with pytest.raises(NaoImitationError, match="'http' is not a number"):
        MvnListener(port=0, sender="127.0.0.1:http")


def test_close_stops_the_thread_and_frees_the_port():
    listener = MvnListener(port=0)
    port = listener.port
    assert listener.receive_buffer_bytes >= 64 * 1024
    listener.close()
    listener.close()  # idempotent
    assert not listener._thread.is_alive()
    with MvnListener(port=port) as again:
        assert again.port == port


@given(st.integers(0, WRAP - 1), st.integers(-(2**31) + 1, 2**31 - 1))
def test_serial_diff_is_the_signed_distance_modulo_2_to_32(b, d):
    assert serial_diff((b + d) % WRAP, b) == d


def test_a_waiting_consumer_takes_in_the_datagrams_itself_in_order():
    """``receive_until``: the calling thread reads and parses the datagrams while it waits (no
    hand-over from the background thread), in their order, with every datagram accounted for."""
    published: list[tuple[int, int]] = []  # (sample, thread that published it)

    def record(sample):
        if not published or published[-1][0] != sample.frame.sample:
            published.append((sample.frame.sample, threading.get_ident()))

    n = 120
    with MvnListener(port=0, on_sample=record) as listener:
        sender = Sender(listener.port)
        try:
            # Nothing arrives: it returns at until_s with nothing done.
            listener.receive_until(lambda: False, time.monotonic() + 0.05)
            assert published == []

            def send_all():
                time.sleep(0.05)
                for k in range(n):
                    sender.send(*split_pose(k), *datagrams(k, parts="jc"))
                    time.sleep(0.001)

            thread = threading.Thread(target=send_all)
            thread.start()
            done = lambda: len(published) == n  # noqa: E731
            listener.receive_until(done, time.monotonic() + 20.0)
            thread.join()
            assert done(), f"{len(published)} of {n} poses"
        finally:
            sender.close()
        samples = [s for s, _ in published]
        assert samples == list(range(n)), "taken in out of order"
        assert {t for _, t in published} == {threading.get_ident()}
        delivered(listener, sender)
        stats = listener.stats()
        assert stats.samples == n and stats.lost == 0 and stats.accounted == stats.datagrams
