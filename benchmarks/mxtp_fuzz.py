"""Pieces of the MXTP fuzzer, shared by benchmarks/fuzz_mxtp.py and tests/test_fuzz_mxtp.py.

- :func:`sample_datagrams`: a real take's frame as MVN sends it (type 02 pose, possibly split
  over several datagrams, 20 joint angles, 24 CoM), with the sample counter ``s`` carrying take
  frame ``s mod T``.
- :data:`MUTATORS`: hostile datagrams made from a clean one or from nothing (random bytes, bit
  flips in the header, truncation, extension, NaN/Inf, bad segment ids, wrong counts...).
- :func:`impaired_stream`: the take's stream with loss, duplication, reordering and split samples,
  hostile datagrams mixed in. Silent value corruption (a finite float changed to another finite
  float with the header intact) is not generated: MXTP has no checksum, so no receiver can tell
  it from a real pose.
- :class:`Expected` and the checks: every published pose is exactly one of the take's decoded
  poses, and the one of its sample counter unless a hostile datagram carried that counter; the
  listener's exclusive counters add up to the datagrams it received.

Random numbers come from a seeded ``numpy.random.Generator``, so a run is reproducible.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from nao_imitation_env.human import mxtp
from nao_imitation_env.human.listener import ListenerStats, StreamSample
from nao_imitation_env.human.take import Take

BODY_IDS = np.arange(1, 24)
TRACKED = (mxtp.POSE_QUATERNION, mxtp.JOINT_ANGLES, mxtp.CENTER_OF_MASS)


def sample_datagrams(take: Take, sample: int, parts: int = 1) -> list[bytes]:
    """The datagrams of sample counter ``sample`` (take frame ``sample % T``): the pose split into
    ``parts`` datagrams of consecutive segments, then joint angles and CoM."""
    frame = take.frame(sample % take.num_frames)
    common = {"sample_counter": sample % mxtp.UINT32_MOD, "time_code_ms": (sample * 4) % 2**32}
    bounds = np.linspace(0, 23, parts + 1).round().astype(int)
    out = []
    for index, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        pose = mxtp.PoseQuaternion(
            BODY_IDS[a:b], frame.positions_world_m[a:b], frame.orientations_wxyz[a:b]
        )
        out.append(mxtp.encode(pose, datagram_index=index, is_last=index == parts - 1, **common))
    out.append(mxtp.encode(mxtp.JointAngles.from_body(frame.joint_angles_rad), **common))
    out.append(mxtp.encode(mxtp.CenterOfMass(frame.com_world_m), **common))
    return out


def _key(*arrays: np.ndarray) -> bytes:
    return b"".join(np.ascontiguousarray(a, dtype=float).tobytes() for a in arrays)


@dataclass
class Expected:
    """The take's poses as a receiver decodes them (float32 on the wire), per take frame."""

    poses: list[bytes]
    joint_angles: list[bytes]
    coms: list[bytes]
    pose_set: set[bytes] = field(init=False)
    joint_set: set[bytes] = field(init=False)
    com_set: set[bytes] = field(init=False)

    def __post_init__(self) -> None:
        self.pose_set, self.joint_set, self.com_set = (
            set(self.poses),
            set(self.joint_angles),
            set(self.coms),
        )

    @classmethod
    def of(cls, take: Take) -> Expected:
        poses, joints, coms = [], [], []
        for i in range(take.num_frames):
            pose, ja, com = (mxtp.decode(d).message for d in sample_datagrams(take, i))
            poses.append(_key(*mxtp.body_pose(pose)))
            joints.append(_key(mxtp.body_joint_angles_rad(ja)))
            coms.append(_key(com.position_m))
        return cls(poses, joints, coms)


# ---------------------------------------------------------------------------- mutators
Mutator = Callable[[np.random.Generator, bytes], bytes]


def random_bytes(rng: np.random.Generator, _: bytes) -> bytes:
    return rng.bytes(int(rng.integers(0, 1600)))


def random_payload(rng: np.random.Generator, clean: bytes) -> bytes:
    """A plausible header (of a clean datagram) followed by random bytes; for a CoM header never
    exactly 12 or 36 bytes: any finite floats there are a valid CoM, indistinguishable from a
    real one (silent corruption, see the module docstring)."""
    size = int(rng.integers(0, 1200))
    if clean[4:6] == b"24" and size in (12, 36):
        size += 1
    return clean[:24] + rng.bytes(size)


