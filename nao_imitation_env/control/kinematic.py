"""Robot state of a purely kinematic robot: one that is exactly where the plan says.

Offline retargeting (``nao-imitate retarget``) runs the same :class:`~.controller.Controller` with
no physics; this module makes the measurements such a robot would report: encoders equal to the
configuration, the IMU's orientation equal to the torso's, no angular velocity, and foot forces of
a quasi-static robot (the weight split so that the centre of pressure is the CoM's projection,
clipped into the support).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from nao_imitation_env.control.state import RobotState
from nao_imitation_env.robot import constants as nao
from nao_imitation_env.robot.model import NaoModel

GRAVITY_M_S2 = 9.81


class KinematicRobot:
    """Measurements of a robot at configuration ``q`` (pinocchio order, floating base first).

    Args:
        nao_model: the robot model.
        contact_height_m: a sole higher than this above the floor carries no weight.
    """

    def __init__(self, nao_model: NaoModel, contact_height_m: float = 0.002) -> None:
        self.nao = nao_model
        self._model = nao_model.pin_model
        self._data = self._model.createData()
        self._contact_height_m = contact_height_m
        self._sole_ids = [nao_model.pin_frame_id(s) for s in nao.SOLE_SITES.values()]
        self._fsr_ids = [
            [nao_model.pin_frame_id(f"{side}Fsr{c}") for c in ("FL", "FR", "RL", "RR")]
            for side in "LR"
        ]

    def state(self, q: np.ndarray, time_s: float) -> RobotState:
        """The :class:`RobotState` of the configuration ``q`` (nq,) at ``time_s``."""
        model, data = self._model, self._data
        pin.framesForwardKinematics(model, data, q)
        com = pin.centerOfMass(model, data, q, False)
        x, y, z, w = q[3:7]
        rot = pin.Quaternion(w, x, y, z).toRotationMatrix()
        accel = rot.T @ np.array([0.0, 0.0, GRAVITY_M_S2])
        fsr = np.zeros((2, 4))
        points, loaded = [], []
        for k in range(2):
            if data.oMf[self._sole_ids[k]].translation[2] <= self._contact_height_m:
                for i, fid in enumerate(self._fsr_ids[k]):
                    points.append(data.oMf[fid].translation[:2])
                    loaded.append((k, i))
        if loaded:
            fsr_weights = _weights_for_centroid(np.array(points), com[:2])
            weight_n = nao.TOTAL_MASS_KG * GRAVITY_M_S2
            for (k, i), wgt in zip(loaded, fsr_weights, strict=True):
                fsr[k, i] = weight_n * wgt
        return RobotState(
            time_s=float(time_s),
            q_rad=q[self.nao.pin_q_idx].copy(),
            torso_quat_wxyz=np.array([w, x, y, z]),
            gyro_torso_rad_s=np.zeros(3),
            accel_torso_m_s2=accel,
            fsr_left_n=fsr[0],
            fsr_right_n=fsr[1],
        )


def _weights_for_centroid(points_m: np.ndarray, target_m: np.ndarray) -> np.ndarray:
    """Non-negative weights summing to 1 whose weighted mean of ``points_m`` (n, 2) is as close
    to ``target_m`` as possible (least squares, then clipped; exact inside the hull for n=4)."""
    n = len(points_m)
    a = np.vstack([points_m.T, np.ones(n)])
    b = np.array([target_m[0], target_m[1], 1.0])
    w, *_ = np.linalg.lstsq(a, b, rcond=None)
    w = np.clip(w, 0.0, None)
    total = w.sum()
    return w / total if total > 0 else np.full(n, 1.0 / n)
