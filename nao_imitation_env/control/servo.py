"""The command that makes NAO's position servos land on the plan (the servo model, inverted).

A joint position servo applies ``tau = kp (q_cmd - q) - kd q_dot`` (within its force limit).
Where the joint must deliver a torque ``tau_j`` to hold its load, it settles at
``q = q_cmd - tau_j / kp``; moving at a steady ``q_dot`` it trails by ``(kd / kp) q_dot``. So the
command for a plan ``q_plan`` moving at ``q_dot_plan`` is

    q_cmd = q_plan + tau_g(q_plan) / kp + T_lead q_dot_plan                               (1)

**Gravity** ``tau_g``: the joint torques that hold the planned configuration still with the
stance soles carrying the weight. With ``g(q)`` the generalized gravity (nv,), ``J_c`` the
stacked 6-D Jacobians of the stance soles and ``f`` their contact wrenches, statics gives
``g = J_c^T f + S^T tau``: the six floating-base rows fix ``f`` (``J_c,base^T f = g_base``; the
minimum-norm ``f`` in double support), and the joint rows give ``tau = g_joints - J_c,j^T f``.
NAO's HipYawPitch pair is one motor: it carries the sum of both joints' torques. Without this
term the stance leg gives way under the body: the swing foot hangs below its plan and scuffs
the floor, and the robot leans further than planned.

**Contact wrenches.** In double support the base rows leave the split of the load between the
soles open. The wrenches ``f_k = (force_k, moment_k)`` (LOCAL_WORLD_ALIGNED, at the sole)
minimise

    sum_k |force_k|^2 + |moment_k|^2 / L^2                                                (2)

``L`` (``moment_length_m``) prices a moment like a force at that lever arm: at a few cm the
load divides as between two supports under the sole centres, by where the CoM stands between
the feet. The plain minimum norm (``L`` = 1 m) divides it about evenly wherever the CoM is, so
a leg about to lift is commanded to carry half the robot and lifts still loaded.

**Lead** ``T_lead`` (arms and head only): the servo lag ``kd / kp``. The legs are not led:
their lag is shorter and their plan is the balance. ``q_dot_plan`` is taken over the last two
ticks, ``(q_plan[k] - q_plan[k-2]) / 2T``: exact on a ramp, and blind to a plan that alternates
tick to tick (a joint the hierarchy leaves free can do that), which a one-tick difference times
``T_lead / T`` = 2.5 amplified into command swings of up to 1 rad per tick^2 (wrist yaw on
bend_forward).

``kp`` and ``T_lead`` are the model's (``models/nao_v5.xml``: HULKs' identified arm servos, an
assumed leg stiffness); on a real robot they are whatever its servos do, hence settings.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.robot.constants import HIP_YAW_PITCH_PAIR, JOINT_NAMES


class ServoFeedforward:
    """Eq. (1) for the 24 joints (JOINT_NAMES order).

    Args:
        model: NAO's pinocchio model (floating base).
        pin_v_idx: (24,) velocity index of each joint in ``model``.
        sole_frame_ids: pinocchio frame ids of the left and right soles.
        leg_joints: names of the leg joints.
        stiffness_nm_per_rad: ``(legs, arms and head)`` servo ``kp``; None: no gravity term.
        lead_s: ``T_lead`` of the arm and head joints, s (0: none).
        dt_s: control period, s (the plan's velocity is its step over this).
        moment_length_m: ``L`` of eq. (2), m.
    """

    def __init__(
        self,
        model: pin.Model,
        pin_v_idx: np.ndarray,
        sole_frame_ids: Sequence[int],
        leg_joints: Sequence[str],
        stiffness_nm_per_rad: tuple[float, float] | None,
        lead_s: float,
        dt_s: float,
        moment_length_m: float,
    ) -> None:
        legs = np.array([name in leg_joints for name in JOINT_NAMES])
        self._model = model
        self._data = model.createData()
        self._v_idx = np.asarray(pin_v_idx)
        self._soles = list(sole_frame_ids)
        self._legs = legs
        self._inv_kp = None
        #: (24,) the gravity torque of the last command, N m (zeros without a gravity term or
        #: a stance sole).
        self.torque_nm = np.zeros(len(JOINT_NAMES))
        if stiffness_nm_per_rad is not None:
            kp_legs, kp_arms = stiffness_nm_per_rad
            if not (kp_legs > 0 and kp_arms > 0):
                raise ValueError(f"servo stiffness must be > 0, got {stiffness_nm_per_rad}")
            self._inv_kp = 1.0 / np.where(legs, kp_legs, kp_arms)
        if not (lead_s >= 0 and dt_s > 0 and moment_length_m > 0):
            raise ValueError(
                "need lead_s >= 0, dt_s > 0 and moment_length_m > 0, got "
                f"{lead_s}, {dt_s}, {moment_length_m}"
            )
        self._wrench_scale = np.repeat([1.0, moment_length_m], 3)
        self._lead_s = np.where(legs, 0.0, lead_s)
        self._dt_s = float(dt_s)
        self._history: deque[np.ndarray] = deque(maxlen=2)
        self._hyp = [JOINT_NAMES.index(n) for n in HIP_YAW_PITCH_PAIR]

    def contact_wrenches(
        self, state: KinematicState, stance: Sequence[bool]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The static contact wrenches of eq. (2) at the configuration of ``state`` (its
        kinematics computed, as the controller's solver state is each tick) with the soles
        flagged in ``stance`` (left, right) carrying the robot: ``(f, J_c, g)`` with ``f``
        (6 n,) the n stance soles' wrenches (force then moment, N and N m), ``J_c`` (6 n, nv)
        their stacked Jacobians and ``g`` (nv,) the generalized gravity."""
        g = pin.computeGeneralizedGravity(self._model, self._data, state.q)
        soles = [frame for frame, on in zip(self._soles, stance, strict=True) if on]
        jac = np.vstack([state.frame_jacobian(frame) for frame in soles])
        # f = S y with y of minimum norm, S = diag(1, 1, 1, L, L, L) per sole
        scale = np.tile(self._wrench_scale, len(soles))
        wrench = scale * np.linalg.lstsq(jac[:, :6].T * scale, g[:6], rcond=None)[0]
        return wrench, jac, g

    def gravity_torque(self, state: KinematicState, stance: Sequence[bool]) -> np.ndarray:
        """(24,) ``tau_g`` at the configuration of ``state`` with the soles flagged in
        ``stance`` (left, right) carrying the robot as :meth:`contact_wrenches` splits it, N m."""
        wrench, jac, g = self.contact_wrenches(state, stance)
        tau = (g - jac.T @ wrench)[self._v_idx]
        left, right = self._hyp
        tau[left] = tau[right] = tau[left] + tau[right]
        return tau

    def reset(self) -> None:
        """Forget the plan's history (the next command has no lead)."""
        self._history.clear()
        self.torque_nm = np.zeros(len(JOINT_NAMES))

    def set_leg_stiffness(self, kp_nm_per_rad: float) -> None:
        """Use ``kp_nm_per_rad`` for the leg servos from the next command on (an estimate of
        the robot's own, :mod:`~nao_imitation_env.control.stiffness`)."""
        if self._inv_kp is None:
            raise ValueError("this feedforward has no gravity term: no stiffness to set")
        if not kp_nm_per_rad > 0:
            raise ValueError(f"servo stiffness must be > 0, got {kp_nm_per_rad}")
        self._inv_kp[self._legs] = 1.0 / kp_nm_per_rad

    def command(
        self, q_plan_rad: np.ndarray, state: KinematicState, stance: Sequence[bool]
    ) -> np.ndarray:
        """(24,) eq. (1) for the plan's joint angles ``q_plan_rad``, ``state`` the kinematics of
        the plan's full configuration and the stance soles (left, right)."""
        q_cmd = np.array(q_plan_rad, dtype=float)
        if self._inv_kp is not None and any(stance):
            self.torque_nm = self.gravity_torque(state, stance)
            q_cmd += self._inv_kp * self.torque_nm
        else:
            self.torque_nm = np.zeros(len(JOINT_NAMES))
        if self._history:
            oldest = self._history[0]
            q_cmd += (self._lead_s / (len(self._history) * self._dt_s)) * (q_plan_rad - oldest)
        return q_cmd

    def plan_moved_to(self, q_plan_rad: np.ndarray) -> None:
        """Record the (24,) joint angles the plan really ended the tick at (after the safety
        layer, if it overrode the plan)."""
        self._history.append(np.array(q_plan_rad, dtype=float))
