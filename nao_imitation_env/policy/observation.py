"""The observation and action of ``NaoImitation-v0``, shared by the environment, evaluation
and deployment of trained policies (so a policy sees exactly what it was trained on).

:class:`Observer` builds it from what one tick gives: the robot's measurements
(:class:`~nao_imitation_env.control.state.RobotState`), the controller's
:class:`~nao_imitation_env.control.controller.StepInfo`, the playback speed and, on a recorded
take, the human CoM preview (:class:`ComPreview`; zeros on a live stream, which has no future).

Observation (float32, OBS_SIZE = 75), from measurements and the controller's plan only (no
simulator ground truth), positions in the controller's support frame of the current tick
(x forward, y left, origin midway between the soles in double support, on the stance sole
otherwise), metres:

==========  ====  =========================================================================
slice       size  content
==========  ====  =========================================================================
0:24        24    measured joint angles ``q``, rad (JOINT_NAMES order)
24:48       24    joint velocities ``(q_k - q_{k-1}) / T`` from the encoders, rad/s, clipped
                  to +-2 V_MAX
48:51       3     gravity direction in the torso frame ``R^T (0, 0, -1)`` (IMU quaternion)
51:54       3     gyro, rad/s (torso frame)
54:57       3     planned CoM xy relative to the support polygon centroid; its signed
                  distance to the polygon edge (positive inside)
57:61       4     measured CoP (FSRs) likewise, xy and signed distance; then 1 if the feet
                  carry load, else 0 (and zeros before)
61:64       3     support phase one-hot: double, left, right
64:68       4     the balance filter's CoM and ZMP references relative to the centroid
68:74       6     preview: the human CoM's horizontal displacement 0.1, 0.2 and 0.3 s of take
                  time ahead, in the human's heading frame, scaled to NAO (hip height ratio)
74          1     playback speed
==========  ====  =========================================================================

Action: (2,) in [-1, 1], the residual CoM offset in the support frame, scaled by the balance
filter's ``residual_bound_m`` (2 cm per axis by default): ``residual_com_m = action * bound``.
"""

from __future__ import annotations

import bisect
import math
from typing import TYPE_CHECKING

import numpy as np

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.planar import inverse, rotation
from nao_imitation_env.control.state import RobotState
from nao_imitation_env.human.segments import segment_index
from nao_imitation_env.human.take import Take
from nao_imitation_env.robot.constants import V_MAX_RAD_S

if TYPE_CHECKING:  # the controller (pinocchio, the solver) is not needed to build observations
    from nao_imitation_env.control.controller import StepInfo

OBS_SIZE = 75
#: Every entry is clipped to +-OBS_BOUND (the largest, joint velocities, stay below 50 rad/s).
OBS_BOUND = 100.0
#: Take-time offsets of the CoM preview, s.
PREVIEW_S = (0.1, 0.2, 0.3)
#: NAO's hip height in ``stand`` (m), for scaling the human CoM preview.
_NAO_HIP_HEIGHT_M = 0.248
_PELVIS = segment_index("Pelvis")


def residual_from_action(action: np.ndarray, bound_m: float = 0.02) -> np.ndarray:
    """(2,) residual CoM offset, support frame, m, from an action in [-1, 1] (clipped)."""
    a = np.asarray(action, dtype=float).reshape(2)
    return np.minimum(np.maximum(a, -1.0), 1.0) * bound_m  # np.clip(a, -1, 1) * bound


#: Name of this observation layout; a policy file names the layout it was trained on.
OBSERVATION_LAYOUT = "nao_imitation_v0_obs75"


