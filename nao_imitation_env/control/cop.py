"""Centre of pressure measured by NAO's foot force sensors (FSRs), in the planned sole frames.

Each foot ``k`` carries four FSRs (FL, FR, RL, RR) at known positions ``s_ki`` in its sole
frame. With clipped forces ``f_ki >= 0`` (non-finite readings count as 0), a foot carrying
``F_k = sum_i f_ki >= min_foot_force_n`` has the local CoP ``c_k = sum_i f_ki s_ki / F_k``,
placed in the world through its planned sole pose ``T_k``; the measured CoP is the
force-weighted mean ``sum_k F_k T_k(c_k) / sum_k F_k`` over those feet, or None when they carry
less than ``min_foot_force_n`` in total.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from nao_imitation_env.balance.planar import transform_points
from nao_imitation_env.control.geometry import planar_pose
from nao_imitation_env.control.state import RobotState
from nao_imitation_env.robot import constants as nao
from nao_imitation_env.robot.model import NaoModel

#: Order of the four FSRs of a foot (front/rear, left/right).
FSR_ORDER = ("FL", "FR", "RL", "RR")


def fsr_positions_in_sole(nao_model: NaoModel) -> np.ndarray:
    """(2, 4, 2) FSR xy in each sole frame (left, right; FL, FR, RL, RR), from ``stand``."""
    model = nao_model.pin_model
    data = model.createData()
    pin.framesForwardKinematics(model, data, nao_model.stand_q())
    out = np.zeros((2, 4, 2))
    for k, (side, site) in enumerate(zip("LR", nao.SOLE_SITES.values(), strict=True)):
        sole = data.oMf[nao_model.pin_frame_id(site)]
        for i, corner in enumerate(FSR_ORDER):
            fid = nao_model.pin_frame_id(f"{side}Fsr{corner}")
            out[k, i] = (sole.actInv(data.oMf[fid])).translation[:2]
    return out


class FsrCop:
    """Measured CoP (world xy) from a :class:`RobotState`'s FSR forces (see the module docstring).

    Args:
        nao_model: the robot (FSR and sole frames).
        min_foot_force_n: a foot carrying less than this has no centre of pressure.
    """

    def __init__(self, nao_model: NaoModel, min_foot_force_n: float) -> None:
        self.fsr_xy_sole_m = fsr_positions_in_sole(nao_model)
        self.min_foot_force_n = min_foot_force_n

    def measure(self, state: RobotState, soles_world: Sequence[pin.SE3]) -> np.ndarray | None:
        """(2,) the CoP in the world, the soles at ``soles_world`` (left, right); or None."""
        forces = (np.asarray(state.fsr_left_n, float), np.asarray(state.fsr_right_n, float))
        total = 0.0
        moment = np.zeros(2)
        for k in range(2):
            f = np.where(np.isfinite(forces[k]), np.maximum(forces[k], 0.0), 0.0)
            fk = float(f.sum())
            if fk < self.min_foot_force_n:
                continue
            local = f @ self.fsr_xy_sole_m[k] / fk
            moment += fk * transform_points(planar_pose(soles_world[k]), local)
            total += fk
        if total < self.min_foot_force_n:
            return None
        return moment / total
