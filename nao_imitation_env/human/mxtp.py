"""Xsens MVN real-time network stream ("MXTP"): encode and decode one datagram.

A datagram is a 24-byte header (struct ``>6sIBBIBBBBHH``, big-endian) followed by a payload of
fixed-size big-endian items. Bytes 0-16 are the same in every MVN version: ``MXTP`` plus two
ASCII digits of the message type, sample counter (uint32), datagram counter (bits 0-6 index of
the datagram within its sample, bit 7 set on the last one), item count, time code (uint32 ms),
character id. MVN 2019+ adds body segment / prop / finger segment counts and the payload size in
bytes 17-23; older MVN leaves them all zero (:attr:`Header.legacy`).

Message types both encoded and decoded: 02 pose (quaternion), 20 joint angles, 24 centre of mass.
Decoded only: 01 pose (Euler), 21 linear and 22 angular segment kinematics, 25 time code. Any
other type decodes to :class:`UnknownMessage` (payload kept, skipped by the listener).

Units (the specification and Xsens' own receivers disagree, see MVN_STREAM.md): positions of
types 02, 21 and 24 are read as metres by default; pass ``position_unit="cm"`` for a sender that
follows the specification's centimetres. Type 01 positions are centimetres by default
(``euler_position_unit``). Everything decoded is returned in SI units (m) except angles that the
wire carries in degrees, which keep ``_deg`` in their names. Joint angles are ZXY Euler.

Every malformed input makes :func:`decode` raise :class:`MxtpError` (and only that), with the byte
offset of the problem. Source of the layouts: Xsens "MVN real-time network streaming protocol
specification", rev. N (2018), summarised in the project's reference notes.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import Literal

import numpy as np

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.human.segments import JOINTS, NUM_JOINTS, NUM_SEGMENTS

HEADER = struct.Struct(">6sIBBIBBBBHH")
HEADER_SIZE = HEADER.size  # 24
MAGIC = b"MXTP"
LAST_DATAGRAM_FLAG = 0x80
MAX_DATAGRAM_INDEX = 0x7F
DEFAULT_PORT = 9763
UINT32_MOD = 1 << 32

#: Message type numbers (the two ASCII digits after ``MXTP``).
POSE_EULER = 1
POSE_QUATERNION = 2
JOINT_ANGLES = 20
LINEAR_KINEMATICS = 21
ANGULAR_KINEMATICS = 22
CENTER_OF_MASS = 24
TIME_CODE = 25

#: Highest segment id accepted when a legacy header gives no counts: 23 body segments, up to 4
#: props and 40 finger segments (MVN's maximum), in that order.
LEGACY_MAX_SEGMENT_ID = NUM_SEGMENTS + 4 + 40

#: A point id is ``POINTS_PER_SEGMENT * segment id + local point id``.
POINTS_PER_SEGMENT = 256

PositionUnit = Literal["m", "cm"]
_METRES_PER_UNIT = {"m": 1.0, "cm": 0.01}

# Item layouts of the types this module encodes (big-endian).
_POSE_QUAT_ITEM = np.dtype([("id", ">i4"), ("pos", ">f4", (3,)), ("quat", ">f4", (4,))])
_JOINT_ITEM = np.dtype([("parent", ">i4"), ("child", ">i4"), ("rot", ">f4", (3,))])
_COM_SIZES = (12, 36)  # position only, or position, velocity, acceleration
_TIME_CODE_TEXT = re.compile(rb"(\d{2}):(\d{2}):(\d{2})\.(\d{3})")
_TIME_CODE_SIZE = 12


class MxtpError(NaoImitationError):
    """A datagram that is not valid MXTP. ``offset`` is the byte offset of the problem."""

    def __init__(self, message: str, offset: int | None = None):
        where = "" if offset is None else f" (at byte offset {offset})"
        super().__init__(f"bad MXTP datagram: {message}{where}")
        self.offset = offset


@dataclass(frozen=True)
class Header:
    """The 24-byte datagram header.

    Attributes:
        message_type: the two digits after ``MXTP`` as a number (2 for ``MXTP02``).
        sample_counter: uint32, +1 per sampling instant sent by the source.
        datagram_index: index 0..127 of this datagram among those of its sample.
        is_last: True on the last (or only) datagram of a sample (bit 0x80).
        item_count: number of items in this datagram.
        time_code_ms: uint32 milliseconds since the start of the recording.
        character_id: avatar id, 0 for one performer.
        body_segment_count, prop_count, finger_segment_count: MVN 2019+ counts (0 if legacy).
        reserved: the two reserved bytes 20-21 (MVN 2019+).
        payload_size: datagram length - 24 (MVN 2019+; 0 if legacy).
        legacy: bytes 17-23 are all zero (pre-2019 header: no counts, no payload size).
    """

    message_type: int
    sample_counter: int
    datagram_index: int = 0
    is_last: bool = True
    item_count: int = 0
    time_code_ms: int = 0
    character_id: int = 0
    body_segment_count: int = 0
    prop_count: int = 0
    finger_segment_count: int = 0
    reserved: int = 0
    payload_size: int = 0
    legacy: bool = False

    @property
    def segment_limit(self) -> int:
        """Highest valid segment id: the sum of the header's counts, or the legacy maximum."""
        total = self.body_segment_count + self.prop_count + self.finger_segment_count
        return total if total > 0 else LEGACY_MAX_SEGMENT_ID

    def pack(self) -> bytes:
        """The 24 header bytes (bytes 17-23 zero when ``legacy``)."""
        if not 0 <= self.message_type <= 99:
            raise ValueError(f"message type must be 0..99, got {self.message_type}")
        if not 0 <= self.datagram_index <= MAX_DATAGRAM_INDEX:
            raise ValueError(f"datagram index must be 0..127, got {self.datagram_index}")
        counter = self.datagram_index | (LAST_DATAGRAM_FLAG if self.is_last else 0)
        tail = (0, 0, 0, 0, 0) if self.legacy else (
            self.body_segment_count, self.prop_count, self.finger_segment_count,
            self.reserved, self.payload_size,
        )  # fmt: skip
        try:
            return HEADER.pack(
                b"MXTP%02d" % self.message_type, self.sample_counter, counter,
                self.item_count, self.time_code_ms, self.character_id, *tail,
            )  # fmt: skip
        except struct.error as exc:
            raise ValueError(f"header field out of range: {exc}") from None

    @classmethod
    def unpack(cls, data: bytes | bytearray | memoryview) -> Header:
        """Parse and check the header of a datagram (raises :class:`MxtpError`)."""
        size = len(data)
        if size < HEADER_SIZE:
            raise MxtpError(f"{size} bytes is shorter than the 24-byte header", size)
        (tag, sample, dgram, items, time_code, character, bodies, props, fingers, reserved,
         payload) = HEADER.unpack_from(data)  # fmt: skip
        if tag[:4] != MAGIC:
            raise MxtpError(f"starts with {bytes(tag[:4])!r}, not b'MXTP'", 0)
        digits = tag[4:6]
        if not (48 <= digits[0] <= 57 and 48 <= digits[1] <= 57):
            raise MxtpError(f"message type {bytes(digits)!r} is not two ASCII digits", 4)
        legacy = not (bodies or props or fingers or reserved or payload)
        if not legacy and payload != size - HEADER_SIZE:
            raise MxtpError(
                f"payload size field says {payload} bytes, datagram carries {size - HEADER_SIZE}",
                22,
            )
        return cls(
            message_type=int(digits),
            sample_counter=sample,
            datagram_index=dgram & MAX_DATAGRAM_INDEX,
            is_last=bool(dgram & LAST_DATAGRAM_FLAG),
            item_count=items,
            time_code_ms=time_code,
            character_id=character,
            body_segment_count=bodies,
            prop_count=props,
            finger_segment_count=fingers,
            reserved=reserved,
            payload_size=payload,
            legacy=legacy,
        )