def flip_header_bits(rng: np.random.Generator, clean: bytes) -> bytes:
    data = bytearray(clean)
    for _ in range(int(rng.integers(1, 4))):
        position = int(rng.integers(0, min(24, len(data))))
        data[position] ^= 1 << int(rng.integers(0, 8))
    return bytes(data)


def set_header_field(rng: np.random.Generator, clean: bytes) -> bytes:
    """One header field (counter, datagram counter, items, time, character, counts, size)
    set to an extreme or random value."""
    data = bytearray(clean)
    offset, size = [(6, 4), (10, 1), (11, 1), (12, 4), (16, 1), (17, 1), (18, 1), (19, 1),
                    (20, 2), (22, 2)][int(rng.integers(0, 10))]  # fmt: skip
    choice = int(rng.integers(0, 3))
    value = (0, (1 << (8 * size)) - 1, int(rng.integers(0, 1 << (8 * size))))[choice]
    data[offset : offset + size] = value.to_bytes(size, "big")
    return bytes(data)


def truncate(rng: np.random.Generator, clean: bytes) -> bytes:
    return clean[: int(rng.integers(0, len(clean)))]


def extend(rng: np.random.Generator, clean: bytes) -> bytes:
    return clean + rng.bytes(int(rng.integers(1, 64)))


def non_finite(rng: np.random.Generator, clean: bytes) -> bytes:
    """A float of the payload (never an id word) set to NaN, +Inf or -Inf."""
    data = bytearray(clean)
    words = (len(data) - 24) // 4
    if words < 1:
        return bytes(data)
    kind = data[4:6]
    ids = {b"02": 1, b"20": 2, b"01": 1, b"21": 1, b"22": 1}.get(bytes(kind), 0)
    per_item = {b"02": 8, b"20": 5, b"01": 7, b"21": 10, b"22": 11}.get(bytes(kind), words)
    word = int(rng.integers(0, words))
    if word % per_item < ids:
        word += ids - word % per_item
    if word >= words:
        return bytes(data)
    value = (float("nan"), float("inf"), -float("inf"))[int(rng.integers(0, 3))]
    data[24 + 4 * word : 28 + 4 * word] = struct.pack(">f", value)
    return bytes(data)


def bad_segment_id(rng: np.random.Generator, clean: bytes) -> bytes:
    """An id word of a pose item set out of range, or to another item's id (a duplicate)."""
    data = bytearray(clean)
    if data[4:6] != b"02" or len(data) < 24 + 32:
        return non_finite(rng, clean)
    items = (len(data) - 24) // 32
    item = int(rng.integers(0, items))
    new = (0, -1, 1000, 2**31 - 1, 256 * 5, int.from_bytes(data[24:28], "big") if item else 99)
    value = new[int(rng.integers(0, len(new)))]
    data[24 + 32 * item : 28 + 32 * item] = struct.pack(">i", value)
    return bytes(data)


def unknown_type(rng: np.random.Generator, clean: bytes) -> bytes:
    data = bytearray(clean)
    data[4:6] = b"%02d" % int(rng.choice([0, 3, 5, 12, 13, 21, 22, 25, 99]))
    return bytes(data)


def other_character(rng: np.random.Generator, clean: bytes) -> bytes:
    data = bytearray(clean)
    data[16] = int(rng.integers(1, 256))
    return bytes(data)


MUTATORS: tuple[Mutator, ...] = (
    random_bytes, random_payload, flip_header_bits, set_header_field, truncate, extend,
    non_finite, bad_segment_id, unknown_type, other_character,
)  # fmt: skip


def mutate(rng: np.random.Generator, clean: bytes) -> bytes:
    return MUTATORS[int(rng.integers(0, len(MUTATORS)))](rng, clean)


# ---------------------------------------------------------------------------- streams
@dataclass
class Impairments:
    """Probabilities per datagram (loss, duplication, reordering) or per sample (split)."""

    loss: float = 0.2
    duplicate: float = 0.05
    reorder: float = 0.1
    reorder_window: int = 8
    split: float = 0.3
    hostile: float = 0.3  # share of hostile datagrams among all sent


