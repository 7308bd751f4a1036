"""MXTP codec: datagrams built by hand from the byte layout, round trips, and a fuzz test.

The hand-built datagrams use only ``struct`` and the layout in the MVN streaming specification
(24-byte header ``>6sIBBIBBBBHH``, big-endian items), never the project's encoder.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human import mxtp
from nao_imitation_env.human.segments import JOINTS

HEADER_FMT = ">6sIBBIBBBBHH"


def header(kind: bytes, sample=7, dgram=0x80, items=0, time_ms=1234, char=0, bodies=23,
           props=0, fingers=0, payload=None, body=b"") -> bytes:  # fmt: skip
    """A datagram: MVN 2019+ header (payload size from the body unless given) + body."""
    size = len(body) if payload is None else payload
    return struct.pack(HEADER_FMT, kind, sample, dgram, items, time_ms, char, bodies, props,
                       fingers, 0, size) + body  # fmt: skip


def legacy(kind: bytes, sample=7, dgram=0x80, items=0, time_ms=1234, char=0, body=b"") -> bytes:
    """A datagram with a pre-2019 header: bytes 17-23 all zero."""
    return struct.pack(">6sIBBIB7x", kind, sample, dgram, items, time_ms, char) + body


def pose_items(ids, positions, quats) -> bytes:
    return b"".join(
        struct.pack(">i3f4f", i, *p, *q) for i, p, q in zip(ids, positions, quats, strict=True)
    )


RNG = np.random.default_rng(3)
POSITIONS = RNG.uniform(-2, 2, (23, 3)).astype(np.float32)
QUATS = RNG.normal(size=(23, 4)).astype(np.float32)
ANGLES_DEG = RNG.uniform(-170, 170, (22, 3)).astype(np.float32)


# --------------------------------------------------------------------------- hand-built, valid
def test_type02_by_hand_shuffled_segments():
    order = RNG.permutation(23)
    body = pose_items(order + 1, POSITIONS[order], QUATS[order])
    d = mxtp.decode(header(b"MXTP02", sample=4_000_000_000, items=23, time_ms=98765, body=body))
    h = d.header
    assert (h.message_type, h.sample_counter, h.item_count, h.time_code_ms) == (
        2, 4_000_000_000, 23, 98765)  # fmt: skip
    assert (h.datagram_index, h.is_last, h.body_segment_count, h.payload_size) == (0, True, 23, 736)
    assert not h.legacy
    assert isinstance(d.message, mxtp.PoseQuaternion)
    assert d.message.segment_ids.tolist() == (order + 1).tolist()
    positions, quats = mxtp.body_pose(d.message)
    np.testing.assert_array_equal(positions, POSITIONS)  # float32 on the wire: exact
    np.testing.assert_array_equal(quats, QUATS)


def test_type02_legacy_header_in_centimetres_with_props_and_fingers():
    ids = np.arange(1, 23 + 2 + 1)  # 23 body segments and two props
    pos = np.vstack([POSITIONS, [[1, 2, 3], [4, 5, 6]]]).astype(np.float32) * 100
    quat = np.vstack([QUATS, [[1, 0, 0, 0], [0, 1, 0, 0]]]).astype(np.float32)
    data = legacy(b"MXTP02", items=25, body=pose_items(ids, pos, quat))
    d = mxtp.decode(data, position_unit="cm")
    assert d.header.legacy and d.header.payload_size == 0 and d.header.body_segment_count == 0
    positions, _ = mxtp.body_pose(d.message)
    np.testing.assert_allclose(positions, POSITIONS, rtol=1e-6)
    np.testing.assert_allclose(d.message.positions_m[23], [1.0, 2.0, 3.0], rtol=1e-6)


def test_type20_by_hand_maps_point_ids_to_the_22_joints():
    items = []
    for index, (_, parent, child) in enumerate(JOINTS):
        # local point ids as a real sender may set them: only point_id // 256 matters
        items.append((256 * (parent + 1) + 3, 256 * (child + 1) + index, ANGLES_DEG[index]))
    items.append((256 * 11 + 1, 256 * 30, (1.0, 2.0, 3.0)))  # a finger joint: ignored
    order = RNG.permutation(len(items))
    body = b"".join(struct.pack(">ii3f", p, c, *a) for p, c, a in (items[i] for i in order))
    d = mxtp.decode(header(b"MXTP20", items=len(items), fingers=40, body=body))
    assert isinstance(d.message, mxtp.JointAngles)
    angles = mxtp.body_joint_angles_rad(d.message)
    np.testing.assert_allclose(angles, np.radians(ANGLES_DEG.astype(float)), rtol=1e-12)


@pytest.mark.parametrize("size", [12, 36])
def test_type24_by_hand(size):
    values = np.arange(1, size // 4 + 1, dtype=np.float32) / 8
    d = mxtp.decode(header(b"MXTP24", items=1, body=struct.pack(f">{size // 4}f", *values)))
    com = d.message
    np.testing.assert_array_equal(com.position_m, values[:3])
    if size == 12:
        assert com.velocity_m_s is None and com.acceleration_m_s2 is None
    else:
        np.testing.assert_array_equal(com.velocity_m_s, values[3:6])
        np.testing.assert_array_equal(com.acceleration_m_s2, values[6:9])


def test_type01_euler_positions_in_centimetres():
    body = struct.pack(">i3f3f", 1, 100.0, -50.0, 25.0, 10.0, 20.0, 30.0)
    d = mxtp.decode(header(b"MXTP01", items=1, body=body))
    np.testing.assert_allclose(d.message.positions_m, [[1.0, -0.5, 0.25]])
    np.testing.assert_array_equal(d.message.rotations_deg, [[10.0, 20.0, 30.0]])


def test_type21_and_type22_by_hand():
    lin = struct.pack(">i9f", 5, *range(9)) + struct.pack(">i9f", 6, *range(9, 18))
    d = mxtp.decode(header(b"MXTP21", items=2, body=lin))
    assert d.message.segment_ids.tolist() == [5, 6]
    np.testing.assert_array_equal(d.message.velocities_m_s[1], [12, 13, 14])
    ang = struct.pack(">i4f3f3f", 23, 1, 0, 0, 0, 0.5, 0.25, 0.125, 1, 2, 3)
    d = mxtp.decode(header(b"MXTP22", items=1, body=ang))
    np.testing.assert_array_equal(d.message.orientations_wxyz, [[1, 0, 0, 0]])
    np.testing.assert_array_equal(d.message.angular_velocities, [[0.5, 0.25, 0.125]])


@pytest.mark.parametrize("prefix", [b"", struct.pack(">i", 12)])
def test_type25_time_code_both_layouts(prefix):
    d = mxtp.decode(header(b"MXTP25", items=1, body=prefix + b"01:02:03.456"))
    assert d.message == mxtp.TimeCode("01:02:03.456", ((1 * 60 + 2) * 60 + 3) * 1000 + 456)


def test_unknown_types_are_kept_by_size_or_reported_as_unknown():
    d = mxtp.decode(header(b"MXTP13", items=3, body=b"\x01" * 50))
    assert d.message == mxtp.UnknownMessage(13, b"\x01" * 50, size_known=True)
    d = mxtp.decode(legacy(b"MXTP05", items=1, body=b"\x00" * 32))
    assert d.message == mxtp.UnknownMessage(5, b"\x00" * 32, size_known=False)


# --------------------------------------------------------------------------- hand-built, malformed
POSE1 = struct.pack(">i3f4f", 1, 0.1, 0.2, 0.3, 1, 0, 0, 0)
POSE2_NAN = struct.pack(">i3f4f", 2, 0, math.nan, 0, 1, 0, 0, 0)
MALFORMED = {
    "short header": (b"MXTP02\x00\x00", 8, "shorter than the 24-byte header"),
    "bad magic": (b"MXTQ" + header(b"MXTP02", items=1, body=POSE1)[4:], 0, "not b'MXTP'"),
    "bad type digits": (header(b"MXTP0x", items=1, body=POSE1), 4, "two ASCII digits"),
    "payload size mismatch": (header(b"MXTP02", items=1, payload=31, body=POSE1), 22, "says 31"),
    "item count too high": (header(b"MXTP02", items=2, body=POSE1), 56, "truncated"),
    "item count too low": (header(b"MXTP02", items=1, body=POSE1 * 2), 56, "inconsistent"),
    "truncated item, legacy": (legacy(b"MXTP02", items=1, body=POSE1[:20]), 24, "truncated"),
    "NaN position": (
        header(b"MXTP02", items=2, body=POSE1 + POSE2_NAN),
        24 + 32 + 4 + 4, "non-finite",
    ),
    "Inf quaternion": (
        header(b"MXTP02", items=1, body=struct.pack(">i3f4f", 1, 0, 0, 0, 1, 0, 0, math.inf)),
        24 + 16 + 12, "non-finite",
    ),
    "segment id 0": (header(b"MXTP02", items=1, body=struct.pack(">i3f4f", 0, *[0.0] * 7)), 24,
                     "outside 1..23"),
    "segment id 24 with 23 bodies": (
        header(b"MXTP02", items=1, body=struct.pack(">i3f4f", 24, *[0.0] * 7)), 24, "outside"),
    "segment id 999 legacy": (
        legacy(b"MXTP02", items=1, body=struct.pack(">i3f4f", 999, *[0.0] * 7)), 24, "outside"),
    "negative point id": (header(b"MXTP20", items=1, body=struct.pack(">ii3f", 256, -5, 0, 0, 0)),
                          28, "negative point id"),
    "child segment out of range": (
        header(b"MXTP20", items=1, body=struct.pack(">ii3f", 256, 256 * 40, 0, 0, 0)), 28, "40"),
    "NaN joint angle": (
        header(b"MXTP20", items=1, body=struct.pack(">ii3f", 256, 512, 0, 0, math.nan)), 40, "non"),
    "CoM of 20 bytes": (header(b"MXTP24", items=1, body=bytes(20)), 24, "not 12 or 36"),
    "CoM with Inf": (header(b"MXTP24", items=1, body=struct.pack(">3f", 0, -math.inf, 0)), 28,
                     "non-finite"),
    "time code text": (header(b"MXTP25", items=1, body=b"1:2:3.4xxxxx"), 24, "HH:MM:SS.mmm"),
}  # fmt: skip


@pytest.mark.parametrize("name", list(MALFORMED))
def test_malformed_datagrams_name_the_problem_and_its_byte_offset(name):
    data, offset, words = MALFORMED[name]
    with pytest.raises(mxtp.MxtpError) as info:
        mxtp.decode(data)
    assert info.value.offset == offset
    assert words in str(info.value) and f"byte offset {offset}" in str(info.value)
    assert isinstance(info.value, NaoImitationError)


def test_incomplete_body_and_joints_are_errors():
    body = pose_items(range(1, 23), POSITIONS[:22], QUATS[:22])  # Pelvis..LeftFoot, no LeftToe
    d = mxtp.decode(header(b"MXTP02", items=22, body=body))
    with pytest.raises(mxtp.MxtpError, match=r"lacks body segment ids \[23\]"):
        mxtp.body_pose(d.message)
    twice = struct.pack(">ii3f", 256, 512, 0, 0, 0) * 2
    d = mxtp.decode(header(b"MXTP20", items=2, body=twice))
    with pytest.raises(mxtp.MxtpError, match="jL5S1.*twice"):
        mxtp.body_joint_angles_rad(d.message)


# --------------------------------------------------------------------------- round trips
f32 = st.floats(-1e4, 1e4, allow_nan=False, width=32)
uint32 = st.integers(0, 2**32 - 1)
header_options = st.fixed_dictionaries(
    {
        "sample_counter": uint32,
        "time_code_ms": uint32,
        "character_id": st.integers(0, 255),
        "datagram_index": st.integers(0, 127),
        "is_last": st.booleans(),
        "legacy_header": st.booleans(),
    }
)


def arrays(shape):
    return st.lists(f32, min_size=int(np.prod(shape)), max_size=int(np.prod(shape))).map(
        lambda values: np.array(values, dtype=float).reshape(shape)
    )


def check_header(h: mxtp.Header, options: dict, kind: int) -> None:
    assert h.message_type == kind and h.legacy == options["legacy_header"]
    for name in ("sample_counter", "time_code_ms", "character_id", "datagram_index", "is_last"):
        assert getattr(h, name) == options[name]


@given(positions=arrays((23, 3)), quats=arrays((23, 4)), options=header_options,
       unit=st.sampled_from(["m", "cm"]))  # fmt: skip
def test_pose_round_trip(positions, quats, options, unit):
    pose = mxtp.PoseQuaternion(np.arange(1, 24), positions, quats)
    data = mxtp.encode(pose, position_unit=unit, **options)
    d = mxtp.decode(data, position_unit=unit)
    check_header(d.header, options, mxtp.POSE_QUATERNION)
    assert len(data) == 24 + 23 * 32 and d.header.item_count == 23
    assert d.header.payload_size == (0 if options["legacy_header"] else 736)
    np.testing.assert_array_equal(d.message.segment_ids, np.arange(1, 24))
    np.testing.assert_array_equal(d.message.orientations_wxyz, quats)  # float32 values: exact
    np.testing.assert_allclose(d.message.positions_m, positions, rtol=1e-6, atol=1e-12)


@given(angles=arrays((22, 3)), options=header_options)
def test_joint_angles_round_trip_in_radians(angles, options):
    data = mxtp.encode(mxtp.JointAngles.from_body(np.radians(angles)), **options)
    d = mxtp.decode(data)
    check_header(d.header, options, mxtp.JOINT_ANGLES)
    parents = struct.unpack_from(">i", data, 24)[0]
    assert parents == 256 * 1  # jL5S1: parent Pelvis (segment 1), local point 0
    np.testing.assert_allclose(
        np.degrees(mxtp.body_joint_angles_rad(d.message)), angles, rtol=1e-6, atol=1e-9
    )


@given(values=arrays((9,)), full=st.booleans(), options=header_options)
def test_centre_of_mass_round_trip(values, full, options):
    com = mxtp.CenterOfMass(values[:3], *((values[3:6], values[6:9]) if full else ()))
    data = mxtp.encode(com, **options)
    assert len(data) == 24 + (36 if full else 12)
    d = mxtp.decode(data)
    check_header(d.header, options, mxtp.CENTER_OF_MASS)
    np.testing.assert_array_equal(d.message.position_m, values[:3])
    if full:
        np.testing.assert_array_equal(d.message.acceleration_m_s2, values[6:9])


def test_encoder_refuses_values_receivers_would_reject():
    pose = mxtp.PoseQuaternion(np.arange(1, 24), np.zeros((23, 3)), np.zeros((23, 4)))
    pose.positions_m[4, 1] = np.nan
    with pytest.raises(mxtp.MxtpError, match="positions"):
        mxtp.encode(pose, sample_counter=0)
    with pytest.raises(mxtp.MxtpError, match="overflow"):
        mxtp.encode(mxtp.CenterOfMass(np.array([1e39, 0, 0])), sample_counter=0)


# --------------------------------------------------------------------------- fuzz
def valid_datagrams() -> list[bytes]:
    pose = mxtp.PoseQuaternion(np.arange(1, 24), POSITIONS, QUATS)
    out = [mxtp.encode(pose, sample_counter=1), mxtp.encode(pose, sample_counter=1,
                                                           legacy_header=True)]  # fmt: skip
    out.append(mxtp.encode(mxtp.JointAngles.from_body(np.radians(ANGLES_DEG)), sample_counter=1))
    out.append(mxtp.encode(mxtp.CenterOfMass(np.ones(3), np.ones(3), np.ones(3)), sample_counter=1))
    out.append(header(b"MXTP21", items=1, body=struct.pack(">i9f", 5, *range(9))))
    out.append(header(b"MXTP22", items=1, body=struct.pack(">i10f", 5, *range(10))))
    out.append(header(b"MXTP25", items=1, body=b"00:00:01.000"))
    out.append(header(b"MXTP01", items=1, body=struct.pack(">i6f", 1, *range(6))))
    return out


VALID = valid_datagrams()


def decode_or_mxtp_error(data: bytes) -> None:
    try:
        d = mxtp.decode(data)
    except mxtp.MxtpError:
        return
    # whatever decodes is consistent: every float finite, sizes as the header says
    for value in vars(d.message).values():
        if isinstance(value, np.ndarray) and value.dtype.kind == "f":
            assert np.isfinite(value).all()
    if not d.header.legacy:
        assert d.header.payload_size == len(data) - 24


@pytest.mark.filterwarnings("error")  # a warning escaping the decoder counts as a failure
@settings(max_examples=400, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=200) | st.binary(min_size=24, max_size=24).map(lambda b: b"MXTP02" + b))
def test_fuzz_random_bytes_raise_only_mxtp_error(data):
    decode_or_mxtp_error(data)


#: quiet NaN, +-Inf, a signalling NaN (0x7F800001), a float32 denormal
FLOAT_SPECIALS = [struct.pack(">f", v) for v in (math.nan, math.inf, -math.inf)] + [
    bytes.fromhex("7f800001"),
    bytes.fromhex("00000001"),
]
mutation = st.tuples(st.integers(0, 10_000), st.integers(0, 255), st.sampled_from("sxtie"))


@pytest.mark.filterwarnings("error")
@settings(max_examples=600, suppress_health_check=[HealthCheck.too_slow])
@given(base=st.sampled_from(VALID), mutations=st.lists(mutation, min_size=1, max_size=6))
def test_fuzz_mutated_valid_datagrams_raise_only_mxtp_error(base, mutations):
    data = bytearray(base)
    for position, value, kind in mutations:
        i = position % (len(data) + 1)
        if kind == "s" and i < len(data):  # set a byte
            data[i] = value
        elif kind == "x" and i < len(data):  # flip bits
            data[i] ^= value or 1
        elif kind == "t":  # truncate
            del data[i:]
        elif kind == "i":  # insert
            data[i:i] = bytes([value])
        elif kind == "e":  # float specials into a 4-byte word
            word = (i // 4) * 4
            data[word : word + 4] = FLOAT_SPECIALS[value % len(FLOAT_SPECIALS)]
    decode_or_mxtp_error(bytes(data))