# ---------------------------------------------------------------------------- messages
@dataclass(frozen=True, eq=False)
class PoseEuler:
    """Type 01: segment poses with Euler rotations (Y-up frame). N items.

    Attributes:
        segment_ids: (N,) int, 1-based MVN segment ids.
        positions_m: (N, 3) metres.
        rotations_deg: (N, 3) rotations about x, y, z as sent, degrees.
    """

    segment_ids: np.ndarray
    positions_m: np.ndarray
    rotations_deg: np.ndarray


@dataclass(frozen=True, eq=False)
class PoseQuaternion:
    """Type 02: segment poses in the MVN world frame (z up, right-handed). N items.

    Attributes:
        segment_ids: (N,) int, 1-based (body 1..23, then props, then fingers).
        positions_m: (N, 3) segment origins, metres.
        orientations_wxyz: (N, 4) quaternions (w, x, y, z), segment to world.
    """

    segment_ids: np.ndarray
    positions_m: np.ndarray
    orientations_wxyz: np.ndarray


@dataclass(frozen=True, eq=False)
class JointAngles:
    """Type 20: joint angles (z up). N items.

    Attributes:
        parent_point_ids: (N,) int, ``256 * parent segment id + local point id``.
        child_point_ids: (N,) int, likewise for the child segment.
        angles_deg: (N, 3) ZXY Euler angles of the child relative to the parent, degrees.
    """

    parent_point_ids: np.ndarray
    child_point_ids: np.ndarray
    angles_deg: np.ndarray

    @classmethod
    def from_body(cls, joint_angles_rad: np.ndarray) -> JointAngles:
        """The 22 MVN joints from (22, 3) ZXY angles in radians.

        Point ids are ``256 * segment id + 0``: MVN's local point ids of the joint points are
        not published, and receivers (Xsens' included) use only ``point_id // 256``.
        """
        angles = np.asarray(joint_angles_rad, dtype=float)
        if angles.shape != (NUM_JOINTS, 3):
            raise ValueError(f"joint angles must be (22, 3), got {angles.shape}")
        return cls(_JOINT_PARENT_POINTS.copy(), _JOINT_CHILD_POINTS.copy(), np.degrees(angles))


