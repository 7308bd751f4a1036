"""The Xsens MVN body: 23 segments and 22 joints, in MVN order.

Segment ids are 1-based in MVNX ``<segment id>`` and in the network stream (type 02); index ``i``
of the arrays in this package is segment id ``i + 1``. Joint order is MVNX ``<joints>`` order.
Source: Xsens MVN real-time network streaming protocol specification, rev. N (2018).
"""

from __future__ import annotations

#: The 23 body segments, index = segment id - 1.
SEGMENT_NAMES: tuple[str, ...] = (
    "Pelvis", "L5", "L3", "T12", "T8", "Neck", "Head",
    "RightShoulder", "RightUpperArm", "RightForeArm", "RightHand",
    "LeftShoulder", "LeftUpperArm", "LeftForeArm", "LeftHand",
    "RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToe",
    "LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "LeftToe",
)  # fmt: skip

#: The 22 joints as (name, parent segment index, child segment index), 0-based indices.
JOINTS: tuple[tuple[str, int, int], ...] = (
    ("jL5S1", 0, 1), ("jL4L3", 1, 2), ("jL1T12", 2, 3), ("jT9T8", 3, 4),
    ("jT1C7", 4, 5), ("jC1Head", 5, 6),
    ("jRightT4Shoulder", 4, 7), ("jRightShoulder", 7, 8), ("jRightElbow", 8, 9),
    ("jRightWrist", 9, 10),
    ("jLeftT4Shoulder", 4, 11), ("jLeftShoulder", 11, 12), ("jLeftElbow", 12, 13),
    ("jLeftWrist", 13, 14),
    ("jRightHip", 0, 15), ("jRightKnee", 15, 16), ("jRightAnkle", 16, 17),
    ("jRightBallFoot", 17, 18),
    ("jLeftHip", 0, 19), ("jLeftKnee", 19, 20), ("jLeftAnkle", 20, 21),
    ("jLeftBallFoot", 21, 22),
)  # fmt: skip

JOINT_NAMES: tuple[str, ...] = tuple(name for name, _, _ in JOINTS)

#: Older MVN (4.x) names of the two T4 shoulder joints.
JOINT_NAME_ALIASES: dict[str, str] = {
    "jRightC7Shoulder": "jRightT4Shoulder",
    "jLeftC7Shoulder": "jLeftT4Shoulder",
}

#: Order of the 4 MVN foot contact flags.
FOOT_CONTACT_NAMES: tuple[str, ...] = (
    "LeftFoot_Heel",
    "LeftFoot_Toe",
    "RightFoot_Heel",
    "RightFoot_Toe",
)

NUM_SEGMENTS = len(SEGMENT_NAMES)
NUM_JOINTS = len(JOINTS)


def segment_index(name: str) -> int:
    """0-based index of an MVN segment by name (``KeyError`` if unknown)."""
    return SEGMENT_NAMES.index(name)
