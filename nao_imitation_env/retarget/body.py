"""Which MVN segments make up each limb of the retargeted body, and their N-pose orientations.

Arrays with a side axis put the left side first: index 0 = left, 1 = right (``SIDES``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.human.segments import segment_index
from nao_imitation_env.retarget.geometry import rot_x

#: Order of every (2, ...) per-side array in this package.
SIDES: tuple[str, str] = ("left", "right")


@dataclass(frozen=True)
class Limbs:
    """0-based MVN segment indices of one side."""

    shoulder: int
    upper_arm: int
    forearm: int
    hand: int
    thigh: int
    shank: int
    foot: int
    toe: int

    @property
    def arm(self) -> tuple[int, int, int]:
        return (self.upper_arm, self.forearm, self.hand)


def _limbs(side: str) -> Limbs:
    s = side.capitalize()
    return Limbs(
        shoulder=segment_index(f"{s}Shoulder"),
        upper_arm=segment_index(f"{s}UpperArm"),
        forearm=segment_index(f"{s}ForeArm"),
        hand=segment_index(f"{s}Hand"),
        thigh=segment_index(f"{s}UpperLeg"),
        shank=segment_index(f"{s}LowerLeg"),
        foot=segment_index(f"{s}Foot"),
        toe=segment_index(f"{s}Toe"),
    )


LIMBS: tuple[Limbs, Limbs] = (_limbs("left"), _limbs("right"))
PELVIS = segment_index("Pelvis")
#: The human segment that stands for NAO's torso link when mapping the arms and the head (the
#: upper thorax, where the shoulder girdle attaches). The legs are mapped relative to the pelvis.
TORSO = segment_index("T8")
NECK = segment_index("Neck")
HEAD = segment_index("Head")


def canonical_npose_rotations() -> np.ndarray:
    """(23, 3, 3) segment orientations of an ideal MVN N-pose in the body heading frame.

    MVN segment frames coincide with the world frame in its T-pose (the ``identity`` calibration
    pose: arms horizontal, sideways). In an N-pose the arms hang, palms facing the thighs: the
    left arm segments are turned by ``R_x(-pi/2)``, the right ones by ``R_x(+pi/2)``; every other
    segment is the identity.
    """
    rs = np.tile(np.eye(3), (23, 1, 1))
    for limbs, sign in zip(LIMBS, (-1.0, 1.0), strict=True):
        for i in limbs.arm:
            rs[i] = rot_x(sign * math.pi / 2.0)
    return rs
