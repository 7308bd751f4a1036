"""Pose, position or orientation of a frame in the world.

Math (world-aligned, so the error and the Jacobian live in the same coordinates): with ``p``,
``R`` the frame's world position and rotation and ``p*``, ``R*`` the target,

    error_pos = p* - p                  (m, world)
    error_rot = log3(R* R^T)            (rad, world: the rotation vector taking R to R*)
    J = [J_lin; J_ang]                  (LOCAL_WORLD_ALIGNED frame Jacobian)
    e = gain * error / dt

Over one step ``p(q + v dt) ~ p + J_lin v dt`` and ``R(q + v dt) ~ exp([J_ang v dt]x) R``, so
``J v = e`` leaves ``(1 - gain) * error`` to first order in ``v dt``. The rotation error is the
rotation part of the world-aligned SE(3) error; the position part is not the screw translation
of ``log6``, so position and orientation can be weighted and selected independently.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import HqpError, InvalidTargetError, UnknownFrameError
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Task, check_finite

FrameMode = Literal["pose", "position", "orientation"]
_ROWS = {"pose": slice(0, 6), "position": slice(0, 3), "orientation": slice(3, 6)}
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_EYE = np.eye(3)
#: np.allclose's tolerance against the identity, ``atol + rtol |I|`` (atol 1e-6, rtol 1e-5).
_ORTHONORMAL_TOL = 1e-6 + 1e-5 * _EYE


def _det3(r: np.ndarray) -> float:
    """Determinant of a (3, 3) matrix (its rows' triple product)."""
    (a, b, c), (d, e, f), (g, h, i) = r.tolist()
    return a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)


class FrameTask(Task):
    """Drive a frame to a target pose, position or orientation (world frame).

    Args:
        model: the pinocchio model (used to look the frame up).
        frame: frame name.
        mode: ``"pose"`` (6 rows: position then orientation), ``"position"`` (3) or
            ``"orientation"`` (3).
        weight: scalar or per-row weights (rows in the order above).
        gain: fraction of the error removed per step, (0, 1].

    The target defaults to the identity placement; set it with :meth:`set_target`
    (a ``pin.SE3``), :meth:`set_target_position` or :meth:`set_target_rotation`, or copy the
    frame's current placement with :meth:`set_target_from_state`.
    """

    def __init__(
        self,
        model: pin.Model,
        frame: str,
        mode: FrameMode = "pose",
        weight: float | np.ndarray = 1.0,
        gain: float = 1.0,
        name: str | None = None,
    ) -> None:
        if mode not in _ROWS:
            raise HqpError(f"FrameTask mode must be one of {sorted(_ROWS)}, got {mode!r}")
        if not model.existFrame(frame):
            raise UnknownFrameError(f"FrameTask: frame {frame!r} is not in model {model.name!r}")
        self.frame = frame
        self.frame_id = model.getFrameId(frame)
        self.mode = mode
        self._rows = _ROWS[mode]
        self._target_position_world_m = np.zeros(3)
        self._target_rotation_world = np.eye(3)
        self._error = np.zeros(6)
        # The frame's entry of data.oMf, kept between ticks (see _placement).
        self._data: pin.Data | None = None
        self._placement_ref: pin.SE3 | None = None
        n_rows = self._rows.stop - self._rows.start
        super().__init__(n_rows, weight, gain, name or f"{mode}:{frame}")

    @property
    def target(self) -> pin.SE3:
        """Target placement in the world (a copy)."""
        return pin.SE3(self._target_rotation_world.copy(), self._target_position_world_m.copy())

    def set_target(self, placement_world: pin.SE3) -> None:
        """Set the target position and rotation from a world placement."""
        self.set_target_rotation(placement_world.rotation)
        self.set_target_position(placement_world.translation)

    def set_target_position(self, position_world_m: np.ndarray) -> None:
        """Set the (3,) target position in the world, m."""
        self._target_position_world_m[:] = check_finite(
            position_world_m, (3,), f"{self.name} target position"
        )

    def set_target_rotation(self, rotation_world: np.ndarray) -> None:
        """Set the (3, 3) target rotation (frame to world); must be a rotation matrix."""
        rot = check_finite(rotation_world, (3, 3), f"{self.name} target rotation")
        # np.allclose(rot rot^T, I, atol=1e-6) (rtol 1e-5) and det(rot) > 0, without their
        # call overhead: the determinant of a matrix that orthonormal is +-1 within 1e-5.
        if not (np.abs(rot @ rot.T - _EYE) <= _ORTHONORMAL_TOL).all() or _det3(rot) < 0:
            raise InvalidTargetError(f"{self.name} target rotation is not a rotation matrix")
        self._target_rotation_world[:] = rot

    def set_target_from_state(self, state: KinematicState) -> None:
        """Make the frame's current world placement the target."""
        self.set_target(state.frame_placement(self.frame_id))

    def _placement(self, state: KinematicState) -> pin.SE3:
        """The frame's world placement in ``state`` (do not modify).

        pinocchio's ``data.oMf[i]`` is a reference to the entry, which every kinematics update
        overwrites in place, so the reference is fetched once per data object."""
        if state.data is not self._data:
            self._placement_ref = state.frame_placement(self.frame_id)
            self._data = state.data
        return self._placement_ref

    def _full_error(self, state: KinematicState) -> np.ndarray:
        """The (6,) buffer filled with the position and/or rotation error (not a copy)."""
        placement = self._placement(state)
        err = self._error
        if self.mode != "orientation":
            err[:3] = self._target_position_world_m - placement.translation
        if self.mode != "position":
            err[3:] = pin.log3(self._target_rotation_world @ placement.rotation.T)
        return err

    def error(self, state: KinematicState) -> np.ndarray:
        return self._full_error(state)[self._rows].copy()

    def jacobian(self, state: KinematicState) -> np.ndarray:
        return state.frame_jacobian(self.frame_id)[self._rows]

    def compute(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        # As Task.compute with the error and the Jacobian inlined: per tick, the number of
        # numpy and pinocchio calls is what costs.
        placement = self._placement(state)
        jac = pin.getFrameJacobian(state.model, state.data, self.frame_id, _LWA)
        scale = self.gain / dt
        if self.mode == "position":
            return jac[:3], (self._target_position_world_m - placement.translation) * scale
        rotation_error = pin.log3(self._target_rotation_world @ placement.rotation.T)
        if self.mode == "orientation":
            return jac[3:], rotation_error * scale
        rhs = self._error
        np.subtract(self._target_position_world_m, placement.translation, out=rhs[:3])
        rhs[3:] = rotation_error
        return jac, rhs * scale
