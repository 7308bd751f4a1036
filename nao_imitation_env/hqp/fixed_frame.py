"""A support foot (or any frame) held fixed in 6-D: a hard equality for the top level.

``J v = gain * error / dt`` with the world-aligned pose error of :mod:`frame_task`, so a
drift of the frame is also pulled back. Put it in level 0 (hard): it then holds exactly whenever
it is compatible with the bounds; otherwise the level reports itself relaxed.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.frame_task import FrameTask


class FixedFrameConstraint(FrameTask):
    """Keep ``frame`` at its target placement (6 rows: position then orientation).

    Call :meth:`set_target_from_state` when the contact starts (e.g. at touch-down) to fix the
    frame where it is, or :meth:`set_target` with a known placement (flat on the floor).
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str,
        weight: float | np.ndarray = 1.0,
        gain: float = 1.0,
        name: str | None = None,
    ) -> None:
        super().__init__(model, frame, "pose", weight, gain, name or f"fixed:{frame}")
