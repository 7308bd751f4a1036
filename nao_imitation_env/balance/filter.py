"""The balance filter: turns the retargeted CoM reference into one whose ZMP stays supported.

Every control tick :meth:`BalanceFilter.step` takes the CoM reference ``r`` (xy, m, in the frame of
the support polygon, normally the support frame), the support polygon ``S`` the robot stands on, a
bounded residual ``delta`` (from the learned policy; clipped per axis to
``[-residual_bound_m, residual_bound_m]``) and returns the corrected CoM reference (position,
velocity, acceleration) and its ZMP. The filter is an LIPM (see :mod:`.lipm`) driven by the ZMP:

    c_ddot = omega^2 (c - p),   omega = sqrt(g / z_c),   xi = c + c_dot / omega (the DCM)

Sets (all inward offsets of ``S``):
    Z = S shrunk by ``zmp_margin_m``                         where the ZMP may be;
    D = S shrunk by ``max(zmp_margin_m, com_margin_m)``      where the DCM is kept.

One tick, with the state ``(c, c_dot)`` at this tick:

1. Reference: ``r' = r + clip(delta)``, held at the last finite value if ``r`` is NaN/Inf, then
   projected onto ``D`` (or, during a weight transfer, onto the ``target_polygon`` shrunk by
   ``transfer_margin_m``, then onto ``D``). Adding the residual *before* the projection means the
   policy can move the CoM but never push it or the ZMP out of the polygon.
2. Desired ZMP. Reactive mode (no future frames): a critically damped tracking law
   ``c_ddot_des = w_n^2 (r' - c) + 2 w_n (r_dot' - c_dot)`` (``r_dot'`` the reference's backward
   difference, optional) inverted through the LIPM, ``p_des = c - c_ddot_des / omega^2``. Preview
   mode (a window of future references): ``p_des`` from the receding-horizon least squares of
   :mod:`.preview`.
3. Clamp: ``p_1 = proj_Z(p_des)``.
4. DCM guard. Over a step ``dt`` with the ZMP held, ``xi+ = p + e^(omega dt) (xi - p)``. If
   ``xi+`` would leave ``D``, the ZMP becomes the point nearest to ``p_des`` of
   ``Z`` intersected with ``{p : xi+(p) in D}`` (half-planes ``-A_D p <= (b_D - e^(omega dt) A_D xi)
   / (e^(omega dt) - 1)``), found exactly by :func:`.halfplanes.project_to_halfplanes`.
   ``p = xi`` (ZMP under the DCM) is always in that set when ``xi`` is in ``D`` (as ``D`` is
   inside ``Z``), so ``D`` is invariant.
5. Advance the state exactly (ZMP held over ``dt``).

Guarantees: the commanded ZMP is in ``Z`` at every tick. While ``xi`` stays in ``D`` (guaranteed
by step 4) and the CoM starts in ``D``, the CoM stays in ``D`` for all time, because
``c_dot = omega (xi - c)`` makes ``c`` a running convex combination of past DCMs. The ZMP of the
sampled output by second differences is the mean of the two adjacent commanded ZMPs up to a
relative error ``2 (cosh(omega dt) - 1) / (omega dt)^2 - 1`` (about 1e-3 at 50 Hz) of ``|c - p|``.

Support switches: when the polygon changes, ``D`` changes. A switch is safe when ``xi`` lies in
the new ``D`` (what :class:`~nao_imitation_env.balance.support_phase.LiftOffGate` checks before a
foot lifts: first the CoM is driven into the stance foot with ``target_polygon`` while the ZMP
still uses the double-support polygon). If the state is not viable (the DCM outside ``D``: a
switch the gate did not allow, a ``reset`` outside the polygon), no ZMP in ``Z`` can bring it
back; the filter then resets the velocity so that ``xi = proj_D(xi)``, keeping the CoM position
continuous, and reports ``state_reset`` (the ZMP of that one tick is not physical). The CoM then
converges into ``D`` with time constant ``1 / omega``.

Frames: the state is kept in the coordinates of the inputs. When the caller re-expresses the
inputs in another frame (the support frame moving to the stance foot), call
:meth:`BalanceFilter.change_frame` at the same tick so the state follows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.balance.errors import BalanceInputError
from nao_imitation_env.balance.halfplanes import project_to_halfplanes
from nao_imitation_env.balance.lipm import GRAVITY_M_S2, natural_frequency
from nao_imitation_env.balance.planar import as_pose
from nao_imitation_env.balance.preview import preview_gains
from nao_imitation_env.balance.support_polygon import SupportPolygon

#: Slack (m) when testing whether the DCM is inside ``D``.
_INSIDE_TOL_M = 1e-9


@dataclass(frozen=True)
class BalanceFilterConfig:
    """Parameters of :class:`BalanceFilter` (SI units).

    Attributes:
        com_height_m: LIPM height ``z_c`` of the CoM above the floor (NAO stands at about 0.26 m
            with slightly bent knees; 0.2766 m with straight legs).
        gravity_m_s2: ``g``.
        zmp_margin_m: the ZMP stays in the support polygon shrunk by this.
        com_margin_m: the CoM (and DCM) stay in the polygon shrunk by ``max(this, zmp_margin_m)``.
        transfer_margin_m: during a weight transfer the reference is projected into the target
            (stance) polygon shrunk by this; keep it larger than the lift-off gate's margin so the
            CoM passes the gate in finite time.
        residual_bound_m: per-axis bound of the external residual (the policy's action).
        tracking_frequency_rad_s: ``w_n`` of the reactive, critically damped tracking law.
        velocity_feedforward: add the reference's backward-difference velocity to the law.
        max_reference_speed_m_s: bound on that feedforward speed (rejects stream jumps).
        preview_horizon_s: look-ahead of the preview least squares; ``N = round(this / dt)``
            steps (30 at 50 Hz); a shorter window is padded with its last reference.
        preview_zmp_weight: ``rho`` of the preview least squares.
        preview_terminal_weight: ``w_T`` on the horizon's DCM.
        max_dt_s: longest accepted control period.
    """

    com_height_m: float = 0.26
    gravity_m_s2: float = GRAVITY_M_S2
    zmp_margin_m: float = 0.012
    com_margin_m: float = 0.015
    transfer_margin_m: float = 0.028
    residual_bound_m: float = 0.02
    tracking_frequency_rad_s: float = 6.0
    velocity_feedforward: bool = True
    max_reference_speed_m_s: float = 0.5
    preview_horizon_s: float = 0.6
    preview_zmp_weight: float = 0.1
    preview_terminal_weight: float = 10.0
    max_dt_s: float = 0.1

    def __post_init__(self) -> None:
        positive = (
            "com_height_m",
            "gravity_m_s2",
            "tracking_frequency_rad_s",
            "max_dt_s",
            "preview_horizon_s",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise BalanceInputError(f"BalanceFilterConfig.{name} must be > 0, got {value!r}")
        non_negative = (
            "zmp_margin_m",
            "com_margin_m",
            "transfer_margin_m",
            "residual_bound_m",
            "max_reference_speed_m_s",
            "preview_zmp_weight",
            "preview_terminal_weight",
        )
        for name in non_negative:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise BalanceInputError(f"BalanceFilterConfig.{name} must be >= 0, got {value!r}")


@dataclass(frozen=True)
class BalanceOutput:
    """One tick of the balance filter. Arrays are (2,) xy in the input frame, SI units.

    Attributes:
        com_m, com_velocity_m_s, com_acceleration_m_s2: the corrected CoM reference at this tick.
        zmp_m: its ZMP, ``com - (z_c / g) com_acceleration``, inside the shrunk polygon.
        dcm_m: its DCM ``com + com_velocity / omega``.
        com_next_m: the CoM reference at the next tick (what a velocity-level solver aims at).
        reference_m: the reference tracked: input (or held) + residual, projected.
        residual_m: the residual applied, after clipping.
        reference_held: the input was not finite; the last finite one was used.
        residual_rejected: the residual was not finite; zero was used.
        residual_clipped: the residual exceeded its bound and was clipped.
        reference_projected: the reference + residual lay outside the allowed region.
        zmp_clamped: the desired ZMP lay outside the ZMP polygon.
        dcm_guard_active: the DCM guard moved the ZMP to keep the DCM inside.
        state_reset: the state was not viable and its velocity was reset (see module doc).
        polygon_collapsed: a margin emptied the polygon; it acts as a single point.
        preview_used: the preview least squares chose the desired ZMP.
    """

    com_m: np.ndarray
    com_velocity_m_s: np.ndarray
    com_acceleration_m_s2: np.ndarray
    zmp_m: np.ndarray
    dcm_m: np.ndarray
    com_next_m: np.ndarray
    reference_m: np.ndarray
    residual_m: np.ndarray
    reference_held: bool = False
    residual_rejected: bool = False
    residual_clipped: bool = False
    reference_projected: bool = False
    zmp_clamped: bool = False
    dcm_guard_active: bool = False
    state_reset: bool = False
    polygon_collapsed: bool = False
    preview_used: bool = False


def _pair(value: np.ndarray, name: str) -> tuple[float, float]:
    """``value`` as two floats (may be NaN); raises unless it has shape (2,)."""
    if isinstance(value, np.ndarray) and value.shape == (2,):
        return float(value[0]), float(value[1])
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise BalanceInputError(f"{name} must be an (x, y) array of shape (2,), got {arr.shape}")
    return float(arr[0]), float(arr[1])


def _finite_pair(value: np.ndarray, name: str) -> tuple[float, float]:
    x, y = _pair(value, name)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise BalanceInputError(f"{name} must be finite, got {[x, y]}")
    return x, y


class BalanceFilter:
    """LIPM balance filter with a clamped ZMP input and a DCM guard (see the module docstring).

    Deterministic: the output depends only on the configuration and the sequence of inputs.
    """

    def __init__(self, config: BalanceFilterConfig | None = None) -> None:
        self.config = config if config is not None else BalanceFilterConfig()
        self.omega_rad_s = natural_frequency(self.config.com_height_m, self.config.gravity_m_s2)
        self.reset()

    # -- state --------------------------------------------------------------------------------
    # The hot path works on plain floats: numpy's per-call overhead dominates on 2-vectors.
    def reset(
        self, com_m: np.ndarray | None = None, com_velocity_m_s: np.ndarray | None = None
    ) -> None:
        """Forget the state. With ``com_m`` the filter starts there (velocity default zero);
        without it, at the first tick's reference projected into the polygon."""
        com = vel = None
        if com_m is not None:
            com = _finite_pair(com_m, "reset com_m")
        if com_velocity_m_s is not None:
            vel = _finite_pair(com_velocity_m_s, "reset com_velocity_m_s")
        self._com: tuple[float, float] | None = com
        self._vel: tuple[float, float] = vel if vel is not None else (0.0, 0.0)
        self._last_valid_ref: tuple[float, float] | None = None
        self._prev_target: tuple[float, float] | None = None
        self._dt_prev = 0.0

    @property
    def com_m(self) -> np.ndarray | None:
        """CoM of the next tick (None before the first step)."""
        return None if self._com is None else np.array(self._com)

    @property
    def com_velocity_m_s(self) -> np.ndarray:
        """CoM velocity of the next tick."""
        return np.array(self._vel)

    @property
    def dcm_m(self) -> np.ndarray | None:
        """DCM of the next tick, ``com + com_velocity / omega`` (None before the first step);
        what :class:`~nao_imitation_env.balance.support_phase.LiftOffGate` checks."""
        if self._com is None:
            return None
        w = self.omega_rad_s
        return np.array([self._com[0] + self._vel[0] / w, self._com[1] + self._vel[1] / w])

    def change_frame(self, old_frame_in_new: np.ndarray) -> None:
        """Re-express the state in a new frame; ``old_frame_in_new`` is the planar pose
        (x_m, y_m, yaw_rad) of the frame used so far, in the new frame."""
        x, y, yaw = (float(v) for v in as_pose(old_frame_in_new, "old_frame_in_new"))
        c, s = math.cos(yaw), math.sin(yaw)

        def point(p: tuple[float, float] | None) -> tuple[float, float] | None:
            return None if p is None else (c * p[0] - s * p[1] + x, s * p[0] + c * p[1] + y)

        self._com = point(self._com)
        self._vel = (c * self._vel[0] - s * self._vel[1], s * self._vel[0] + c * self._vel[1])
        self._last_valid_ref = point(self._last_valid_ref)
        self._prev_target = point(self._prev_target)

    # -- one tick -----------------------------------------------------------------------------
    def step(
        self,
        com_reference_m: np.ndarray,
        polygon: SupportPolygon,
        dt_s: float,
        *,
        residual_m: np.ndarray | None = None,
        target_polygon: SupportPolygon | None = None,
        preview_m: np.ndarray | None = None,
    ) -> BalanceOutput:
        """Advance one control period.

        Args:
            com_reference_m: (2,) retargeted CoM reference at this tick; NaN/Inf are held over.
            polygon: the support polygon the robot stands on now (the ZMP's polygon).
            dt_s: control period, time from this tick to the next (0 < dt <= ``max_dt_s``).
            residual_m: (2,) external correction of the reference, clipped to the bound.
            target_polygon: during a weight transfer, the polygon the CoM must move into (the
                stance foot); the ZMP still uses ``polygon``.
            preview_m: (M, 2) references of the next M ticks (recordings); enables preview mode.
        """
        cfg = self.config
        # Validate everything before touching the state, so a bad call changes nothing.
        dt = float(dt_s)
        if not (math.isfinite(dt) and 0.0 < dt <= cfg.max_dt_s):
            raise BalanceInputError(f"dt_s must be in (0, {cfg.max_dt_s}] s, got {dt_s!r}")
        if not isinstance(polygon, SupportPolygon):
            raise BalanceInputError(f"polygon must be a SupportPolygon, got {type(polygon)!r}")
        if target_polygon is not None and not isinstance(target_polygon, SupportPolygon):
            raise BalanceInputError("target_polygon must be a SupportPolygon or None")
        window = None if preview_m is None else np.asarray(preview_m, dtype=float)
        if window is not None and (window.ndim != 2 or window.shape[1] != 2):
            raise BalanceInputError(f"preview_m must be (M, 2) references, got {window.shape}")
        rx, ry = _pair(com_reference_m, "com_reference_m")
        dx, dy, rejected, clipped = self._bounded_residual(residual_m)
        w = self.omega_rad_s
        w2 = w * w

        # 1. Reference: hold over invalid input, add the bounded residual, project.
        held = not (math.isfinite(rx) and math.isfinite(ry))
        if held:
            if self._last_valid_ref is not None:
                rx, ry = self._last_valid_ref
            elif self._com is not None:
                rx, ry = self._com
            else:
                rx, ry = (target_polygon or polygon)._centroid_xy()
        else:
            self._last_valid_ref = (rx, ry)
        wx, wy = rx + dx, ry + dy
        zmp_poly = polygon.shrink(cfg.zmp_margin_m)
        dcm_poly = polygon.shrink(max(cfg.zmp_margin_m, cfg.com_margin_m))
        if target_polygon is None:
            tx, ty = dcm_poly.project_xy(wx, wy)
        else:
            tx, ty = target_polygon.shrink(cfg.transfer_margin_m).project_xy(wx, wy)
            tx, ty = dcm_poly.project_xy(tx, ty)
        projected = abs(tx - wx) > 1e-12 or abs(ty - wy) > 1e-12

        if self._com is None:
            self._com, self._vel = dcm_poly.project_xy(tx, ty), (0.0, 0.0)
        (cx, cy), (vx, vy) = self._com, self._vel

        # Viability: the DCM must be in D, else no ZMP in Z can keep it bounded.
        xx, xy = cx + vx / w, cy + vy / w
        state_reset = not dcm_poly.contains_xy(xx, xy, _INSIDE_TOL_M)
        if state_reset:
            xx, xy = dcm_poly.project_xy(xx, xy)
            vx, vy = w * (xx - cx), w * (xy - cy)

        # 2. Desired ZMP.
        preview_used = window is not None
        if preview_used:
            px, py = self._preview_zmp(cx, cy, vx, vy, tx, ty, dx, dy, window, dcm_poly,
                                       target_polygon, dt)  # fmt: skip
        else:
            wn = cfg.tracking_frequency_rad_s
            fx, fy = self._reference_velocity(tx, ty, held)
            ax = wn * wn * (tx - cx) + 2.0 * wn * (fx - vx)
            ay = wn * wn * (ty - cy) + 2.0 * wn * (fy - vy)
            px, py = cx - ax / w2, cy - ay / w2
        self._prev_target = None if held else (tx, ty)
        self._dt_prev = dt

        # 3. Clamp into Z.
        zx, zy = zmp_poly.project_xy(px, py)
        zmp_clamped = abs(zx - px) > 1e-12 or abs(zy - py) > 1e-12

        # 4. DCM guard: keep xi+ = p + e^(omega dt) (xi - p) inside D, i.e. with
        #    g = e^(omega dt) - 1: -A_D p <= (b_D - (1 + g) A_D xi) / g, and p in Z.
        growth = math.exp(w * dt) - 1.0
        guard = not dcm_poly.contains_xy(
            xx + growth * (xx - zx), xy + growth * (xy - zy), _INSIDE_TOL_M
        )
        if guard:
            normals, offsets = dcm_poly.normals, dcm_poly.offsets_m
            rows = np.concatenate([zmp_poly.normals, -normals])
            bounds = np.concatenate(
                [zmp_poly.offsets_m, (offsets - (1.0 + growth) * (normals @ (xx, xy))) / growth]
            )
            safe = project_to_halfplanes(np.array([px, py]), rows, bounds, _INSIDE_TOL_M)
            # Empty only if D is not inside Z (a polygon smaller than its margins): ZMP under xi.
            zx, zy = (float(safe[0]), float(safe[1])) if safe is not None else (
                zmp_poly.project_xy(xx, xy))  # fmt: skip

        # 5. Output this tick and advance exactly (ZMP held over dt).
        ch, sh = math.cosh(w * dt), math.sinh(w * dt)
        ex, ey = cx - zx, cy - zy
        nx, ny = zx + ex * ch + vx * sh / w, zy + ey * ch + vy * sh / w
        out = BalanceOutput(
            com_m=np.array([cx, cy]),
            com_velocity_m_s=np.array([vx, vy]),
            com_acceleration_m_s2=np.array([w2 * ex, w2 * ey]),
            zmp_m=np.array([zx, zy]),
            dcm_m=np.array([xx, xy]),
            com_next_m=np.array([nx, ny]),
            reference_m=np.array([tx, ty]),
            residual_m=np.array([dx, dy]),
            reference_held=held,
            residual_rejected=rejected,
            residual_clipped=clipped,
            reference_projected=projected,
            zmp_clamped=zmp_clamped,
            dcm_guard_active=guard,
            state_reset=state_reset,
            polygon_collapsed=zmp_poly.collapsed or dcm_poly.collapsed,
            preview_used=preview_used,
        )
        self._com = (nx, ny)
        self._vel = (w * ex * sh + vx * ch, w * ey * sh + vy * ch)
        return out

    # -- pieces -------------------------------------------------------------------------------
    def _bounded_residual(self, residual_m: np.ndarray | None) -> tuple[float, float, bool, bool]:
        """(dx, dy, rejected, clipped): the residual clipped per axis; zero if not finite."""
        if residual_m is None:
            return 0.0, 0.0, False, False
        dx, dy = _pair(residual_m, "residual_m")
        if not (math.isfinite(dx) and math.isfinite(dy)):
            return 0.0, 0.0, True, False
        bound = self.config.residual_bound_m
        cx, cy = min(max(dx, -bound), bound), min(max(dy, -bound), bound)
        return cx, cy, False, (cx != dx or cy != dy)

    def _reference_velocity(self, tx: float, ty: float, held: bool) -> tuple[float, float]:
        cfg = self.config
        if not cfg.velocity_feedforward or held or self._prev_target is None:
            return 0.0, 0.0
        fx = (tx - self._prev_target[0]) / self._dt_prev
        fy = (ty - self._prev_target[1]) / self._dt_prev
        speed = math.hypot(fx, fy)
        if speed > cfg.max_reference_speed_m_s:
            scale = cfg.max_reference_speed_m_s / speed
            fx, fy = fx * scale, fy * scale
        return fx, fy

    def _preview_zmp(
        self,
        cx: float,
        cy: float,
        vx: float,
        vy: float,
        tx: float,
        ty: float,
        dx: float,
        dy: float,
        window: np.ndarray,
        dcm_poly: SupportPolygon,
        target_polygon: SupportPolygon | None,
        dt: float,
    ) -> tuple[float, float]:
        cfg = self.config
        n = max(1, round(cfg.preview_horizon_s / dt))
        gains = preview_gains(
            dt, self.omega_rad_s, n, cfg.preview_zmp_weight, cfg.preview_terminal_weight
        )
        refs = np.empty((n + 1, 2))
        refs[0] = (tx, ty)
        count = min(window.shape[0], n)
        refs[1 : count + 1] = window[:count] + (dx, dy)
        # Forward-fill rejected rows and pad a short window with its last reference.
        bad = ~np.all(np.isfinite(refs[1 : count + 1]), axis=1)
        for i in np.flatnonzero(bad):
            refs[i + 1] = refs[i]
        refs[count + 1 :] = refs[count]
        if target_polygon is not None:
            refs[1:] = target_polygon.shrink(cfg.transfer_margin_m).project(refs[1:])
        refs[1:] = dcm_poly.project(refs[1:])
        kc, kv = float(gains.state_gain[0]), float(gains.state_gain[1])
        p = gains.reference_gain @ refs
        return kc * cx + kv * vx + float(p[0]), kc * cy + kv * vy + float(p[1])
