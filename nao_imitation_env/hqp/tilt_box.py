"""A frame's orientation kept within a box around its target, linearised over one step.

With ``R`` the frame's rotation, ``R*`` the target and ``e = log3(R* R^T)`` (world, rad), the
step ``v`` turns the frame by ``J_w v dt`` (``J_w`` the world-aligned angular Jacobian), so the
error after it is ``e - J_w v dt`` to first order. Its components stay within ``+-b_i``
(``b_x = b_y = max_rad`` for the tilt, ``b_z = max_yaw_rad``)::

    (e_i - b_i) / dt  <=  (J_w v)_i  <=  (e_i + b_i) / dt,   i in {x, y, z}

and the turning rate ``|(J_w v)_i|`` is at most ``max_rate_rad_s`` (outside the box it returns
at that rate). Disabled (:attr:`enabled` False), both rows always hold.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Constraint, check_finite


class TiltBoxConstraint(Constraint):
    """The orientation of ``frame`` within a box about its target (see the module docstring).

    Args:
        model: the pinocchio model.
        frame: the frame's name (e.g. the floating base's).
        max_rad: half-width of the box about each horizontal axis, rad (> 0).
        max_yaw_rad: half-width of the box about the vertical, rad (> 0).
        max_rate_rad_s: bound of the turning rate about each world axis, rad/s (> 0).
        slack_weight: weight of the violation when the box cannot be reached in one step.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str,
        max_rad: float,
        max_yaw_rad: float,
        max_rate_rad_s: float,
        slack_weight: float = 1e3,
        name: str = "tilt_box",
    ) -> None:
        if not model.existFrame(frame):
            raise HqpError(f"{name}: frame {frame!r} is not in the model")
        if not (np.isfinite(max_rad) and max_rad > 0.0):
            raise HqpError(f"{name}: max_rad must be > 0, got {max_rad}")
        if not (np.isfinite(max_rate_rad_s) and max_rate_rad_s > 0.0):
            raise HqpError(f"{name}: max_rate_rad_s must be > 0, got {max_rate_rad_s}")
        self.max_rate_rad_s = float(max_rate_rad_s)
        super().__init__(3, slack_weight, name)
        self.frame_id = model.getFrameId(frame)
        if not (np.isfinite(max_yaw_rad) and max_yaw_rad > 0.0):
            raise HqpError(f"{name}: max_yaw_rad must be > 0, got {max_yaw_rad}")
        self.max_rad = float(max_rad)
        self.max_yaw_rad = float(max_yaw_rad)
        self.enabled = False
        self._target = np.eye(3)
        self._inf = np.full(3, np.inf)
        self._inf.setflags(write=False)
        self._neg_inf = -self._inf

    def set_target_rotation(self, rotation_world: np.ndarray) -> None:
        """The (3, 3) orientation the box is centred on (frame to world)."""
        self._target[:] = check_finite(rotation_world, (3, 3), f"{self.name} target rotation")

    def compute(
        self, state: KinematicState, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        jac = state.frame_jacobian(self.frame_id)[3:]
        if not self.enabled:
            return jac, self._neg_inf, self._inf
        rotation = state.frame_placement(self.frame_id).rotation
        e = pin.log3(self._target @ rotation.T)
        half = np.array([self.max_rad, self.max_rad, self.max_yaw_rad])
        rate = self.max_rate_rad_s
        lower = np.clip((e - half) / dt, -rate, rate)
        upper = np.clip((e + half) / dt, -rate, rate)
        return jac, lower, upper
