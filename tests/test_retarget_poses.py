"""A small posable MVN body for the retargeting tests, and checks that it is what it claims.

``Poser`` builds a :class:`HumanFrame` of a stick figure in MVN segment conventions: in the T-pose
every segment frame is the world frame; the N-pose turns the arms down (``R_x(-90 deg)`` left,
``R_x(+90 deg)`` right). Limbs are posed by turning a segment and everything below it about the
segment's origin by a rotation given in the world frame. ``world`` moves the whole figure
(heading, origin), and ``suit`` right-multiplies constant rotations onto the segment frames: a
suit whose segment axes differ from MVN's, which a calibration relative to the N-pose must ignore.
"""

from __future__ import annotations

import math

import numpy as np

from nao_imitation_env.human import rotations
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.segments import SEGMENT_NAMES, segment_index

# (segment, parent, offset from the parent's origin in the T-pose, m)
_TREE = (
    ("Pelvis", None, (0.0, 0.0, 0.91)),
    ("L5", "Pelvis", (0.0, 0.0, 0.10)),
    ("L3", "L5", (0.0, 0.0, 0.11)),
    ("T12", "L3", (0.0, 0.0, 0.11)),
    ("T8", "T12", (0.0, 0.0, 0.11)),
    ("Neck", "T8", (0.0, 0.0, 0.16)),
    ("Head", "Neck", (0.0, 0.0, 0.10)),
    ("RightShoulder", "T8", (0.0, -0.03, 0.09)),
    ("RightUpperArm", "RightShoulder", (0.0, -0.15, 0.0)),
    ("RightForeArm", "RightUpperArm", (0.0, -0.30, 0.0)),
    ("RightHand", "RightForeArm", (0.0, -0.25, 0.0)),
    ("LeftShoulder", "T8", (0.0, 0.03, 0.09)),
    ("LeftUpperArm", "LeftShoulder", (0.0, 0.15, 0.0)),
    ("LeftForeArm", "LeftUpperArm", (0.0, 0.30, 0.0)),
    ("LeftHand", "LeftForeArm", (0.0, 0.25, 0.0)),
    ("RightUpperLeg", "Pelvis", (0.0, -0.09, 0.0)),
    ("RightLowerLeg", "RightUpperLeg", (0.0, 0.0, -0.42)),
    ("RightFoot", "RightLowerLeg", (0.0, 0.0, -0.40)),
    ("RightToe", "RightFoot", (0.17, 0.0, -0.08)),
    ("LeftUpperLeg", "Pelvis", (0.0, 0.09, 0.0)),
    ("LeftLowerLeg", "LeftUpperLeg", (0.0, 0.0, -0.42)),
    ("LeftFoot", "LeftLowerLeg", (0.0, 0.0, -0.40)),
    ("LeftToe", "LeftFoot", (0.17, 0.0, -0.08)),
)
assert tuple(row[0] for row in _TREE) == SEGMENT_NAMES

#: Ankle height above the floor and the floor height of the un-moved figure, m.
ANKLE_HEIGHT_M = 0.09
FLOOR_Z_M = 0.0


def points(suit: np.ndarray | None = None) -> dict[str, dict[str, np.ndarray]]:
    """MVNX-like segment points: sole points (floor at z = 0 in the N-pose) and hand tips, in the
    segment frames (of the ``suit``, if given)."""
    pts: dict[str, dict[str, np.ndarray]] = {}
    for side, s in (("Left", 1.0), ("Right", -1.0)):
        pts[f"{side}Foot"] = {
            f"j{side}Ankle": np.zeros(3),
            f"p{side}HeelFoot": np.array([-0.05, 0.0, -ANKLE_HEIGHT_M]),
            f"p{side}TopOfFoot": np.array([0.12, 0.0, -0.02]),
        }
        pts[f"{side}Toe"] = {f"p{side}Toe": np.array([0.06, 0.0, -0.01])}
        pts[f"{side}Hand"] = {f"p{side}TopOfHand": np.array([0.0, s * 0.19, 0.0])}
    pts["Head"] = {"pTopOfHead": np.array([0.0, 0.0, 0.2])}
    if suit is not None:
        for seg, labels in pts.items():
            o = suit[segment_index(seg)]
            for label in labels:
                labels[label] = o.T @ labels[label]
    return pts