class Observer:
    """Builds the observations of one episode (keeps the previous encoder reading).

    Args:
        control_period_s: seconds between ticks (for the encoder velocities).
    """

    def __init__(self, control_period_s: float) -> None:
        self.control_period_s = float(control_period_s)
        self._q_prev: np.ndarray | None = None
        self._vmax = 2.0 * V_MAX_RAD_S

    def reset(self) -> None:
        self._q_prev = None

    def observe(
        self,
        state: RobotState,
        info: StepInfo | None,
        speed: float,
        preview_m: np.ndarray | None = None,
    ) -> np.ndarray:
        """(OBS_SIZE,) float32 observation of this tick (see the module docstring).

        Args:
            state: this tick's measurements.
            info: the controller's last step (None before its first step).
            speed: the playback speed.
            preview_m: (6,) the human CoM preview (:meth:`ComPreview.at`), or None for zeros.
        """
        obs = np.zeros(OBS_SIZE, dtype=np.float64)
        q = np.asarray(state.q_rad, dtype=float)
        obs[0:24] = q
        if self._q_prev is not None:
            dq = (q - self._q_prev) / self.control_period_s
            obs[24:48] = np.minimum(np.maximum(dq, -self._vmax, out=dq), self._vmax, out=dq)
        self._q_prev = q.copy()
        w, x, y, z = np.asarray(state.torso_quat_wxyz, dtype=float).tolist()
        # Third row of R (torso -> world), negated: gravity's direction in the torso frame.
        obs[48:51] = (-2 * (x * z - w * y), -2 * (y * z + w * x), -(1 - 2 * (x * x + y * y)))
        obs[51:54] = state.gyro_torso_rad_s
        if info is not None:
            # transform_points(inverse(support pose), p) with the rotation made once.
            to_support = inverse(np.asarray(info.support_pose_world, dtype=float))
            rot_t = rotation(to_support[2]).T
            offset = to_support[:2]
            polygon = info.polygon_world
            centre = polygon.centroid_m @ rot_t + offset
            com = np.asarray(info.com_plan_world_m, dtype=float)[:2]
            obs[54:56] = com @ rot_t + offset - centre
            obs[56] = polygon.signed_distance(com)
            if info.cop_world_m is not None:
                cop = np.asarray(info.cop_world_m, dtype=float)
                obs[57:59] = cop[:2] @ rot_t + offset - centre
                obs[59] = polygon.signed_distance(cop)
                obs[60] = 1.0
            obs[61 + int(SupportPhase(info.support_phase))] = 1.0
            for start, p_world in ((64, info.com_ref_world_m), (66, info.zmp_ref_world_m)):
                p_world = np.asarray(p_world, dtype=float)[:2]
                obs[start : start + 2] = p_world @ rot_t + offset - centre
        if preview_m is not None:
            obs[68:74] = preview_m
        obs[74] = speed
        # np.nan_to_num (NaN and +-inf to 0), then np.clip, without their call overhead.
        bad = ~np.isfinite(obs)
        if bad.any():
            obs[bad] = 0.0
        np.maximum(obs, -OBS_BOUND, out=obs)
        return np.minimum(obs, OBS_BOUND, out=obs).astype(np.float32)


class ComPreview:
    """The human CoM's horizontal displacement PREVIEW_S of take time ahead of a recorded take,
    in the human pelvis' heading frame, scaled to NAO by the hip height ratio: (6,) m."""

    def __init__(self, take: Take) -> None:
        self.take = take
        self._times = [float(t) for t in take.times]
        self._hip_ratio = 0.0
        if take.com is not None:
            floor = float(take.positions[0, :, 2].min())
            hip = float(take.positions[0, _PELVIS, 2]) - floor
            self._hip_ratio = _NAO_HIP_HEIGHT_M / hip if hip > 0.05 else 0.0

    def at(self, take_time_s: float) -> np.ndarray:
        """The preview at take time ``take_time_s`` (zeros if the take has no CoM)."""
        take = self.take
        out = np.zeros(2 * len(PREVIEW_S))
        if take.com is None:
            return out
        # The whole frame (Take.frame_at keeps it: the loop's next tick asks for this time).
        now = take.frame_at(take_time_s)
        com_now = now.com_world_m
        w, x, y, z = now.orientations_wxyz[_PELVIS]
        yaw = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
        c, s = math.cos(-yaw), math.sin(-yaw)
        rot = np.array([[c, -s], [s, c]])
        for k, ahead in enumerate(PREVIEW_S):
            com_future = self._com_at(take_time_s + ahead)
            d = (com_future[:2] - com_now[:2]) @ rot.T
            out[2 * k : 2 * k + 2] = self._hip_ratio * d
        return out

    def _com_at(self, t_s: float) -> np.ndarray:
        """The CoM (3,) of :meth:`Take.frame_at` at ``t_s``, the same numbers, without
        interpolating the segments."""
        take = self.take
        if not math.isfinite(t_s):
            raise ValueError(f"frame_at needs a finite time, got {t_s}")
        times = self._times
        t = min(max(float(t_s), times[0]), times[-1])
        i = bisect.bisect_right(times, t) - 1
        if i >= take.num_frames - 1:
            return take.com[take.num_frames - 1]
        u = (t - times[i]) / (times[i + 1] - times[i])
        if u == 0.0:
            return take.com[i]
        return (1.0 - u) * take.com[i] + u * take.com[i + 1]
