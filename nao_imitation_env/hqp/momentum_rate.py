"""The rate of the centroidal angular momentum bounded over one step.

The centroidal momentum map ``A_g(q)`` (6, nv) (Orin and Goswami; pinocchio's
``computeCentroidalMap``: rows linear then angular, about the CoM, world axes) gives the
momentum of the plan moving at ``v``: ``h = A_g(q) v``. With ``L = A_g^ang(q) v`` its angular part
and ``L_prev = A_g^ang(q_prev) v_prev`` the last step's, ``v_prev = (q (-) q_prev) / dt``
(pinocchio's ``difference``), the rate ``(L - L_prev) / dt`` is kept within ``+-r`` per world
axis::

    L_prev,i - r_i dt  <=  (A_g^ang(q) v)_i  <=  L_prev,i + r_i dt,   i in {x, y, z}

Why it matters: a robot on one foot balances the moment of its momentum rate only through the
centre of pressure and the floor's friction. About a horizontal axis the ZMP moves away from the
LIPM's by ``L_dot / (m g)``: a bound ``r_x = r_y = m g d`` keeps that shift within ``d``; about
the vertical axis the sole resists ``L_dot_z`` by friction alone, or turns. The LIPM balance
filter ignores ``L``; a fast swinging leg produces it.

Disabled (:attr:`enabled` False) the rows always hold; the map and the last configuration are
still tracked so that the bound starts from the momentum the plan has when it is enabled.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Constraint


class MomentumRateBound(Constraint):
    """The plan's centroidal angular momentum changes at most ``rate_max_nm`` (see the module
    docstring).

    Args:
        model: the pinocchio model (a free-flyer root).
        rate_max_nm: (3,) bound of ``|L_dot|`` about the world x, y and z axes, N m (> 0).
        slack_weight: weight of the violation when the bound cannot be met in one step.
    """

    def __init__(
        self,
        model: pin.Model,
        rate_max_nm: np.ndarray | tuple[float, float, float],
        slack_weight: float = 1e2,
        name: str = "momentum_rate",
    ) -> None:
        super().__init__(3, slack_weight, name)
        rate = np.asarray(rate_max_nm, dtype=float)
        if rate.shape != (3,) or not np.all(np.isfinite(rate)) or np.any(rate <= 0.0):
            raise HqpError(f"{name}: rate_max_nm must be 3 finite values > 0, got {rate_max_nm}")
        self.rate_max_nm = rate
        self._model = model
        self._data = model.createData()
        self.enabled = False
        self._inf = np.full(3, np.inf)
        self._inf.setflags(write=False)
        self._neg_inf = -self._inf
        self.reset()

    def reset(self) -> None:
        """Forget the last configuration (the next step is not bounded)."""
        self._q_prev: np.ndarray | None = None
        self._map_prev: np.ndarray | None = None
        self._q_now: np.ndarray | None = None
        self._map_now = np.zeros((3, self._model.nv))
        self._bounds = (self._neg_inf, self._inf)
        #: (3,) the last step's angular momentum ``L_prev``, kg m^2/s (None at the start).
        self.momentum_prev: np.ndarray | None = None

    def compute(
        self, state: KinematicState, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q = state.q
        if self._q_now is None or not np.array_equal(q, self._q_now):
            self._advance(q, dt)
        if not self.enabled or self.momentum_prev is None:
            return self._map_now, self._neg_inf, self._inf
        return self._map_now, self._bounds[0], self._bounds[1]

    def _advance(self, q: np.ndarray, dt: float) -> None:
        """A new step at ``q``: the last one's momentum from the configuration change."""
        self._q_prev, self._map_prev = self._q_now, self._map_now
        self._q_now = np.array(q, dtype=float)
        self._map_now = pin.computeCentroidalMap(self._model, self._data, self._q_now)[3:].copy()
        if self._q_prev is None:
            self.momentum_prev = None
            return
        v_prev = pin.difference(self._model, self._q_prev, self._q_now) / dt
        self.momentum_prev = self._map_prev @ v_prev
        step = self.rate_max_nm * dt
        self._bounds = (self.momentum_prev - step, self.momentum_prev + step)
