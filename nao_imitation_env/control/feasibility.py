"""The feasibility guard of single support: the swing foot goes only as fast and as far as the
measured capture point allows.

**Measured capture point.** From what the robot measures (encoders ``q``, the IMU's roll and
pitch), with the plan's torso yaw (an IMU's yaw drifts) and the stance soles anchored where the
plan has them, the CoM is ``c = c(q_meas) - s(q_meas) + s_plan`` (``s`` the mean of the stance
soles' positions). Its velocity is a first-order low-pass of the finite difference,
``c_dot <- c_dot + (dt / (tau + dt)) ((c - c_prev) / dt - c_dot)``, and the capture point (DCM)
is ``xi = c + c_dot / omega`` with ``omega = sqrt(g / z_c)``. Its margin ``m`` is the signed
distance of ``xi`` to the stance sole (positive inside).

**What the guard does with it** (the swing foot's target ``p``, velocity ``v``, world):

- *postpone the lift*: a foot leaves the floor only while the measured ``m`` of the foot that
  is to carry the robot is at least ``free_margin_m`` (and the plan's CoM and DCM are over it,
  :class:`~nao_imitation_env.control.contact.Contact`);
- *lower what the leg cannot reach upright*: the human's target ``p_h`` is first brought into
  the cone below the swing hip ``h`` (plan): with ``d = p_h - h``, its angle from the downward
  vertical is at most ``swing_elevation_max_rad`` and its length at most ``swing_reach_m``
  (``d`` turned in its vertical plane and shortened): beyond it the hierarchy reaches the foot
  by pitching the torso back, which no single foot balances;
- *bound the swing*: the target follows the human's ``p_h`` as a rate-limited second-order
  system, ``v_des = clip_norm((p_h - p) / tau_s, s v_max)``, ``v <- v + clip_norm(v_des - v,
  a_max dt)``, ``p <- p + v dt``, with the feasibility factor ``s = clip((m - stop) / (free -
  stop), 0, 1)``: slower as the capture point nears the sole's edge, held at ``s = 0`` (this
  also bounds the rate of the swing leg's momentum, which the LIPM leaves out); ``s`` is also at
  most ``clip((m_p - cop_stop) / (cop_free - cop_stop), 0, 1)`` with ``m_p`` the margin of the
  centre of pressure the FSRs measure in the stance sole. The FSRs span less than the sole
  (their CoP stays 15 to 18 mm inside its heel and sides), so at ``cop_stop`` the load is all
  on the heel or one side's FSRs: the sole is about to roll onto that edge, and a sole on its
  edge turns under the yaw moment of the swinging leg; at ``cop_free`` the CoP is near the
  sole's middle (NAO's sole is 86 mm wide);
- *put the foot back down*: when ``m`` falls below ``down_margin_m`` or the measured torso tilt
  exceeds the plan's by ``tilt_down_rad``, the target becomes the sole's pre-lift place on the
  floor, reached at the same bounded speed, flat; the foot stays down (the robot in double support)
  until the capture point is back over the stance sole by ``free_margin_m`` for
  ``recover_s``.

Near the floor the target comes down softly: its downward speed is at most ``v_td + z / tau_td``
(``touchdown_speed_m_s``, ``touchdown_time_constant_s``; ``z`` the target's height), so the foot
meets the floor at ``v_td`` instead of the swing's full speed. And it lands still: below
``land_hover_m`` the target descends only while the measured swing sole's horizontal speed
relative to the stance sole, ``|v_rel|`` (encoders; the same low-pass as the CoM's), is below
``land_speed_m_s``, or once it has waited ``land_wait_s`` there. The robot sways on its stance
leg at a few hertz during a fast swing, and a foot that met the floor moving sideways slid
along it as its load came on.

The sole's orientation follows the human's at a bounded angular speed, ``R <- R exp(min(1,
w_max dt / theta) log(R^T R_h))`` with ``theta = |log(R^T R_h)|``, and near the floor it is kept
flat: ``R_h`` is blended from level to the human's by ``min(1, z / flat_below_m)`` (a sole
turned while it still touches the floor presses its edge into it).

Its work is accounted per episode: ``swing_limited_s`` is the time the swing was slowed (the
target more than ``lag_tolerance_m`` from the human's), held (also waiting to land), lowered,
or its lift postponed;
``guard_events`` counts the times the guard started acting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from nao_imitation_env.balance.support_polygon import SupportPolygon
from nao_imitation_env.control.state import RobotState
from nao_imitation_env.robot.model import NaoModel

GRAVITY_M_S2 = 9.81


@dataclass(frozen=True)
class FeasibilityConfig:
    """Settings of :class:`SwingGuard` and :class:`MeasuredCapturePoint` (SI units).

    Attributes:
        free_margin_m: measured capture point this far inside the stance sole: the swing is free
            (and a lift is allowed).
        stop_margin_m: at this margin the swing is held.
        down_margin_m: below this margin the foot is put back down.
        tilt_down_rad: measured torso tilt beyond the plan's at which the foot is put down.
        swing_speed_m_s: the swing target's speed bound with the capture point well inside.
        swing_accel_m_s2: the swing target's acceleration bound.
        swing_time_constant_s: the swing target approaches the human's with this time constant.
        velocity_filter_s: time constant of the measured CoM velocity's low-pass.
        com_height_m: LIPM height ``z_c`` of ``omega = sqrt(g / z_c)``.
        recover_s: the capture point must stay over the stance sole this long before a foot
            that was put down may lift again.
        lag_tolerance_m: the target this far from the human's counts as a limited swing.
        touchdown_height_m: a lowered foot this close to the floor is down.
        swing_turn_rate_rad_s: the swing sole's angular speed bound.
        swing_elevation_max_rad: the largest angle of the hip-to-sole line from the downward
            vertical.
        swing_reach_m: the longest hip-to-sole distance of a target.
        flat_below_m: below this height the sole's target orientation is blended to level.
        touchdown_speed_m_s: the target's downward speed bound at the floor.
        touchdown_time_constant_s: above the floor the bound grows by the height over this.
        cop_free_margin_m: measured centre of pressure this far inside the stance sole: the
            swing is free.
        cop_stop_margin_m: at this margin of the centre of pressure the swing is held.
        land_hover_m: a foot coming down waits at this height while it moves sideways.
        land_speed_m_s: the measured sideways speed of the swing sole (relative to the stance
            sole) below which it may land.
        land_wait_s: the longest a foot waits to land.
        lead_floor_m: a swing target led from a recording's future
            (:func:`~nao_imitation_env.control.weight_shift.led_swing_position`) stays above
            the human's own target below this height.
    """

    free_margin_m: float = 0.015
    stop_margin_m: float = 0.0
    down_margin_m: float = -0.01
    tilt_down_rad: float = math.radians(8.0)
    swing_speed_m_s: float = 0.5
    swing_accel_m_s2: float = 8.0
    swing_time_constant_s: float = 0.05
    velocity_filter_s: float = 0.04
    com_height_m: float = 0.26
    recover_s: float = 0.3
    lag_tolerance_m: float = 0.01
    touchdown_height_m: float = 0.002
    swing_turn_rate_rad_s: float = 4.0
    swing_elevation_max_rad: float = math.radians(55.0)
    swing_reach_m: float = 0.25
    flat_below_m: float = 0.03
    touchdown_speed_m_s: float = 0.1
    touchdown_time_constant_s: float = 0.05
    cop_free_margin_m: float = 0.04
    cop_stop_margin_m: float = 0.015
    land_hover_m: float = 0.008
    land_speed_m_s: float = 0.05
    land_wait_s: float = 0.2
    lead_floor_m: float = 0.03


class MeasuredCapturePoint:
    """CoM and capture point of the measured state (see the module docstring), and in single
    support the swing sole's horizontal velocity relative to the stance sole
    (``swing_velocity_m_s``, world axes, low-passed as the CoM's; zero in double support).

    Args:
        nao_model: the robot (the pinocchio model and index maps).
        sole_ids: pinocchio frame ids of the left and right soles.
        config: settings (velocity filter, LIPM height).
    """

    def __init__(self, nao_model: NaoModel, sole_ids: list[int], config: FeasibilityConfig):
        self._model = nao_model.pin_model
        self._data = self._model.createData()
        self._q_idx = nao_model.pin_q_idx
        self._q = nao_model.stand_q()
        self._sole_ids = sole_ids
        self.config = config
        self.omega = math.sqrt(GRAVITY_M_S2 / config.com_height_m)
        self.reset()

    def reset(self) -> None:
        self.com_m: np.ndarray | None = None
        self.com_velocity_m_s = np.zeros(2)
        self._swing_offset_m: np.ndarray | None = None
        self.swing_velocity_m_s = np.zeros(2)
        self.dcm_m: np.ndarray | None = None

    def update(
        self,
        state: RobotState,
        stance: tuple[bool, bool],
        soles_world: list[pin.SE3],
        torso_yaw_rad: float,
        dt_s: float,
    ) -> np.ndarray | None:
        """(2,) the measured capture point (world) after this state, or None if the state has
        no finite joint angles or orientation."""
        q_meas = np.asarray(state.q_rad, dtype=float)
        quat = np.asarray(state.torso_quat_wxyz, dtype=float)
        if not (np.all(np.isfinite(q_meas)) and np.all(np.isfinite(quat))):
            return self.dcm_m
        w, x, y, z = quat
        rot = pin.Quaternion(w, x, y, z).normalized().toRotationMatrix()
        yaw_imu = math.atan2(rot[1, 0], rot[0, 0])
        rot = pin.utils.rpyToMatrix(0.0, 0.0, torso_yaw_rad - yaw_imu) @ rot
        q = self._q
        q[:3] = 0.0
        q[3:7] = pin.Quaternion(rot).coeffs()
        q[self._q_idx] = q_meas
        com = pin.centerOfMass(self._model, self._data, q)  # also the joints' placements
        measured, planned = np.zeros(2), np.zeros(2)
        n = 0
        for k in range(2):
            if stance[k]:
                pin.updateFramePlacement(self._model, self._data, self._sole_ids[k])
                measured += self._data.oMf[self._sole_ids[k]].translation[:2]
                planned += soles_world[k].translation[:2]
                n += 1
        com_xy = com[:2] + (planned - measured) / max(n, 1)
        alpha = dt_s / (self.config.velocity_filter_s + dt_s)
        if self.com_m is not None:
            raw = (com_xy - self.com_m) / dt_s
            self.com_velocity_m_s += alpha * (raw - self.com_velocity_m_s)
        self._update_swing_velocity(stance, measured, alpha, dt_s)
        self.com_m = com_xy
        self.dcm_m = com_xy + self.com_velocity_m_s / self.omega
        return self.dcm_m

    def _update_swing_velocity(
        self, stance: tuple[bool, bool], stance_xy_m: np.ndarray, alpha: float, dt_s: float
    ) -> None:
        """The swing sole's relative velocity, after :meth:`update`'s kinematics; in double
        support it is zero and its history forgotten."""
        if stance[0] == stance[1]:
            self._swing_offset_m = None
            self.swing_velocity_m_s = np.zeros(2)
            return
        swing = self._sole_ids[1 if stance[0] else 0]
        pin.updateFramePlacement(self._model, self._data, swing)
        offset = self._data.oMf[swing].translation[:2] - stance_xy_m
        if self._swing_offset_m is not None:
            raw = (offset - self._swing_offset_m) / dt_s
            self.swing_velocity_m_s += alpha * (raw - self.swing_velocity_m_s)
        self._swing_offset_m = offset


class SwingGuard:
    """The swing foot's feasible target and the guard's accounting (see the module docstring).

    Call :meth:`reset` at the episode start; every tick :meth:`lift_allowed` (in double support
    before a lift), :meth:`begin` when a foot lifts, :meth:`target` in single support, then
    :meth:`account`.
    """

    def __init__(self, config: FeasibilityConfig, dt_s: float) -> None:
        self.config = config
        self.dt_s = dt_s
        self.reset()

    def reset(self) -> None:
        self.position_m: np.ndarray | None = None
        self.velocity_m_s = np.zeros(3)
        self.putting_down = False
        self._down_place_m: np.ndarray | None = None
        self._recover_ticks = 0
        self._held_down = False
        self.limited = False
        self.lowered = False
        self.swing_limited_s = 0.0
        self.guard_events = 0
        self._limited_last = False

    # -- decisions -----------------------------------------------------------------------------
    def factor(self, margin_m: float | None, cop_margin_m: float | None = None) -> float:
        """The feasibility factor ``s`` in [0, 1] for the capture point's margin and the
        measured centre of pressure's (each 1 if None)."""
        cfg = self.config
        s = 1.0
        if margin_m is not None:
            s = _ramp(margin_m, cfg.stop_margin_m, cfg.free_margin_m)
        if cop_margin_m is not None:
            s = min(s, _ramp(cop_margin_m, cfg.cop_stop_margin_m, cfg.cop_free_margin_m))
        return s

    def lift_allowed(self, stance_polygon: SupportPolygon, dcm_m: np.ndarray | None) -> bool:
        """A foot may leave the floor: the measured capture point is ``free_margin_m`` inside
        the sole that is to carry the robot (and, after a put-down, has been so for
        ``recover_s``)."""
        ok = dcm_m is None or stance_polygon.signed_distance(dcm_m) >= self.config.free_margin_m
        if not self._held_down:
            return ok
        self._recover_ticks = self._recover_ticks + 1 if ok else 0
        if self._recover_ticks * self.dt_s >= self.config.recover_s:
            self._held_down = False
            return True
        return False

    def begin(self, sole_now: pin.SE3) -> None:
        """A foot lifts from ``sole_now`` (world): the target starts there, at rest."""
        self.position_m = np.array(sole_now.translation, dtype=float)
        self.rotation = np.array(sole_now.rotation, dtype=float)
        self._level = _level(self.rotation)
        self.velocity_m_s = np.zeros(3)
        self._down_place_m = self.position_m.copy()
        self._down_place_m[2] = 0.0
        self.putting_down = False
        self._hover_ticks = 0

    def reachable(self, human_m: np.ndarray, hip_m: np.ndarray) -> np.ndarray:
        """(3,) ``human_m`` brought into the cone below the hip ``hip_m`` (module docstring)."""
        cfg = self.config
        d = np.asarray(human_m, dtype=float) - hip_m
        horizontal = math.hypot(d[0], d[1])
        length = min(float(np.linalg.norm(d)), cfg.swing_reach_m)
        angle = min(math.atan2(horizontal, -d[2]), cfg.swing_elevation_max_rad)
        direction = np.array([1.0, 0.0]) if horizontal < 1e-9 else d[:2] / horizontal
        out = np.empty(3)
        out[:2] = hip_m[:2] + length * math.sin(angle) * direction
        out[2] = hip_m[2] - length * math.cos(angle)
        self.lowered = float(np.linalg.norm(out - human_m)) > self.config.lag_tolerance_m
        return out

    def target(
        self,
        human_m: np.ndarray | None,
        margin_m: float | None,
        tilt_excess_rad: float,
        cop_margin_m: float | None = None,
        swing_speed_m_s: float | None = None,
    ) -> np.ndarray:
        """(3,) this tick's swing target (world) toward the human's ``human_m`` (or, None, the
        floor where the foot lifted), limited by the capture point's ``margin_m``, the measured
        centre of pressure's ``cop_margin_m``, the measured tilt beyond the plan's, and near
        the floor by the measured sideways speed of the swing sole ``swing_speed_m_s``."""
        cfg = self.config
        if self.position_m is None:
            raise RuntimeError("SwingGuard.begin() must come before target()")
        if (margin_m is not None and margin_m < cfg.down_margin_m) or (
            tilt_excess_rad > cfg.tilt_down_rad
        ):
            self.putting_down = True
        goal = self._down_place_m if self.putting_down or human_m is None else human_m
        s = 1.0 if self.putting_down or human_m is None else self.factor(margin_m, cop_margin_m)
        v_des = _clip_norm(
            (goal - self.position_m) / cfg.swing_time_constant_s, s * cfg.swing_speed_m_s
        )
        self.velocity_m_s += _clip_norm(v_des - self.velocity_m_s, cfg.swing_accel_m_s2 * self.dt_s)
        # A foot near the floor comes down slowly: an impact throws the robot off its stance.
        descent = cfg.touchdown_speed_m_s + self.position_m[2] / cfg.touchdown_time_constant_s
        self.velocity_m_s[2] = max(self.velocity_m_s[2], -descent)
        z_before = float(self.position_m[2])
        self.position_m = self.position_m + self.velocity_m_s * self.dt_s
        self.position_m[2] = max(self.position_m[2], 0.0)
        hovering = (
            swing_speed_m_s is not None
            and swing_speed_m_s > cfg.land_speed_m_s
            and self.position_m[2] < min(z_before, cfg.land_hover_m)
            and self._hover_ticks < round(cfg.land_wait_s / self.dt_s)
        )
        if hovering:  # no lower than the hover height (or where it was, if below) this tick
            self.position_m[2] = min(z_before, cfg.land_hover_m)
            self.velocity_m_s[2] = max(self.velocity_m_s[2], 0.0)
            self._hover_ticks += 1
        lag = (
            human_m is not None and np.linalg.norm(human_m - self.position_m) > cfg.lag_tolerance_m
        )
        self.limited = (
            self.putting_down
            or hovering
            or self.lowered
            or (lag and s < 1.0)
            or (lag and float(np.linalg.norm(v_des)) >= cfg.swing_speed_m_s * s - 1e-9)
        )
        return self.position_m

    def orientation(self, human: np.ndarray | None) -> np.ndarray:
        """(3, 3) this tick's swing sole orientation towards the human's ``human`` (None or
        while putting down: level), after :meth:`target` (see the module docstring)."""
        cfg = self.config
        goal = self._level
        if human is not None and not self.putting_down:
            blend = min(1.0, max(0.0, float(self.position_m[2]) / cfg.flat_below_m))
            goal = self._level @ pin.exp3(blend * pin.log3(self._level.T @ human))
        step = pin.log3(self.rotation.T @ goal)
        angle = float(np.linalg.norm(step))
        bound = cfg.swing_turn_rate_rad_s * self.dt_s
        if angle > bound:
            step = step * (bound / angle)
        self.rotation = self.rotation @ pin.exp3(step)
        return self.rotation

    def is_down(self) -> bool:
        """A foot being put down has reached the floor (the robot may stand on both feet)."""
        if not self.putting_down or self.position_m is None:
            return False
        if self.position_m[2] <= self.config.touchdown_height_m:
            self._held_down = True
            self._recover_ticks = 0
            return True
        return False

    def is_airborne(self) -> bool:
        """The guard's swing target is still above the floor."""
        return self.position_m is not None and self.position_m[2] > self.config.touchdown_height_m

    def end(self) -> None:
        """The swing foot is down again."""
        self.position_m = None
        self.putting_down = False

    # -- accounting ----------------------------------------------------------------------------
    def account(self, limited: bool) -> None:
        """Count this tick: ``limited`` if the swing was slowed, held, lowered or postponed."""
        if limited:
            self.swing_limited_s += self.dt_s
            if not self._limited_last:
                self.guard_events += 1
        self._limited_last = limited

    def report(self) -> dict[str, float | int]:
        """``swing_limited_s`` and ``guard_events`` so far."""
        return {
            "swing_limited_s": round(self.swing_limited_s, 4),
            "guard_events": self.guard_events,
        }


def _level(rotation: np.ndarray) -> np.ndarray:
    """The rotation about the vertical with ``rotation``'s yaw."""
    return pin.utils.rpyToMatrix(0.0, 0.0, math.atan2(rotation[1, 0], rotation[0, 0]))


def _ramp(x: float, zero_at: float, one_at: float) -> float:
    """``clip((x - zero_at) / (one_at - zero_at), 0, 1)``."""
    return min(1.0, max(0.0, (x - zero_at) / (one_at - zero_at)))


def _clip_norm(v: np.ndarray, bound: float) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v if n <= bound or n == 0.0 else v * (bound / n)