def rx(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])


def ry(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]])


def rz(deg: float) -> np.ndarray:
    a = math.radians(deg)
    return np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])


class Poser:
    """Builds posed frames of the stick figure (module docstring)."""

    def __init__(self, suit: np.ndarray | None = None) -> None:
        self.suit = np.tile(np.eye(3), (23, 1, 1)) if suit is None else np.asarray(suit)
        self.children = {name: [] for name in SEGMENT_NAMES}
        for name, parent, _ in _TREE:
            if parent is not None:
                self.children[parent].append(name)

    def _subtree(self, name: str) -> list[int]:
        out, stack = [], [name]
        while stack:
            n = stack.pop()
            out.append(segment_index(n))
            stack.extend(self.children[n])
        return out

    def frame(
        self,
        turns: list[tuple[str, np.ndarray]] = (),
        world: np.ndarray | None = None,
        origin: np.ndarray = (0.0, 0.0, 0.0),
        time_s: float = 0.0,
        npose: bool = True,
    ) -> HumanFrame:
        """The N-pose (or T-pose), then each ``(segment, R_world)`` turn in order, then the
        whole figure turned by ``world`` and moved by ``origin``."""
        pos = np.zeros((23, 3))
        rot = np.tile(np.eye(3), (23, 1, 1))
        for i, (_, parent, offset) in enumerate(_TREE):
            base = np.zeros(3) if parent is None else pos[segment_index(parent)]
            pos[i] = base + np.asarray(offset)
        all_turns = []
        if npose:
            all_turns += [("LeftUpperArm", rx(-90.0)), ("RightUpperArm", rx(90.0))]
        for name, r in [*all_turns, *turns]:
            idx = self._subtree(name)
            pivot = pos[segment_index(name)].copy()
            pos[idx] = pivot + (pos[idx] - pivot) @ np.asarray(r).T
            rot[idx] = np.asarray(r) @ rot[idx]
        w = np.eye(3) if world is None else np.asarray(world)
        pos = pos @ w.T + np.asarray(origin)
        rot = w @ rot @ self.suit
        return HumanFrame(
            time_s=time_s, positions_world_m=pos, orientations_wxyz=rotations.from_matrix(rot)
        )


def random_suit(seed: int, max_deg: float = 40.0) -> np.ndarray:
    """(23, 3, 3) constant segment-frame offsets of up to ``max_deg`` about random axes."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(23):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = math.radians(rng.uniform(-max_deg, max_deg))
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        out.append(np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k)
    return np.array(out)


# --- the figure itself ------------------------------------------------------------------------


def test_npose_arms_hang_and_feet_stand_on_the_floor():
    f = Poser().frame()
    p = f.positions_world_m
    for side in ("Left", "Right"):
        ua, hand = segment_index(f"{side}UpperArm"), segment_index(f"{side}Hand")
        assert np.allclose(p[hand, :2], p[ua, :2]) and p[hand, 2] < p[ua, 2] - 0.5
        assert math.isclose(p[segment_index(f"{side}Foot"), 2], FLOOR_Z_M + ANKLE_HEIGHT_M)


def test_turns_keep_segment_lengths():
    a = Poser().frame()
    b = Poser().frame([("LeftUpperArm", ry(-90.0)), ("LeftLowerLeg", ry(60.0))], world=rz(30.0))
    for name, parent, _ in _TREE[1:]:
        i, j = segment_index(name), segment_index(parent)
        la = np.linalg.norm(a.positions_world_m[i] - a.positions_world_m[j])
        lb = np.linalg.norm(b.positions_world_m[i] - b.positions_world_m[j])
        assert math.isclose(la, lb, abs_tol=1e-12), name