def impaired_stream(
    take: Take, rng: np.random.Generator, count: int, impairments: Impairments | None = None
) -> Iterator[tuple[bytes, bool]]:
    """``count`` datagrams: (bytes, hostile?). The take's samples from counter 0 upwards, with
    loss, duplication, reordering within a window and split poses; hostile ones mixed in."""
    p = impairments or Impairments()
    window: list[bytes] = []
    sent = 0
    sample = 0
    while sent < count:
        parts = int(rng.integers(2, 5)) if rng.random() < p.split else 1
        clean = sample_datagrams(take, sample, parts)
        sample += 1
        for datagram in clean:
            if rng.random() < p.hostile / (1.0 - p.hostile):
                window.append(b"H" + mutate(rng, clean[int(rng.integers(0, len(clean)))]))
            if rng.random() < p.loss:
                continue
            window.append(b"C" + datagram)
            if rng.random() < p.duplicate:
                window.append(b"C" + datagram)
        while len(window) > p.reorder_window and sent < count:
            k = int(rng.integers(0, len(window))) if rng.random() < p.reorder else 0
            item = window.pop(k)
            sent += 1
            yield item[1:], item[:1] == b"H"


# ---------------------------------------------------------------------------- checks
@dataclass
class Forged:
    """Sample counters per message type that hostile datagrams carried in a decodable form."""

    counters: dict[int, set[int]] = field(default_factory=lambda: {t: set() for t in TRACKED})

    def note(self, data: bytes) -> None:
        try:
            header = mxtp.Header.unpack(data)
        except mxtp.MxtpError:
            return
        if header.message_type in self.counters:
            self.counters[header.message_type].add(header.sample_counter)


def decode_checked(data: bytes) -> mxtp.Datagram | None:
    """``mxtp.decode``: a datagram whose arrays are finite and well-shaped, or None for an
    MxtpError. Any other exception propagates (the fuzzer's failure)."""
    try:
        datagram = mxtp.decode(data)
    except mxtp.MxtpError:
        return None
    message = datagram.message
    for name in getattr(message, "__dataclass_fields__", {}):
        value = getattr(message, name)
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert np.isfinite(value).all(), f"non-finite {name} decoded from {data[:32]!r}"
    if isinstance(message, mxtp.PoseQuaternion):
        n = datagram.header.item_count
        assert message.positions_m.shape == (n, 3) and message.orientations_wxyz.shape == (n, 4)
        assert ((message.segment_ids >= 1) & (message.segment_ids <= 255)).all()
    return datagram


def check_published(sample: StreamSample, expected: Expected, forged: Forged, frames: int) -> None:
    """The published frame is the take's pose of its counter (or, for a counter a hostile
    datagram carried, some pose of the take), and so are its joint angles and CoM."""
    frame = sample.frame
    pose = _key(frame.positions_world_m, frame.orientations_wxyz)
    counter = frame.sample
    if counter in forged.counters[mxtp.POSE_QUATERNION]:
        assert pose in expected.pose_set, f"sample {counter}: a pose that is not the take's"
    else:
        assert pose == expected.poses[counter % frames], f"sample {counter}: wrong pose"
    for value, source, kind, values, valid in (
        (frame.joint_angles_rad, sample.joint_angles_sample, mxtp.JOINT_ANGLES,
         expected.joint_angles, expected.joint_set),
        (frame.com_world_m, sample.com_sample, mxtp.CENTER_OF_MASS, expected.coms,
         expected.com_set),
    ):  # fmt: skip
        if value is None:
            continue
        key = _key(value)
        if source in forged.counters[kind]:
            assert key in valid, f"sample {counter}: type {kind:02d} values not of the take"
        else:
            assert key == values[source % frames], f"sample {counter}: wrong type {kind:02d}"


def check_accounting(stats: ListenerStats, received: int) -> None:
    """Every received datagram is in exactly one exclusive counter."""
    assert stats.datagrams == received, (stats.datagrams, received)
    assert stats.accounted == stats.datagrams, stats
    assert stats.pending >= 0 and min(stats.accepted, stats.discarded) >= 0, stats