@dataclass(frozen=True, eq=False)
class LinearKinematics:
    """Type 21: segment position, velocity and acceleration, world frame. N items.

    Attributes:
        segment_ids: (N,) int.
        positions_m: (N, 3) m; velocities_m_s: (N, 3) m/s; accelerations_m_s2: (N, 3) m/s^2.
    """

    segment_ids: np.ndarray
    positions_m: np.ndarray
    velocities_m_s: np.ndarray
    accelerations_m_s2: np.ndarray


@dataclass(frozen=True, eq=False)
class AngularKinematics:
    """Type 22: segment orientation, angular velocity and acceleration. N items.

    Attributes:
        segment_ids: (N,) int.
        orientations_wxyz: (N, 4) quaternions, segment to world.
        angular_velocities: (N, 3) as sent (the specification gives rad/s).
        angular_accelerations: (N, 3) as sent (rad/s^2).
    """

    segment_ids: np.ndarray
    orientations_wxyz: np.ndarray
    angular_velocities: np.ndarray
    angular_accelerations: np.ndarray


@dataclass(frozen=True, eq=False)
class CenterOfMass:
    """Type 24: the human centre of mass, world frame.

    Attributes:
        position_m: (3,) metres.
        velocity_m_s, acceleration_m_s2: (3,) if the sender sends 36 bytes, else None.
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray | None = None
    acceleration_m_s2: np.ndarray | None = None


@dataclass(frozen=True)
class TimeCode:
    """Type 25: the time code text ``HH:MM:SS.mmm`` and its value in milliseconds."""

    text: str
    time_ms: int


@dataclass(frozen=True)
class UnknownMessage:
    """A message type this module does not decode; ``payload`` is everything after the header.

    ``size_known`` is False for a legacy header (no payload size field to trust).
    """

    message_type: int
    payload: bytes
    size_known: bool


Message = (
    PoseEuler
    | PoseQuaternion
    | JointAngles
    | LinearKinematics
    | AngularKinematics
    | CenterOfMass
    | TimeCode
    | UnknownMessage
)


@dataclass(frozen=True)
class Datagram:
    """A decoded datagram."""

    header: Header
    message: Message


# ---------------------------------------------------------------------------- decoding
def _metres_per(unit: str) -> float:
    try:
        return _METRES_PER_UNIT[unit]
    except KeyError:
        raise ValueError(f"position unit must be 'm' or 'cm', got {unit!r}") from None


def _items(data, header: Header, ids: int, floats: int) -> tuple[np.ndarray, np.ndarray]:
    """The payload as ``header.item_count`` items of ``ids`` int32 then ``floats`` float32 words.

    Returns (N, ids) int64 and (N, floats) float64 arrays, after checking the payload length
    against the item count and that every float is finite.
    """
    words = ids + floats
    size = 4 * words
    count = header.item_count
    have = len(data) - HEADER_SIZE
    need = count * size
    if have < need:
        whole = have // size
        raise MxtpError(
            f"type {header.message_type:02d} with {count} items of {size} bytes needs {need} "
            f"payload bytes, has {have}: item {whole} is truncated",
            HEADER_SIZE + whole * size,
        )
    if have > need:
        raise MxtpError(
            f"type {header.message_type:02d}: {have - need} bytes after the last of {count} "
            "items (item count inconsistent with length)",
            HEADER_SIZE + need,
        )
    as_int = np.frombuffer(data, ">i4", count * words, HEADER_SIZE).reshape(count, words)
    as_float = np.frombuffer(data, ">f4", count * words, HEADER_SIZE).reshape(count, words)
    values = as_float[:, ids:]
    finite = np.isfinite(values)  # before casting: a signalling NaN would warn in the cast
    if not finite.all():
        row, col = (int(k) for k in np.argwhere(~finite)[0])
        raise MxtpError(
            f"non-finite float {float(values[row, col])} in item {row}",
            HEADER_SIZE + row * size + 4 * (ids + col),
        )
    return as_int[:, :ids].astype(np.int64), values.astype(float)


def _segment_ids(raw: np.ndarray, header: Header, item_size: int, per_point: bool) -> np.ndarray:
    """(N, k) segment ids from ids (or from point ids // 256 if ``per_point``), range checked."""
    if raw.size == 0:
        return raw
    if per_point:
        if raw.min() < 0:
            row, col = (int(k) for k in np.argwhere(raw < 0)[0])
            raise MxtpError(
                f"negative point id {raw[row, col]} in item {row}",
                HEADER_SIZE + row * item_size + 4 * col,
            )
        raw = raw // POINTS_PER_SEGMENT
    limit = header.segment_limit
    if raw.min() < 1 or raw.max() > limit:
        row, col = (int(k) for k in np.argwhere((raw < 1) | (raw > limit))[0])
        raise MxtpError(
            f"segment id {raw[row, col]} in item {row} is outside 1..{limit}",
            HEADER_SIZE + row * item_size + 4 * col,
        )
    return raw


def _decode_time_code(data, header: Header) -> TimeCode:
    payload = bytes(data[HEADER_SIZE:])
    start = HEADER_SIZE
    if (
        len(payload) == _TIME_CODE_SIZE + 4
        and int.from_bytes(payload[:4], "big") == len(payload) - 4
    ):
        payload, start = payload[4:], HEADER_SIZE + 4  # Xsens' sample code: int32 length first
    match = _TIME_CODE_TEXT.fullmatch(payload)
    if match is None:
        raise MxtpError(f"time code {payload[:16]!r} is not 'HH:MM:SS.mmm'", start)
    hours, minutes, seconds, millis = (int(g) for g in match.groups())
    if minutes > 59 or seconds > 59:
        raise MxtpError(f"time code {payload.decode()} has minutes or seconds above 59", start)
    return TimeCode(payload.decode(), ((hours * 60 + minutes) * 60 + seconds) * 1000 + millis)


def _decode_com(data, header: Header, scale: float) -> CenterOfMass:
    have = len(data) - HEADER_SIZE
    if have not in _COM_SIZES:
        raise MxtpError(f"type 24 payload is {have} bytes, not 12 or 36", HEADER_SIZE)
    values = np.frombuffer(data, dtype=">f4", count=have // 4, offset=HEADER_SIZE)
    bad = ~np.isfinite(values)
    if bad.any():
        index = int(np.flatnonzero(bad)[0])
        raise MxtpError(
            f"non-finite float {float(values[index])} in centre of mass", 24 + 4 * index
        )
    values = values.astype(float) * scale
    if have == 12:
        return CenterOfMass(values)
    return CenterOfMass(values[0:3], values[3:6], values[6:9])


def decode(
    data: bytes | bytearray | memoryview,
    *,
    position_unit: PositionUnit = "m",
    euler_position_unit: PositionUnit = "cm",
) -> Datagram:
    """Decode one datagram.

    Args:
        data: the datagram bytes (one UDP payload).
        position_unit: unit the sender uses for positions of types 02, 21, 24 (default metres,
            as Xsens' receivers read them; "cm" as the specification writes).
        euler_position_unit: unit of type 01 positions (default centimetres).

    Returns:
        The header and the message, positions converted to metres.

    Raises:
        MxtpError: anything malformed, with the byte offset (nothing else is raised for any
            input bytes; ``ValueError`` only for a bad unit argument).
    """
    scale = _metres_per(position_unit)
    header = Header.unpack(data)
    kind = header.message_type
    message: Message
    if kind == POSE_QUATERNION:  # id, position (3), quaternion (4)
        ids, f = _items(data, header, 1, 7)
        segments = _segment_ids(ids, header, 32, per_point=False)[:, 0]
        message = PoseQuaternion(segments, f[:, 0:3] * scale, f[:, 3:7])
    elif kind == JOINT_ANGLES:  # parent point id, child point id, ZXY angles (3)
        ids, f = _items(data, header, 2, 3)
        _segment_ids(ids, header, 20, per_point=True)
        message = JointAngles(ids[:, 0], ids[:, 1], f)
    elif kind == CENTER_OF_MASS:
        message = _decode_com(data, header, scale)
    elif kind == POSE_EULER:  # id, position (3), rotation (3)
        ids, f = _items(data, header, 1, 6)
        segments = _segment_ids(ids, header, 28, per_point=False)[:, 0]
        message = PoseEuler(segments, f[:, 0:3] * _metres_per(euler_position_unit), f[:, 3:6])
    elif kind == LINEAR_KINEMATICS:  # id, position, velocity, acceleration (3 each)
        ids, f = _items(data, header, 1, 9)
        segments = _segment_ids(ids, header, 40, per_point=False)[:, 0]
        message = LinearKinematics(segments, *(f[:, k : k + 3] * scale for k in (0, 3, 6)))
    elif kind == ANGULAR_KINEMATICS:  # id, quaternion (4), angular velocity, acceleration (3)
        ids, f = _items(data, header, 1, 10)
        segments = _segment_ids(ids, header, 44, per_point=False)[:, 0]
        message = AngularKinematics(segments, f[:, 0:4], f[:, 4:7], f[:, 7:10])
    elif kind == TIME_CODE:
        message = _decode_time_code(data, header)
    else:
        message = UnknownMessage(kind, bytes(data[HEADER_SIZE:]), size_known=not header.legacy)
    return Datagram(header, message)


# ---------------------------------------------------------------------------- encoding
def _finite_float32(name: str, values: np.ndarray) -> np.ndarray:
    """``values`` as float32, refusing what receivers reject (NaN, Inf, float32 overflow)."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.asarray(values, dtype=float).astype(np.float32)
    if not np.isfinite(out).all():
        index = np.argwhere(~np.isfinite(out))[0].tolist()
        raise MxtpError(f"cannot encode {name}: non-finite or float32-overflowing value at {index}")
    return out


def _pack(item: np.dtype, columns: dict[str, np.ndarray], count: int) -> bytes:
    records = np.zeros(count, dtype=item)
    for name, column in columns.items():
        records[name] = column
    return records.tobytes()


def _pack_ids(name: str, ids: np.ndarray) -> np.ndarray:
    ids = np.asarray(ids)
    if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"{name} must be a 1-D integer array")
    if ids.size and (ids.min() < 0 or ids.max() > np.iinfo(np.int32).max):
        raise ValueError(f"{name} must fit in int32 and be non-negative")
    return ids


def _payload(message: Message, scale: float) -> tuple[bytes, int]:
    """(payload bytes, item count) of a message, positions divided by ``scale`` (m per unit)."""
    if isinstance(message, PoseQuaternion):
        ids = _pack_ids("segment_ids", message.segment_ids)
        n = ids.size
        pos = _finite_float32("positions", np.asarray(message.positions_m, float) / scale)
        quat = _finite_float32("orientations", message.orientations_wxyz)
        if pos.shape != (n, 3) or quat.shape != (n, 4):
            raise ValueError("pose arrays must be (N,), (N, 3), (N, 4)")
        return _pack(_POSE_QUAT_ITEM, {"id": ids, "pos": pos, "quat": quat}, n), n
    if isinstance(message, JointAngles):
        parent = _pack_ids("parent_point_ids", message.parent_point_ids)
        child = _pack_ids("child_point_ids", message.child_point_ids)
        n = parent.size
        rot = _finite_float32("joint angles", message.angles_deg)
        if child.shape != (n,) or rot.shape != (n, 3):
            raise ValueError("joint angle arrays must be (N,), (N,), (N, 3)")
        return _pack(_JOINT_ITEM, {"parent": parent, "child": child, "rot": rot}, n), n
    if isinstance(message, CenterOfMass):
        parts = [message.position_m]
        if message.velocity_m_s is not None or message.acceleration_m_s2 is not None:
            if message.velocity_m_s is None or message.acceleration_m_s2 is None:
                raise ValueError("centre of mass needs both velocity and acceleration, or neither")
            parts += [message.velocity_m_s, message.acceleration_m_s2]
        values = np.concatenate([np.asarray(p, float).reshape(3) for p in parts]) / scale
        return _finite_float32("centre of mass", values).astype(">f4").tobytes(), 1
    raise TypeError(f"cannot encode {type(message).__name__}: only types 02, 20 and 24")


def encode(
    message: PoseQuaternion | JointAngles | CenterOfMass,
    *,
    sample_counter: int,
    time_code_ms: int = 0,
    character_id: int = 0,
    datagram_index: int = 0,
    is_last: bool = True,
    body_segment_count: int = NUM_SEGMENTS,
    prop_count: int = 0,
    finger_segment_count: int = 0,
    legacy_header: bool = False,
    position_unit: PositionUnit = "m",
) -> bytes:
    """Encode a type 02, 20 or 24 message as one datagram.

    The header's item count and payload size are computed; with ``legacy_header`` bytes 17-23
    are zero as before MVN 2019. Positions are written in ``position_unit``, joint angles in
    degrees, all as big-endian float32.

    Raises:
        MxtpError: a value that is NaN, infinite or overflows float32.
        ValueError: arrays of the wrong shape, a header field out of its range.
    """
    kind = {
        PoseQuaternion: POSE_QUATERNION,
        JointAngles: JOINT_ANGLES,
        CenterOfMass: CENTER_OF_MASS,
    }
    if type(message) not in kind:
        raise TypeError(f"cannot encode {type(message).__name__}: only types 02, 20 and 24")
    payload, count = _payload(message, _metres_per(position_unit))
    header = Header(
        message_type=kind[type(message)],
        sample_counter=sample_counter,
        datagram_index=datagram_index,
        is_last=is_last,
        item_count=count,
        time_code_ms=time_code_ms,
        character_id=character_id,
        body_segment_count=body_segment_count,
        prop_count=prop_count,
        finger_segment_count=finger_segment_count,
        payload_size=len(payload),
        legacy=legacy_header,
    )
    return header.pack() + payload


# ---------------------------------------------------------------------------- body mapping
_JOINT_PARENT_POINTS = np.array([POINTS_PER_SEGMENT * (p + 1) for _, p, _ in JOINTS], np.int64)
_JOINT_CHILD_POINTS = np.array([POINTS_PER_SEGMENT * (c + 1) for _, _, c in JOINTS], np.int64)
_BODY_IDS = np.arange(1, NUM_SEGMENTS + 1)
#: (parent segment id, child segment id) -> joint index, for receivers.
JOINT_BY_SEGMENTS: dict[tuple[int, int], int] = {
    (p + 1, c + 1): index for index, (_, p, c) in enumerate(JOINTS)
}


def body_pose(pose: PoseQuaternion) -> tuple[np.ndarray, np.ndarray]:
    """The 23 body segments of a pose: (23, 3) positions in m, (23, 4) quaternions (w, x, y, z).

    Props and fingers (ids above 23) are ignored.

    Raises:
        MxtpError: a body segment missing or given twice.
    """
    ids = np.asarray(pose.segment_ids)
    if ids.shape == _BODY_IDS.shape and (ids == _BODY_IDS).all():  # MVN's usual order
        return pose.positions_m, pose.orientations_wxyz
    body = (ids >= 1) & (ids <= NUM_SEGMENTS)
    body_ids = ids[body]
    counts = np.bincount(body_ids, minlength=NUM_SEGMENTS + 1)[1:]
    if (counts > 1).any():
        raise MxtpError(f"body segment id {int(np.argmax(counts > 1)) + 1} is sent twice")
    if (counts == 0).any():
        missing = (np.flatnonzero(counts == 0) + 1).tolist()
        raise MxtpError(f"pose lacks body segment ids {missing}")
    order = np.argsort(body_ids)
    return pose.positions_m[body][order], pose.orientations_wxyz[body][order]


def body_joint_angles_rad(angles: JointAngles) -> np.ndarray:
    """The 22 MVN joints (22, 3) in radians, ZXY, matched by ``(parent, child) point id // 256``.

    Items for other segment pairs (finger and prop joints) are ignored.

    Raises:
        MxtpError: one of the 22 joints missing or given twice.
    """
    out = np.full((NUM_JOINTS, 3), np.nan)
    seen = np.zeros(NUM_JOINTS, dtype=bool)
    parents = np.asarray(angles.parent_point_ids) // POINTS_PER_SEGMENT
    children = np.asarray(angles.child_point_ids) // POINTS_PER_SEGMENT
    for row, pair in enumerate(zip(parents.tolist(), children.tolist(), strict=True)):
        index = JOINT_BY_SEGMENTS.get(pair)
        if index is None:
            continue
        if seen[index]:
            raise MxtpError(f"joint {JOINTS[index][0]} (segments {pair}) is sent twice")
        seen[index] = True
        out[index] = angles.angles_deg[row]
    if not seen.all():
        missing = [JOINTS[i][0] for i in np.flatnonzero(~seen)]
        raise MxtpError(f"joint angles lack {missing}")
    return np.radians(out)


def concatenate(parts: list[Message]) -> Message:
    """One message from the items of a sample split over several datagrams (same type, in order)."""
    first = parts[0]
    if len(parts) == 1:
        return first
    if not isinstance(first, (PoseEuler, PoseQuaternion, JointAngles, LinearKinematics,
                              AngularKinematics)):  # fmt: skip
        raise MxtpError(f"{type(first).__name__} cannot be split over datagrams")
    fields = first.__dataclass_fields__
    return type(first)(
        **{name: np.concatenate([getattr(p, name) for p in parts]) for name in fields}
    )
