"""A trained residual policy in the real-time loop (``deploy --policy``, ``run --listen``).

Each imitating tick :meth:`LivePolicy.residual` turns the robot's measurements, the controller's
last step and the pose being imitated into the residual CoM offset (2,) m, support frame, with
the observation the policy was trained on (:mod:`nao_imitation_env.policy.observation`). A live
stream has no future, so its CoM preview is zeros; a take played as the source
(``deploy --source TAKE.mvnx``) gives the preview at the pose's take time, as in evaluation.
The observer restarts at every (re)engagement (:meth:`LivePolicy.reset`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nao_imitation_env.control.state import RobotState
from nao_imitation_env.human.take import Take
from nao_imitation_env.policy.observation import ComPreview
from nao_imitation_env.policy.runner import ResidualRunner


class LivePolicy:
    """A :class:`ResidualRunner` fed from the real-time loop.

    Args:
        runner: the policy and its observer.
        speed: the playback speed the observation carries (1 for a live stream).
        take: the take played as the source, for the CoM preview (None: a live stream, zeros).
    """

    def __init__(self, runner: ResidualRunner, speed: float = 1.0, take: Take | None = None):
        self.runner = runner
        self.name = runner.name
        self.speed = float(speed)
        self.preview = None if take is None else ComPreview(take)

    def reset(self) -> None:
        """A new engagement: no previous encoder reading."""
        self.runner.reset()

    def residual(self, state: RobotState, info: Any, frame) -> np.ndarray:
        """(2,) residual CoM offset, support frame, m, for the controller's next step."""
        preview_m = None if self.preview is None else self.preview.at(frame.time_s)
        return self.runner.step(state, info, self.speed, preview_m)
