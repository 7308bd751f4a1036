"""Joint position and velocity limits as bounds on the generalized velocity.

Position (with a margin ``m`` kept free on each side), over one step of length ``dt``:

    q_min + m <= q + v dt <= q_max - m   <=>   (q_min + m - q)/dt <= v <= (q_max - m - q)/dt

Velocity: ``-v_max <= v <= v_max``. In the hard level the solver intersects all bounds; if a
joint is already outside its margin by more than ``v_max dt`` the two cannot both hold, and the
solver moves the joint back at the velocity limit (the bound nearer to zero).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.joints import joint_indices, one_dof_joint_names
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import BoxConstraint

#: Limits at or beyond this magnitude mean "no limit" (pinocchio's default is float max).
_UNBOUNDED = 1e10


def _select(model: pin.Model, joints: Sequence[str] | None, limited: np.ndarray) -> list[str]:
    """The given joints, or all 1-DoF joints whose flag in ``limited`` (by idx_v) is set."""
    if joints is not None:
        return list(joints)
    names = one_dof_joint_names(model)
    return [n for n in names if limited[model.joints[model.getJointId(n)].idx_v]]


class JointPositionLimit(BoxConstraint):
    """Keep 1-DoF joints inside ``[q_min + margin, q_max - margin]`` after the step.

    Args:
        model: pinocchio model; limits from ``model.lower/upperPositionLimit``.
        margin_rad: distance kept from each limit, rad (m for prismatic joints).
        joints: joint names; default every 1-DoF joint with finite limits.
    """

    def __init__(
        self,
        model: pin.Model,
        margin_rad: float = 0.0,
        joints: Sequence[str] | None = None,
        slack_weight: float = 1e4,
        name: str = "joint_position_limit",
    ) -> None:
        lower_v = np.full(model.nv, -np.inf)
        upper_v = np.full(model.nv, np.inf)
        for name_j in one_dof_joint_names(model):
            joint = model.joints[model.getJointId(name_j)]
            lower_v[joint.idx_v] = model.lowerPositionLimit[joint.idx_q]
            upper_v[joint.idx_v] = model.upperPositionLimit[joint.idx_q]
        finite = (np.abs(lower_v) < _UNBOUNDED) & (np.abs(upper_v) < _UNBOUNDED)
        self.joints = tuple(_select(model, joints, finite))
        if not self.joints:
            raise HqpError(f"{name}: no 1-DoF joint with finite position limits in the model")
        self.idx_q, idx_v = joint_indices(model, self.joints)
        if not np.all(finite[idx_v]):
            bad = [j for j, i in zip(self.joints, idx_v, strict=True) if not finite[i]]
            raise HqpError(f"{name}: joints without finite position limits: {bad}")
        self.margin_rad = float(margin_rad)
        self.q_min = model.lowerPositionLimit[self.idx_q] + self.margin_rad
        self.q_max = model.upperPositionLimit[self.idx_q] - self.margin_rad
        if self.margin_rad < 0 or np.any(self.q_min > self.q_max):
            raise HqpError(f"{name}: margin {margin_rad} must be >= 0 and leave a range per joint")
        super().__init__(idx_v, model.nv, slack_weight, name)

    def bounds(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        q = state.q[self.idx_q]
        inv_dt = 1.0 / dt
        lo = self.q_min - q
        lo *= inv_dt
        hi = self.q_max - q
        hi *= inv_dt
        return lo, hi


class JointVelocityLimit(BoxConstraint):
    """``|v_j| <= v_max_j`` for 1-DoF joints.

    Args:
        model: pinocchio model; limits from ``model.velocityLimit`` unless ``v_max`` is given.
        joints: joint names; default every 1-DoF joint with a finite velocity limit.
        v_max: optional (n,) limits in ``joints`` order, rad/s.
        scale: factor on the limits (e.g. 0.9 to keep a reserve), in (0, 1].
    """

    def __init__(
        self,
        model: pin.Model,
        joints: Sequence[str] | None = None,
        v_max: np.ndarray | None = None,
        scale: float = 1.0,
        slack_weight: float = 1e4,
        name: str = "joint_velocity_limit",
    ) -> None:
        limited = np.abs(model.velocityLimit) < _UNBOUNDED
        self.joints = tuple(_select(model, joints, limited))
        if not self.joints:
            raise HqpError(f"{name}: no joint has a finite velocity limit in the model; pass v_max")
        self.idx_q, idx_v = joint_indices(model, self.joints)
        limits = model.velocityLimit[idx_v] if v_max is None else np.asarray(v_max, dtype=float)
        if limits.shape != (len(self.joints),):
            raise HqpError(
                f"{name}: v_max has shape {limits.shape}, expected ({len(self.joints)},)"
            )
        if not 0.0 < scale <= 1.0:
            raise HqpError(f"{name}: scale must be in (0, 1], got {scale}")
        if not np.all((limits > 0) & (limits < _UNBOUNDED)):
            raise HqpError(f"{name}: velocity limits must be finite and > 0, got {limits}")
        self._v_max_built = scale * limits
        super().__init__(idx_v, model.nv, slack_weight, name)
        self.scale_joints(np.ones(len(self.joints)))

    def scale_joints(self, factors: np.ndarray) -> None:
        """From now on the limits are ``factors`` (n,) (in ``joints`` order, each in (0, 1])
        times the limits built (``v_max`` and ``scale`` of the constructor)."""
        factors = np.asarray(factors, dtype=float)
        if factors.shape != self._v_max_built.shape or not np.all(
            (factors > 0.0) & (factors <= 1.0)
        ):
            raise HqpError(f"{self.name}: factors must be ({len(self.joints)},) in (0, 1]")
        self.v_max = self._v_max_built * factors
        self._v_min = -self.v_max
        for a in (self.v_max, self._v_min):
            a.setflags(write=False)

    def bounds(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        return self._v_min, self.v_max