# ---------------------------------------------------------------------------- runs
def other_type_datagrams(take: Take) -> list[bytes]:
    """Clean datagrams of the types the listener does not use (01, 21, 22, 25) and a foreign one."""
    frame = take.frame(0)
    out = []
    for kind, words in ((1, 6), (21, 9), (22, 10)):
        items = b"".join(
            struct.pack(">i", i + 1) + struct.pack(f">{words}f", *np.linspace(-1, 1, words))
            for i in range(23)
        )
        header = mxtp.Header(kind, 7, item_count=23, body_segment_count=23,
                             payload_size=len(items))  # fmt: skip
        out.append(header.pack() + items)
    text = b"00:01:02.345"
    out.append(
        mxtp.Header(25, 7, item_count=1, body_segment_count=23, payload_size=12).pack() + text
    )
    out.append(mxtp.Header(13, 7, item_count=1, legacy=True).pack() + bytes(40))
    pose = mxtp.PoseQuaternion(BODY_IDS, frame.positions_world_m, frame.orientations_wxyz)
    out.append(mxtp.encode(pose, sample_counter=7, legacy_header=True, position_unit="cm"))
    return out


@dataclass
class DecodeOutcome:
    decoded: int = 0
    rejected: int = 0


def fuzz_decoder(take: Take, seed: int, count: int) -> DecodeOutcome:
    """``count`` hostile datagrams (mutations of clean ones of every type, random bytes) through
    :func:`decode_checked`: each decodes to a sane message or raises MxtpError, nothing else."""
    rng = np.random.default_rng(seed)
    pool = [d for s in range(8) for d in sample_datagrams(take, s, 1 + s % 3)]
    pool += other_type_datagrams(take)
    outcome = DecodeOutcome()
    for _ in range(count):
        data = mutate(rng, pool[int(rng.integers(0, len(pool)))])
        if decode_checked(data) is None:
            outcome.rejected += 1
        else:
            outcome.decoded += 1
    return outcome


def fuzz_assembler(
    take: Take, seed: int, count: int, impairments: Impairments | None = None
) -> ListenerStats:
    """The impaired stream through a bare :class:`StreamAssembler` (its exceptions propagate),
    on a clock of 1/720 s per datagram; every published frame and the counters are checked."""
    from nao_imitation_env.human.listener import StreamAssembler

    rng = np.random.default_rng(seed)
    expected, forged = Expected.of(take), Forged()
    now = [0.0]
    assembler = StreamAssembler(clock=lambda: now[0])
    for data, hostile in impaired_stream(take, rng, count, impairments):
        if hostile:
            forged.note(data)
        now[0] += 1.0 / 720.0
        published = assembler.feed(data)
        if published is not None:
            check_published(published, expected, forged, take.num_frames)
    check_accounting(assembler.stats, count)
    return assembler.stats


def fuzz_listener(
    take: Take,
    seed: int,
    count: int,
    impairments: Impairments | None = None,
    burst: int = 128,
    timeout_s: float = 20.0,
) -> ListenerStats:
    """The impaired stream over UDP on loopback to a live :class:`MvnListener`, in bursts that
    the socket buffer holds (each waited for). Exceptions inside the listener thread, wrong
    published frames and counters that do not add up raise AssertionError here."""
    import socket
    import time

    from nao_imitation_env.human.listener import MvnListener

    rng = np.random.default_rng(seed)
    expected, forged = Expected.of(take), Forged()
    failures: list[str] = []

    def on_sample(sample: StreamSample) -> None:
        try:
            check_published(sample, expected, forged, take.num_frames)
        except AssertionError as exc:
            failures.append(str(exc))

    listener = MvnListener(port=0, on_sample=on_sample)
    feed = listener._assembler.feed

    def recording_feed(data: bytes):
        try:
            return feed(data)
        except Exception as exc:
            failures.append(f"listener raised {exc!r} on {data[:32]!r}")
            raise

    listener._assembler.feed = recording_feed
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = 0
    try:
        for data, hostile in impaired_stream(take, rng, count, impairments):
            if hostile:
                forged.note(data)
            sender.sendto(data, listener.address)
            sent += 1
            if sent % burst == 0 or sent == count:
                deadline = time.monotonic() + timeout_s
                while listener.stats().datagrams < sent:
                    if time.monotonic() > deadline:
                        raise AssertionError(f"listener took in {listener.stats().datagrams} "
                                             f"of {sent} datagrams")  # fmt: skip
                    time.sleep(0.0005)
                assert not failures, failures[:5]
        stats = listener.stats()
    finally:
        sender.close()
        listener.close()
    assert not failures, failures[:5]
    check_accounting(stats, sent)
    return stats
