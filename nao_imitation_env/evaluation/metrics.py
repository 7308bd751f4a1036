"""The metrics of DESIGN.md, accumulated tick by tick over one episode.

Fed each control tick with the simulator's :class:`~nao_imitation_env.transport.mujoco_sim.
GroundTruth` and what the controller aimed at (its ``last`` step info), an :class:`EpisodeMetrics`
computes, over the ticks from the start of the take until the end or the fall:

- ``fell`` / ``fall_time_s``: the first tick at which the torso origin is below
  FALL_HEIGHT_M (0.20 m; 0.333 standing), the torso tilts more than FALL_TILT_DEG (50 deg) from
  vertical, or a body other than the feet touches the floor; time since the take started, s.
- ``hand_error_mm``: mean over ticks and hands of ``||p_hand - p_hand_target||``, world.
- ``foot_error_mm``: mean over single-support ticks of ``||p_sole - p_sole_target||`` of the
  swing foot (None if the take has no single support).
- ``joint_rmse_deg``: ``sqrt(mean_{ticks, joints} (q - q_human)^2)`` over the joints the human
  maps (entries of ``q_human_rad`` that are NaN are left out), true joint angles.
- ``com_error_mm``: mean over ticks of ``||c_xy - c_ref_xy||``, world.
- ``zmp_margin_min_mm``: ``min_ticks d(p_cop)``, with ``d`` the signed distance (positive inside)
  of the measured centre of pressure to the support polygon: the hull of the sole corners of the
  feet that carry at least FOOT_LOADED_N. Ticks with no loaded foot are left out.
- ``step_ms_median``, ``step_ms_p99``: controller compute time per step, ms.
- ``stance_slip_mm`` (a diagnostic after the report's fields): the largest horizontal distance a
  foot's sole site moved while it carried at least FOOT_LOADED_N, from where it was when it
  became loaded (a stance foot that slides or turns under the robot).
- ``limit_violations``: commands sent outside a joint's position limits or moving faster than
  its velocity limit from the previous command (see :func:`command_within_limits`).

Each :meth:`EpisodeMetrics.add` also leaves that tick's values in :attr:`EpisodeMetrics.tick`
(TICK_METRIC_NAMES: hand, swing foot, joint and CoM errors, and ``zmp_margin_mm``, the CoP's
margin of this tick), which the Gymnasium environment reports and rewards.

Ticks after a fall are ignored: errors describe the tracking while the robot was up. Ticks of
the settle time after the take (``settling=True``: the robot holds the take's last frame) count
for ``fell``, ``limit_violations``, ``zmp_margin_min_mm`` and ``stance_slip_mm``, not for the
tracking errors or the step times. Metrics with no data are None (``null`` in JSON), never a
made-up number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from nao_imitation_env.balance.errors import BalanceInputError
from nao_imitation_env.balance.support_polygon import SupportPolygon
from nao_imitation_env.control.safety import command_within_limits
from nao_imitation_env.evaluation.report import EPISODE_FIELDS
from nao_imitation_env.robot.standing import FALL_TILT_DEG, FALL_TORSO_HEIGHT_M
from nao_imitation_env.transport.mujoco_sim import GroundTruth

#: Torso origin below this height (m) is a fall; tilt above this angle (deg) is a fall (the
#: same thresholds as ``nao-imitate stand``).
FALL_HEIGHT_M = FALL_TORSO_HEIGHT_M
#: A foot carrying at least this normal force (N, ~2% of NAO's weight) supports the robot.
FOOT_LOADED_N = 1.0

#: Per-tick metrics (DESIGN.md names; ``zmp_margin_mm`` is this tick's value of what the episode
#: reports as ``zmp_margin_min_mm``). No timings: they are deterministic.
TICK_METRIC_NAMES: tuple[str, ...] = (
    "hand_error_mm",
    "foot_error_mm",
    "joint_rmse_deg",
    "com_error_mm",
    "zmp_margin_mm",
)

#: The per-episode metric names, in report order (report.json's fields without the episode's
#: identity and duration).
METRIC_NAMES: tuple[str, ...] = tuple(
    f for f in EPISODE_FIELDS if f not in ("take", "speed", "seed", "policy", "duration_s")
)


def fall_reason(truth: GroundTruth) -> str | None:
    """Why the robot counts as fallen at this tick (DESIGN.md's ``fell``), or None if it has not."""
    if truth.torso_height_m < FALL_HEIGHT_M:
        return f"torso origin at {truth.torso_height_m:.3f} m, below {FALL_HEIGHT_M} m"
    tilt_deg = math.degrees(truth.torso_tilt_rad)
    if tilt_deg > FALL_TILT_DEG:
        return f"torso tilted {tilt_deg:.0f} deg, over {FALL_TILT_DEG:.0f} deg"
    if truth.non_foot_contact:
        return f"{', '.join(truth.floor_contact_bodies)} touching the floor"
    return None


def measured_support_polygon(truth: GroundTruth) -> SupportPolygon | None:
    """Hull of the sole corners of the loaded feet (world), or None if no foot is loaded."""
    loaded = truth.foot_force_n >= FOOT_LOADED_N
    if not loaded.any():
        return None
    corners = truth.sole_corners_world_m[loaded].reshape(-1, 2)
    try:
        return SupportPolygon(corners, frame="world")
    except BalanceInputError:  # the corners are collinear (a foot on its edge): no polygon
        return None


@dataclass
class EpisodeTrace:
    """Per-tick series for plots (lists while recording; :meth:`arrays` stacks them).

    ``time_s`` since the take started; positions world, m; ``support_vertices`` one (n, 2)
    array per tick (empty (0, 2) when no foot is loaded); NaN where a value was not available.
    """

    time_s: list[float] = field(default_factory=list)
    com_xy_m: list[np.ndarray] = field(default_factory=list)
    com_ref_xy_m: list[np.ndarray] = field(default_factory=list)
    cop_xy_m: list[np.ndarray] = field(default_factory=list)
    zmp_ref_xy_m: list[np.ndarray] = field(default_factory=list)
    support_vertices: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> dict[str, Any]:
        """The series as arrays: ``time_s`` (K,) and (K, 2) for the others; vertices a list."""
        out: dict[str, Any] = {"time_s": np.asarray(self.time_s, dtype=float)}
        for name in ("com_xy_m", "com_ref_xy_m", "cop_xy_m", "zmp_ref_xy_m"):
            values = getattr(self, name)
            out[name] = np.asarray(values, dtype=float).reshape(-1, 2)
        out["support_vertices"] = list(self.support_vertices)
        return out


_NAN2 = np.full(2, np.nan)
_NO_VERTICES = np.zeros((0, 2))


class EpisodeMetrics:
    """Accumulates the DESIGN.md metrics of one episode (see the module docstring).

    Args:
        control_period_s: seconds between commands (for the velocity-limit check).
        start_time_s: simulation time at which the take starts (``fall_time_s`` counts from it).
        q_start_cmd_rad: (24,) the command in force before the first one recorded (the safety
            layer's starting pose), so the first command's velocity is checked too.
        record_trace: keep per-tick series for plots.
    """

    def __init__(
        self,
        control_period_s: float,
        start_time_s: float = 0.0,
        q_start_cmd_rad: np.ndarray | None = None,
        record_trace: bool = True,
    ) -> None:
        self.control_period_s = float(control_period_s)
        self.start_time_s = float(start_time_s)
        self._prev_cmd = None if q_start_cmd_rad is None else np.array(q_start_cmd_rad, float)
        self.trace = EpisodeTrace() if record_trace else None
        self.fell = False
        self.fall_time_s: float | None = None
        self.fall_reason: str | None = None
        self.ticks = 0
        self.last_time_s = self.start_time_s
        self.limit_violations = 0
        self._hand_sum_m = 0.0
        self._hand_n = 0
        self._foot_sum_m = 0.0
        self._foot_n = 0
        self._joint_sq_sum_rad2 = 0.0
        self._joint_n = 0
        self._com_sum_m = 0.0
        self._com_n = 0
        self._zmp_min_m = math.inf
        self._anchor_xy_m: list[np.ndarray | None] = [None, None]
        self._slip_max_m = 0.0
        self._step_ms: list[float] = []
        #: This tick's values of TICK_METRIC_NAMES (None where not available).
        self.tick: dict[str, float | None] = dict.fromkeys(TICK_METRIC_NAMES)

    def add(
        self,
        truth: GroundTruth,
        *,
        q_cmd_rad: np.ndarray | None = None,
        hand_targets_world_m: np.ndarray | None = None,
        swing_foot_target_world_m: np.ndarray | None = None,
        swing_side: str | None = None,
        q_human_rad: np.ndarray | None = None,
        com_ref_world_m: np.ndarray | None = None,
        zmp_ref_world_m: np.ndarray | None = None,
        step_ms: float | None = None,
        settling: bool = False,
    ) -> bool:
        """Record one tick; returns True once the robot has fallen (then further ticks are
        ignored).

        Args:
            truth: the simulator's state after the command took effect.
            q_cmd_rad: (24,) the command sent at this tick.
            hand_targets_world_m: (2, 3) left, right hand targets, world (NaN rows skipped).
            swing_foot_target_world_m: (3,) target of the swing foot's sole site, world.
            swing_side: ``"left"`` or ``"right"``: which foot swings (with the target above).
            q_human_rad: (24,) human-mapped joint angles (NaN = joint not mapped).
            com_ref_world_m: (2,) or (3,) CoM reference (its xy is used), world.
            zmp_ref_world_m: (2,) the balance filter's ZMP reference, world (plots only).
            step_ms: the controller's compute time for this step, ms.
            settling: a tick of the settle time after the take (falls, limits and the CoP
                margin count; the errors and step times do not).
        """
        if self.fell:
            return True
        tick = dict.fromkeys(TICK_METRIC_NAMES)
        self.tick = tick
        self.ticks += 1
        self.last_time_s = truth.time_s
        t_rel = truth.time_s - self.start_time_s
        if q_cmd_rad is not None:
            if not command_within_limits(q_cmd_rad, self._prev_cmd, self.control_period_s):
                self.limit_violations += 1
            self._prev_cmd = np.array(q_cmd_rad, dtype=float)
        # Settle ticks count for falls, limits and the CoP margin, not for the errors or the
        # step times; this tick's values (``tick``) are reported all the same.
        track = not settling
        if step_ms is not None and math.isfinite(step_ms) and track:
            self._step_ms.append(float(step_ms))

        if hand_targets_world_m is not None:
            err = np.linalg.norm(truth.hand_world_m - np.asarray(hand_targets_world_m), axis=1)
            err = err[np.isfinite(err)]
            if track:
                self._hand_sum_m += float(err.sum())
                self._hand_n += err.size
            if err.size:
                tick["hand_error_mm"] = 1000.0 * float(err.mean())
        if swing_foot_target_world_m is not None and swing_side in ("left", "right"):
            sole = truth.sole_world_m[0 if swing_side == "left" else 1]
            err = _norm(sole - np.asarray(swing_foot_target_world_m))
            tick["foot_error_mm"] = 1000.0 * err if math.isfinite(err) else None
            if math.isfinite(err) and track:
                self._foot_sum_m += err
                self._foot_n += 1
        if q_human_rad is not None:
            diff = truth.q_rad - np.asarray(q_human_rad, dtype=float)
            diff = diff[np.isfinite(diff)]
            sq = float(diff @ diff)
            if track:
                self._joint_sq_sum_rad2 += sq
                self._joint_n += diff.size
            if diff.size:
                tick["joint_rmse_deg"] = math.degrees(math.sqrt(sq / diff.size))
        com_ref_xy = _NAN2
        if com_ref_world_m is not None:
            com_ref_xy = np.asarray(com_ref_world_m, dtype=float)[:2]
            err = _norm(truth.com_world_m[:2] - com_ref_xy)
            tick["com_error_mm"] = 1000.0 * err if math.isfinite(err) else None
            if math.isfinite(err) and track:
                self._com_sum_m += err
                self._com_n += 1

        polygon = measured_support_polygon(truth)
        if polygon is not None and np.isfinite(truth.cop_world_m).all():
            margin = float(polygon.signed_distance(truth.cop_world_m))
            self._zmp_min_m = min(self._zmp_min_m, margin)
            tick["zmp_margin_mm"] = 1000.0 * margin
        for k in range(2):
            if truth.foot_force_n[k] < FOOT_LOADED_N:
                self._anchor_xy_m[k] = None
            elif self._anchor_xy_m[k] is None:
                self._anchor_xy_m[k] = truth.sole_world_m[k, :2].copy()
            else:
                slip = _norm(truth.sole_world_m[k, :2] - self._anchor_xy_m[k])
                self._slip_max_m = max(self._slip_max_m, slip)

        if self.trace is not None:
            tr = self.trace
            tr.time_s.append(t_rel)
            tr.com_xy_m.append(truth.com_world_m[:2].copy())
            tr.com_ref_xy_m.append(np.array(com_ref_xy, dtype=float))
            tr.cop_xy_m.append(truth.cop_world_m.copy())
            zmp = _NAN2 if zmp_ref_world_m is None else np.asarray(zmp_ref_world_m, float)[:2]
            tr.zmp_ref_xy_m.append(np.array(zmp, dtype=float))
            tr.support_vertices.append(
                _NO_VERTICES if polygon is None else polygon.vertices_m.copy()
            )

        reason = fall_reason(truth)
        if reason is not None:
            self.fell = True
            self.fall_time_s = t_rel
            self.fall_reason = reason
        return self.fell

    @property
    def duration_s(self) -> float:
        """Time from the take's start to the last recorded tick (the fall, if any), s."""
        return self.last_time_s - self.start_time_s

    def result(self) -> dict[str, Any]:
        """The metrics (METRIC_NAMES) plus ``duration_s``, ``ticks``, ``fall_reason`` and
        ``stance_slip_mm``."""
        steps = np.asarray(self._step_ms, dtype=float)
        return {
            "fell": self.fell,
            "fall_time_s": None if self.fall_time_s is None else round(self.fall_time_s, 4),
            "duration_s": round(self.duration_s, 4),
            "hand_error_mm": _mean_mm(self._hand_sum_m, self._hand_n),
            "foot_error_mm": _mean_mm(self._foot_sum_m, self._foot_n),
            "joint_rmse_deg": (
                None
                if self._joint_n == 0
                else math.degrees(math.sqrt(self._joint_sq_sum_rad2 / self._joint_n))
            ),
            "com_error_mm": _mean_mm(self._com_sum_m, self._com_n),
            "zmp_margin_min_mm": None if math.isinf(self._zmp_min_m) else 1000.0 * self._zmp_min_m,
            "step_ms_median": None if steps.size == 0 else float(np.median(steps)),
            "step_ms_p99": None if steps.size == 0 else float(np.percentile(steps, 99)),
            "limit_violations": self.limit_violations,
            "ticks": self.ticks,
            "fall_reason": self.fall_reason,
            "stance_slip_mm": 1000.0 * self._slip_max_m,
        }


def _norm(v: np.ndarray) -> float:
    """``np.linalg.norm`` of a vector, the same number (it is ``sqrt(v . v)``), without its
    call overhead."""
    return math.sqrt(float(v @ v))


def _mean_mm(total_m: float, count: int) -> float | None:
    return None if count == 0 else 1000.0 * total_m / count
