"""Support phases of the human, and when the robot may follow them (the lift-off gate).

States (:class:`~nao_imitation_env.balance.phase.SupportPhase`): ``DOUBLE`` (both feet down),
``LEFT`` (left foot down, right swinging), ``RIGHT`` (right down, left swinging).

**Human phase** (:class:`SupportPhaseDetector`). Each foot is *down* or *lifted*; the phase is
``DOUBLE`` if both are down, ``LEFT`` / ``RIGHT`` if only that foot is down, and is held when
neither is (a jump, or a tracking glitch: the robot cannot follow either). A foot changes state
only when its condition has held continuously for ``dwell_s`` (debounce), so jitter shorter than
that never flips the phase. The condition comes from:

* MVN foot contacts when the frame has them: the foot is down if its heel or toe flag is set;
* otherwise the foot's height ``h`` above its calibrated floor (the lower of the ankle point
  ``<Side>Foot`` and the ball point ``<Side>Toe``, each relative to its own height in the first
  ``calibration_s`` of the take, where the performer stands in the N-pose) and the vertical speed
  ``v`` of that point (least-squares slope of its height over the last ``speed_window_s``, so the
  speed noise does not grow with the frame rate):
  down -> lifted when ``h > lift_height_m``, or ``h > land_height_m`` and ``v > lift_speed_m_s``;
  lifted -> down when ``h < land_height_m`` and ``|v| < land_speed_m_s``.
  Hysteresis on height (``land < lift``) and speed replaces the thesis's single 200 mm threshold.
  Optionally (``floor_tracking_s``) the floor height of a point that is down and still follows
  its measured height slowly, so MVN's slow vertical drift does not accumulate.

**Robot phase** (:class:`LiftOffGate`). The robot may lift a foot (``DOUBLE`` -> single support)
only once its CoM (and DCM, if given) is over the other foot: inside the stance sole's polygon
shrunk by ``margin_m``. Until then it stays in ``DOUBLE`` and reports the stance foot as the CoM
target, so the balance filter moves the CoM there first. A request for ``DOUBLE`` is followed at
once (optionally only after the swing foot has touched down), and single support on one foot to
single support on the other passes through ``DOUBLE``.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.balance.errors import BalanceInputError
from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.balance.support_polygon import SupportPolygon
from nao_imitation_env.human.segments import NUM_SEGMENTS, segment_index

#: MVN segment indices of the four foot points, in the order used here:
#: left ankle, left ball, right ankle, right ball.
FOOT_POINT_SEGMENTS: tuple[int, int, int, int] = (
    segment_index("LeftFoot"),
    segment_index("LeftToe"),
    segment_index("RightFoot"),
    segment_index("RightToe"),
)
_FOOT_POINT_ROWS = np.array(FOOT_POINT_SEGMENTS)


@dataclass(frozen=True)
class SupportPhaseConfig:
    """Thresholds of :class:`SupportPhaseDetector` (m, m/s, s).

    The defaults leave room for what the real takes in ``../shared/mocap`` show with both feet
    flat: foot points rising up to 13 mm above their start height and vertical speeds up to
    0.09 m/s. A lift is reported about ``dwell_s`` after the foot passes ``lift_height_m`` (or
    ``land_height_m`` when rising fast), a landing ``dwell_s`` plus about ``speed_window_s`` after
    the foot comes to rest.
    """

    lift_height_m: float = 0.03
    land_height_m: float = 0.015
    lift_speed_m_s: float = 0.15
    land_speed_m_s: float = 0.10
    dwell_s: float = 0.05
    speed_window_s: float = 0.08
    calibration_s: float = 0.1
    floor_tracking_s: float | None = 3.0

    def __post_init__(self) -> None:
        values = {
            "lift_height_m": self.lift_height_m,
            "land_height_m": self.land_height_m,
            "lift_speed_m_s": self.lift_speed_m_s,
            "land_speed_m_s": self.land_speed_m_s,
            "dwell_s": self.dwell_s,
            "speed_window_s": self.speed_window_s,
            "calibration_s": self.calibration_s,
        }
        for name, value in values.items():
            if not (math.isfinite(value) and value >= 0.0):
                raise BalanceInputError(f"SupportPhaseConfig.{name} must be >= 0, got {value!r}")
        if not self.land_height_m < self.lift_height_m:
            raise BalanceInputError(
                "SupportPhaseConfig needs land_height_m < lift_height_m (hysteresis), got "
                f"{self.land_height_m} and {self.lift_height_m}"
            )
        if self.floor_tracking_s is not None and not self.floor_tracking_s > 0.0:
            raise BalanceInputError(
                f"SupportPhaseConfig.floor_tracking_s must be > 0 or None: {self.floor_tracking_s}"
            )


def _phase_of(left_down: bool, right_down: bool, previous: SupportPhase) -> SupportPhase:
    if left_down and right_down:
        return SupportPhase.DOUBLE
    if left_down:
        return SupportPhase.LEFT
    if right_down:
        return SupportPhase.RIGHT
    return previous


class SupportPhaseDetector:
    """Streaming human support-phase detector (see the module docstring for the rules).

    Feed it every frame in time order with :meth:`update` (or :meth:`update_frame`).
    """

    def __init__(
        self, config: SupportPhaseConfig | None = None, floor_z_m: np.ndarray | None = None
    ) -> None:
        """``floor_z_m`` (4,): heights (world z, m) of the left ankle, left ball, right ankle and
        right ball points when standing; without it they are measured over ``calibration_s``."""
        self.config = config if config is not None else SupportPhaseConfig()
        self._given_floor = None
        if floor_z_m is not None:
            floor = np.asarray(floor_z_m, dtype=float)
            if floor.shape != (4,) or not np.all(np.isfinite(floor)):
                raise BalanceInputError(f"floor_z_m must be 4 finite heights, got {floor!r}")
            self._given_floor = floor.copy()
        self.reset()

    def reset(self) -> None:
        """Forget everything (the calibration too, unless floor heights were given)."""
        self.phase = SupportPhase.DOUBLE
        self.foot_down = [True, True]
        self._pending_since: list[float | None] = [None, None]
        self._floor = None if self._given_floor is None else self._given_floor.copy()
        self._calibration: list[np.ndarray] = []
        self._calibration_start: float | None = None
        self._last_time: float | None = None
        self._history: deque[tuple[float, np.ndarray]] = deque()
        self._speed = np.zeros(4)
        #: (2,) heights of the left and right foot above their floor, m (NaN before calibration).
        self.foot_height_m = np.full(2, np.nan)
        #: (2,) vertical speeds of the lower point of each foot, m/s.
        self.foot_speed_m_s = np.zeros(2)
        #: "contacts" or "height": what decided the last frame.
        self.source = "height"
        #: True if the last frame was ignored (non-finite positions or time not increasing).
        self.rejected = False
        #: True while neither foot is down (the phase is held).
        self.airborne = False

    @property
    def calibrated(self) -> bool:
        return self._floor is not None

    @property
    def floor_z_m(self) -> np.ndarray | None:
        """(4,) current floor heights of the four foot points (None before calibration)."""
        return None if self._floor is None else self._floor.copy()

    def update_frame(self, frame) -> SupportPhase:
        """:meth:`update` from a :class:`~nao_imitation_env.human.frame.HumanFrame`."""
        return self.update(frame.time_s, frame.positions_world_m, frame.foot_contacts)

    def update(
        self,
        time_s: float,
        positions_world_m: np.ndarray,
        foot_contacts: np.ndarray | None = None,
    ) -> SupportPhase:
        """Phase after one frame.

        Args:
            time_s: frame time (s), increasing.
            positions_world_m: (23, 3) MVN segment origins, world frame, z up.
            foot_contacts: (4,) MVN flags left heel, left toe, right heel, right toe, or None.
        """
        pos = np.asarray(positions_world_m, dtype=float)
        if pos.shape != (NUM_SEGMENTS, 3):
            raise BalanceInputError(f"positions_world_m must be (23, 3), got {pos.shape}")
        contacts = self._contacts(foot_contacts)
        t = float(time_s)
        z = pos[_FOOT_POINT_ROWS, 2]
        if not (math.isfinite(t) and np.isfinite(z).all()) or (
            self._last_time is not None and t <= self._last_time
        ):
            self.rejected = True
            return self.phase
        self.rejected = False
        self._update_speed(t, z)
        if self._floor is None:
            self._calibrate(t, z)
        cfg = self.config
        self.source = "height" if contacts is None else "contacts"
        if self._floor is not None:
            heights = z - self._floor
            h = heights.tolist()
            lower = [0 if h[1] >= h[0] else 1, 2 if h[3] >= h[2] else 3]  # np.argmin's choice
            self.foot_height_m = heights[lower]
            self.foot_speed_m_s = self._speed[lower]
        elif contacts is None:
            self._last_time = t  # no floor yet: stay in the initial phase
            return self.phase
        for foot in (0, 1):
            if contacts is not None:
                down = bool(contacts[2 * foot] or contacts[2 * foot + 1])
                wants_change = down != self.foot_down[foot]
            else:
                h, v = self.foot_height_m[foot], self.foot_speed_m_s[foot]
                if self.foot_down[foot]:
                    wants_change = h > cfg.lift_height_m or (
                        h > cfg.land_height_m and v > cfg.lift_speed_m_s
                    )
                else:
                    wants_change = h < cfg.land_height_m and abs(v) < cfg.land_speed_m_s
            self._debounce(foot, wants_change, t)
        if self._floor is not None:
            self._track_floor(t, z, heights)
        self.airborne = not (self.foot_down[0] or self.foot_down[1])
        self.phase = _phase_of(self.foot_down[0], self.foot_down[1], self.phase)
        self._last_time = t
        return self.phase

    # -- pieces -------------------------------------------------------------------------------
    @staticmethod
    def _contacts(foot_contacts: np.ndarray | None) -> np.ndarray | None:
        if foot_contacts is None:
            return None
        flags = np.asarray(foot_contacts, dtype=float)
        if flags.shape != (4,):
            raise BalanceInputError(f"foot_contacts must have 4 flags, got shape {flags.shape}")
        if not np.isfinite(flags).all():
            return None  # unusable flags: fall back to heights for this frame
        return flags > 0.5

    def _update_speed(self, t: float, z: np.ndarray) -> None:
        """Least-squares slope of each point's height over the last ``speed_window_s``."""
        history = self._history
        history.append((t, z))
        while history and history[0][0] < t - self.config.speed_window_s - 1e-9:
            history.popleft()
        if len(history) < 2:
            self._speed = np.zeros(4)
            return
        times = np.array([sample[0] for sample in history])
        heights = np.array([sample[1] for sample in history])
        # The means as ``mean`` computes them (a sum, then a division by the count).
        n = len(history)
        centred = times - float(np.add.reduce(times)) / n
        mean_heights = np.add.reduce(heights, axis=0) / n
        self._speed = centred @ (heights - mean_heights) / float(centred @ centred)

    def _calibrate(self, t: float, z: np.ndarray) -> None:
        if self._calibration_start is None:
            self._calibration_start = t
        if t - self._calibration_start <= self.config.calibration_s:
            self._calibration.append(z)
        if t - self._calibration_start >= self.config.calibration_s:
            self._floor = np.median(np.array(self._calibration), axis=0)
            self._calibration = []

    def _debounce(self, foot: int, wants_change: bool, t: float) -> None:
        if not wants_change:
            self._pending_since[foot] = None
            return
        if self._pending_since[foot] is None:
            self._pending_since[foot] = t
        if t - self._pending_since[foot] >= self.config.dwell_s - 1e-9:
            self.foot_down[foot] = not self.foot_down[foot]
            self._pending_since[foot] = None

    def _track_floor(self, t: float, z: np.ndarray, heights: np.ndarray) -> None:
        tau = self.config.floor_tracking_s
        if tau is None or self._last_time is None or self._floor is None:
            return
        alpha = 1.0 - math.exp(-(t - self._last_time) / tau)
        cfg = self.config
        for point in range(4):
            still = abs(self._speed[point]) < cfg.land_speed_m_s
            if self.foot_down[point // 2] and still and heights[point] < cfg.land_height_m:
                self._floor[point] += alpha * (z[point] - self._floor[point])


def detect_support_phases(
    time_s: np.ndarray,
    positions_world_m: np.ndarray,
    foot_contacts: np.ndarray | None = None,
    *,
    config: SupportPhaseConfig | None = None,
    floor_z_m: np.ndarray | None = None,
) -> np.ndarray:
    """Support phase of every frame of a take: (T,) int8 codes (0 double, 1 left, 2 right).

    ``time_s`` (T,), ``positions_world_m`` (T, 23, 3), ``foot_contacts`` (T, 4) or None.
    """
    times = np.asarray(time_s, dtype=float)
    pos = np.asarray(positions_world_m, dtype=float)
    if pos.ndim != 3 or pos.shape[0] != times.shape[0]:
        raise BalanceInputError(f"positions {pos.shape} do not match {times.shape[0]} times")
    contacts = None if foot_contacts is None else np.asarray(foot_contacts)
    if contacts is not None and contacts.shape != (times.shape[0], 4):
        raise BalanceInputError(f"foot_contacts must be (T, 4), got {contacts.shape}")
    detector = SupportPhaseDetector(config, floor_z_m)
    out = np.empty(times.shape[0], dtype=np.int8)
    for k in range(times.shape[0]):
        out[k] = detector.update(times[k], pos[k], None if contacts is None else contacts[k])
    return out


@dataclass(frozen=True)
class GateDecision:
    """What the robot does this tick.

    Attributes:
        phase: the robot's support phase now (which polygon the ZMP uses, which feet are fixed).
        com_target: the stance foot the CoM must move over before a lift-off, else None; pass
            its sole polygon as the balance filter's ``target_polygon``.
        waiting: a lift-off is requested but the CoM is not over the stance foot yet.
        landing: double support is requested but the swing foot has not touched down yet.
    """

    phase: SupportPhase
    com_target: SupportPhase | None = None
    waiting: bool = False
    landing: bool = False


class LiftOffGate:
    """Lets the robot's support phase follow the requested (human) one safely (module doc)."""

    def __init__(self, margin_m: float = 0.02, touchdown_height_m: float = 0.002) -> None:
        """``margin_m``: how far inside the stance sole the CoM (and DCM) must be before the other
        foot may lift; keep it at least the balance filter's CoM margin so the switch is viable.
        ``touchdown_height_m``: swing-foot height below which it counts as landed."""
        if not (math.isfinite(margin_m) and margin_m >= 0.0):
            raise BalanceInputError(f"lift-off margin must be >= 0, got {margin_m!r}")
        if not (math.isfinite(touchdown_height_m) and touchdown_height_m >= 0.0):
            raise BalanceInputError(f"touchdown height must be >= 0, got {touchdown_height_m!r}")
        self.margin_m = float(margin_m)
        self.touchdown_height_m = float(touchdown_height_m)
        self.phase = SupportPhase.DOUBLE

    def reset(self, phase: SupportPhase = SupportPhase.DOUBLE) -> None:
        self.phase = SupportPhase(phase)

    @staticmethod
    def com_over_foot(
        com_m: np.ndarray,
        foot_polygon: SupportPolygon,
        margin_m: float,
        dcm_m: np.ndarray | None = None,
    ) -> bool:
        """Whether the CoM (and the DCM, if given) are inside ``foot_polygon`` shrunk by
        ``margin_m``."""
        region = foot_polygon.shrink(margin_m)
        if not region.contains(np.asarray(com_m, dtype=float)):
            return False
        return dcm_m is None or bool(region.contains(np.asarray(dcm_m, dtype=float)))

    def update(
        self,
        requested: SupportPhase,
        com_m: np.ndarray,
        left_polygon: SupportPolygon,
        right_polygon: SupportPolygon,
        *,
        dcm_m: np.ndarray | None = None,
        swing_foot_height_m: float | None = None,
    ) -> GateDecision:
        """Robot phase for this tick.

        Args:
            requested: the phase the human is in (from :class:`SupportPhaseDetector`).
            com_m: (2,) the robot's CoM reference (e.g. the balance filter's ``com_m``), in the
                frame of the polygons.
            left_polygon, right_polygon: each sole's polygon, same frame.
            dcm_m: (2,) the CoM reference's DCM; if given it must be over the foot too.
            swing_foot_height_m: the robot's swing foot height above the floor; if given, single
                support ends only once it is below ``touchdown_height_m``.
        """
        requested = SupportPhase(requested)
        if self.phase != SupportPhase.DOUBLE and requested != self.phase:
            # The swing foot comes down first, whatever comes next.
            landed = swing_foot_height_m is None or swing_foot_height_m <= self.touchdown_height_m
            if not landed:
                return GateDecision(self.phase, landing=True)
            self.phase = SupportPhase.DOUBLE
        if requested == SupportPhase.DOUBLE or requested == self.phase:
            return GateDecision(self.phase)
        stance = left_polygon if requested == SupportPhase.LEFT else right_polygon
        if self.com_over_foot(com_m, stance, self.margin_m, dcm_m):
            self.phase = requested
            return GateDecision(self.phase)
        return GateDecision(SupportPhase.DOUBLE, com_target=requested, waiting=True)
