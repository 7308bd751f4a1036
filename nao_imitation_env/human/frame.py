"""One instant of human motion, as the rest of the loop sees it.

A :class:`HumanFrame` is what every :class:`~nao_imitation_env.human.source.HumanSource` (an
MVNX take played back, the live MVN UDP stream) delivers to the retargeter. Frames are in the
MVN world frame: metres, z up, right-handed; quaternions are (w, x, y, z) and rotate segment
coordinates into world coordinates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nao_imitation_env.human.segments import NUM_JOINTS, NUM_SEGMENTS


@dataclass(frozen=True)
class HumanFrame:
    """A human pose at one time.

    Attributes:
        time_s: time of the frame in seconds (take time for recordings, MVN time code for streams).
        positions_world_m: (23, 3) segment origins in the MVN world frame, metres.
        orientations_wxyz: (23, 4) unit quaternions (w, x, y, z), segment to world.
        joint_angles_rad: (22, 3) MVN joint angles, ZXY Euler order, radians; None if unknown.
        com_world_m: (3,) human centre of mass in the world frame; None if unknown.
        foot_contacts: (4,) bool, left heel, left toe, right heel, right toe; None if unknown.
        sample: source sample counter (frame index for takes, MXTP sample counter for streams).
    """

    time_s: float
    positions_world_m: np.ndarray
    orientations_wxyz: np.ndarray
    joint_angles_rad: np.ndarray | None = None
    com_world_m: np.ndarray | None = None
    foot_contacts: np.ndarray | None = None
    sample: int = 0

    def __post_init__(self) -> None:
        if self.positions_world_m.shape != (NUM_SEGMENTS, 3):
            raise ValueError(
                f"positions_world_m must be (23, 3), got {self.positions_world_m.shape}"
            )
        if self.orientations_wxyz.shape != (NUM_SEGMENTS, 4):
            raise ValueError(
                f"orientations_wxyz must be (23, 4), got {self.orientations_wxyz.shape}"
            )
        if self.joint_angles_rad is not None and self.joint_angles_rad.shape != (NUM_JOINTS, 3):
            raise ValueError(f"joint_angles_rad must be (22, 3), got {self.joint_angles_rad.shape}")
        if self.com_world_m is not None and self.com_world_m.shape != (3,):
            raise ValueError(f"com_world_m must be (3,), got {self.com_world_m.shape}")
        if self.foot_contacts is not None and self.foot_contacts.shape != (4,):
            raise ValueError(f"foot_contacts must be (4,), got {self.foot_contacts.shape}")
