"""Two joints that move as one (NAO's LHipYawPitch and RHipYawPitch share one motor).

    error = q_b - q_a,   J = e_a - e_b (a row selecting v_a minus v_b),   e = gain * error / dt

so with gain 1 the step makes ``q_a + v_a dt = q_b + v_b dt``: an existing mismatch is closed
in one step and none is created. Put it in level 0 (hard).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.joints import joint_indices
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Task


class JointCoupling(Task):
    """Equality ``q_a = q_b`` between two 1-DoF joints (one row).

    The default weight is high (1e3): joint bounds never conflict with the coupling (equal
    angles have equal bounds), but if the hard level cannot meet everything (a joint outside
    its limits while both feet are held) the coupling, a mechanical fact, gives way last.
    """

    def __init__(
        self,
        model: pin.Model,
        joint_a: str,
        joint_b: str,
        weight: float = 1e3,
        gain: float = 1.0,
        name: str | None = None,
    ) -> None:
        if joint_a == joint_b:
            raise HqpError(f"JointCoupling needs two different joints, got {joint_a!r} twice")
        #: (2,) configuration and velocity indices of (a, b).
        self.idx_q, self.idx_v = joint_indices(model, [joint_a, joint_b])
        (self.iq_a, self.iq_b), (self.iv_a, self.iv_b) = self.idx_q, self.idx_v
        self.joints = (joint_a, joint_b)
        self._row = np.zeros((1, model.nv))
        self._row[0, self.iv_a], self._row[0, self.iv_b] = 1.0, -1.0
        super().__init__(1, weight, gain, name or f"couple:{joint_a}={joint_b}")

    def error(self, state: KinematicState) -> np.ndarray:
        return np.array([state.q[self.iq_b] - state.q[self.iq_a]])

    def jacobian(self, state: KinematicState) -> np.ndarray:
        return self._row
