"""A short run of benchmarks/fuzz_mxtp.py (20k datagrams per target), and the listener bugs it
found: parts of two samples merged into one pose, and counters that did not add up."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from nao_imitation_env.human import mxtp
from nao_imitation_env.human.listener import StreamAssembler
from nao_imitation_env.human.mvnx import read_mvnx

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import mxtp_fuzz  # noqa: E402

DATAGRAMS = 20_000


@pytest.fixture(scope="module")
def take(real_takes):
    full_body = [p for p in real_takes if "UpperBody" not in p.read_text()[:3000]]
    return read_mvnx(max(full_body or real_takes, key=lambda p: p.stat().st_size))


def test_decoder_raises_only_mxtp_error_on_mutated_and_random_datagrams(take):
    outcome = mxtp_fuzz.fuzz_decoder(take, seed=11, count=DATAGRAMS)
    assert outcome.decoded + outcome.rejected == DATAGRAMS
    assert outcome.rejected > DATAGRAMS // 3 and outcome.decoded > DATAGRAMS // 10


def test_assembler_on_an_impaired_hostile_stream(take):
    stats = mxtp_fuzz.fuzz_assembler(take, seed=12, count=DATAGRAMS)
    assert stats.samples > 500 and stats.rejected_malformed > 1000
    assert stats.duplicates > 0 and stats.incomplete > 0 and stats.ignored > 0


def test_live_listener_on_an_impaired_hostile_stream(take):
    stats = mxtp_fuzz.fuzz_listener(take, seed=13, count=DATAGRAMS)
    assert stats.samples > 200 and stats.rejected_malformed > 1000 and stats.accepted > 0


def test_the_checks_catch_a_wrong_pose_and_a_lost_datagram(take):
    """The fuzzer's checks can fail: a pose of another frame, a datagram missing from the counts."""
    expected, forged = mxtp_fuzz.Expected.of(take), mxtp_fuzz.Forged()
    assembler = StreamAssembler()
    assembler.feed(mxtp_fuzz.sample_datagrams(take, 5)[0])
    sample = assembler.latest
    mxtp_fuzz.check_published(sample, expected, forged, take.num_frames)
    wrong = assembler.feed(mxtp_fuzz.sample_datagrams(take, 7)[0][:6] + bytes([0, 0, 0, 6]) + (
        mxtp_fuzz.sample_datagrams(take, 7)[0][10:]
    ))  # fmt: skip
    with pytest.raises(AssertionError, match="sample 6: wrong pose"):
        mxtp_fuzz.check_published(wrong, expected, forged, take.num_frames)
    assembler.stats.datagrams += 1
    with pytest.raises(AssertionError):
        mxtp_fuzz.check_accounting(assembler.stats, assembler.stats.datagrams)


def test_a_part_of_another_sample_never_completes_a_split_pose(take):
    """Found by the fuzzer: a part of sample 11 relabelled with counter 10 completed sample 10
    with 11's segments. Parts of one sample must agree on the time code (and counts)."""
    assembler = StreamAssembler()
    ten = mxtp_fuzz.sample_datagrams(take, 10, parts=3)[:3]
    eleven = mxtp_fuzz.sample_datagrams(take, 11, parts=3)[:3]
    forged = bytearray(eleven[2])
    forged[6:10] = (10).to_bytes(4, "big")
    assert assembler.feed(ten[0]) is None and assembler.feed(ten[1]) is None
    assert assembler.feed(bytes(forged)) is None  # would have completed 10 with 11's segments
    assert assembler.latest is None
    assert "different time codes" in assembler.stats.last_error
    for part in eleven:
        published = assembler.feed(part)
    expected = mxtp_fuzz.Expected.of(take)
    mxtp_fuzz.check_published(published, expected, mxtp_fuzz.Forged(), take.num_frames)
    stats = assembler.stats
    assert (stats.samples, stats.discarded, stats.rejected_malformed, stats.accepted) == (
        1,
        2,
        1,
        3,
    )
    assert stats.accounted == stats.datagrams == 6


def test_every_datagram_is_in_exactly_one_counter(take):
    """accepted + discarded + pending + duplicates + stale + rejected + ignored = datagrams."""
    assembler = StreamAssembler(max_pending_samples=2)
    feed = assembler.feed
    sample = mxtp_fuzz.sample_datagrams
    for part in sample(take, 1, parts=2):
        feed(part)  # 4 accepted (2 parts, joint angles, CoM)
    feed(sample(take, 1)[0])  # duplicate of an accepted sample
    feed(sample(take, 0)[0])  # stale
    feed(sample(take, 3, parts=3)[0])  # pending
    feed(sample(take, 4, parts=3)[1])  # pending
    assert (assembler.stats.pending, assembler.stats.accepted) == (2, 4)
    feed(sample(take, 5, parts=2)[0])  # a third split sample evicts 3's part: discarded
    feed(b"junk")  # rejected
    header = mxtp.Header(21, 9, item_count=0, body_segment_count=23)
    feed(header.pack())  # ignored (type 21)
    stats = assembler.stats
    assert (stats.discarded, stats.pending, stats.duplicates, stats.stale) == (1, 2, 1, 1)
    assert (stats.rejected_malformed, stats.ignored, stats.incomplete) == (1, 1, 1)
    assert stats.accounted == stats.datagrams == 11
    np.testing.assert_array_equal(assembler.latest.frame.sample, 1)


@pytest.mark.parametrize("jump", [500, 2**20, 3_000_000_000])
def test_one_datagram_far_ahead_does_not_take_the_stream_away(take, jump):
    """Found by the fuzzer: a header bit flip that moved one pose's counter ahead was taken at
    once, and every real datagram after it was stale (up to 1000 samples, or until a restart)."""
    now = [0.0]
    assembler = StreamAssembler(clock=lambda: now[0])
    published = []

    def feed(data: bytes) -> None:
        now[0] += 1.0 / 720.0
        sample = assembler.feed(data)
        if sample is not None and (not published or published[-1] != sample.frame.sample):
            published.append(sample.frame.sample)

    for sample in range(10):
        for data in mxtp_fuzz.sample_datagrams(take, sample):
            feed(data)
    for part in mxtp_fuzz.sample_datagrams(take, 10)[:3]:
        forged = bytearray(part)
        forged[6:10] = ((10 + jump) % 2**32).to_bytes(4, "big")
        feed(bytes(forged))
    for sample in range(10, 30):
        for data in mxtp_fuzz.sample_datagrams(take, sample):
            feed(data)
    assert published == list(range(30))
    assert assembler.stats.restarts == 0 and assembler.stats.stale == 3
    assert assembler.stats.accounted == assembler.stats.datagrams
