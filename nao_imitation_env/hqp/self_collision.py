"""Self-collision avoidance: points (spheres) on one body kept outside capsules on others.

A *point* ``P`` is a sphere of radius ``r_p`` at ``p = o_F + R_F p_F`` (offset ``p_F`` fixed in
frame ``F``). A *capsule* ``K`` is the segment ``[a, b]`` (``a = o_G + R_G a_G``, likewise ``b``,
fixed in frame ``G``) swollen by radius ``r_k``. For each (point, capsule) pair, with

    t* = clip((p - a).(b - a) / |b - a|^2, 0, 1),   c = a + t* (b - a)   (closest point),
    d  = |p - c| - r_p - r_k - margin                                     (signed distance, m),
    n  = (p - c) / |p - c|                                                (unit, capsule -> p),

``d`` is the gap left beyond the margin and ``grad_p d = n``. Since ``n`` is normal to the
segment wherever ``0 < t* < 1`` (and ``d`` is continuous at the caps), the rate of ``d`` is

    d' = n^T (v_p - v_c) = n^T (J_p - J_c) v,

where ``J_p`` is the ``LOCAL_WORLD_ALIGNED`` translational Jacobian of the point ``p`` moving
with ``F`` and ``J_c`` the one of ``c`` moving with ``G`` (a point ``x`` on frame ``F`` has
``J_x = J_v - [x - o_F]_x J_w``). The step ``v dt`` must not close the gap faster than a
fraction ``gain`` of it per tick (a velocity-damper, as in Kanoun et al. 2011):

    n^T (J_p - J_c) v dt >= -gain * d    <=>    C v >= lb,  C = n^T (J_p - J_c),
                                                             lb = -gain * d / dt,

so a pair already inside its margin (``d < 0``) is pushed out at ``gain * |d|`` per tick.
Pairs with ``d`` above ``activation_m`` are far apart: their rows get ``lb = -inf`` (always
hold) so that the row count, and with it the solver's dimensions, never changes. Their ``C``
rows are still computed: a tick's cost is dominated by the number of numpy calls, not by the
row count, and selecting the near rows would take more calls than it saves.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Constraint, check_gain

# The geometry keeps coordinates in the order x, z, y (rows of its (3, m) arrays): a sum over
# them, (x + z) + y, then rounds as np.einsum's 3-term dot product, which this module used
# before, so its results stayed bit-identical.
_XZY = np.array([0, 2, 1])
# Rows of [p; n] (6, m), so stored, giving n in xyz order, then p[YZX], p[ZXY], n[ZXY],
# n[YZX]: p x n = p[YZX] n[ZXY] - p[ZXY] n[YZX].
_ROW_TAKE = np.array([3, 5, 4, 2, 1, 0, 1, 0, 2, 4, 3, 5, 5, 4, 3])


@dataclass(frozen=True)
class CollisionPoint:
    """A sphere fixed in a pinocchio frame.

    Attributes:
        frame: pinocchio frame name.
        offset_m: (3,) centre in that frame, m.
        radius_m: sphere radius, m (0 for a bare point).
    """

    frame: str
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float = 0.0


@dataclass(frozen=True)
class Capsule:
    """A capsule fixed in a pinocchio frame: segment ``start_m``-``end_m`` swollen by ``radius_m``.

    Attributes:
        frame: pinocchio frame name.
        start_m, end_m: (3,) segment end points in that frame, m.
        radius_m: capsule radius, m.
    """

    frame: str
    start_m: tuple[float, float, float]
    end_m: tuple[float, float, float]
    radius_m: float


class SelfCollisionConstraint(Constraint):
    """Keep every (point, capsule) pair of ``pairs`` at least ``margin_m`` apart.

    Args:
        model: pinocchio model holding the frames.
        points: spheres to keep out.
        capsules: capsules to keep them out of.
        pairs: ``(i_point, j_capsule)`` index pairs, one constraint row each; default every
            combination.
        margin_m: extra gap kept beyond the radii.
        activation_m: pairs with a gap ``d`` larger than this produce no constraint (inf:
            every pair always does).
        gain: fraction of the gap the step may close, in (0, 1].
        slack_weight: weight of the violation outside the hard level.
    """

    configuration_only = True

    def __init__(
        self,
        model: pin.Model,
        points: Sequence[CollisionPoint],
        capsules: Sequence[Capsule],
        pairs: Sequence[tuple[int, int]] | None = None,
        *,
        margin_m: float = 0.01,
        activation_m: float = 0.05,
        gain: float = 0.5,
        slack_weight: float = 1e4,
        name: str = "self_collision",
    ) -> None:
        self.points = tuple(points)
        self.capsules = tuple(capsules)
        if pairs is None:
            pairs = [(i, j) for i in range(len(self.points)) for j in range(len(self.capsules))]
        self.pairs = tuple((int(i), int(j)) for i, j in pairs)
        if not self.pairs:
            raise HqpError(f"{name}: no (point, capsule) pairs")
        for i, j in self.pairs:
            if not (0 <= i < len(self.points) and 0 <= j < len(self.capsules)):
                raise HqpError(f"{name}: pair ({i}, {j}) is out of range")
        if margin_m < 0 or not np.isfinite(margin_m):
            raise HqpError(f"{name}: margin_m must be finite and >= 0, got {margin_m}")
        if not activation_m >= 0:  # inf (every pair always active) is allowed; NaN is not
            raise HqpError(f"{name}: activation_m must be >= 0, got {activation_m}")
        super().__init__(len(self.pairs), slack_weight, name)
        self.margin_m = float(margin_m)
        self.activation_m = float(activation_m)
        self.gain = check_gain(gain, name)
        point_fid = [self._frame(model, pt.frame) for pt in self.points]
        capsule_fid = [self._frame(model, cap.frame) for cap in self.capsules]
        # Every distinct frame once: placements and Jacobians are gathered per frame per tick.
        self._fids = sorted(set(point_fid) | set(capsule_fid))
        slot = {f: k for k, f in enumerate(self._fids)}
        self._point_slot = np.array([slot[f] for f in point_fid])
        self._capsule_slot = np.array([slot[f] for f in capsule_fid])
        # Homogeneous local coordinates (4, n_l) of every point, then every capsule's start and
        # end. With the frames' 4x4 placements stacked into H (4 n_f, 4), H @ local holds every
        # local point in every frame; entry (4 slot + i, l) is coordinate i of l in its own.
        n_p, n_k = len(self.points), len(self.capsules)
        local = np.array(
            [pt.offset_m for pt in self.points]
            + [c.start_m for c in self.capsules]
            + [c.end_m for c in self.capsules],
            dtype=float,
        )
        self._local = np.vstack([local.T, np.ones(len(local))])
        local_slot = np.concatenate([self._point_slot, self._capsule_slot, self._capsule_slot])
        n_l = len(local)

        def flat(cols: np.ndarray) -> np.ndarray:  # (3, m) flat indices into H @ local
            return (4 * local_slot[cols] + _XZY[:, None]) * n_l + cols

        n_f = len(self._fids)
        # (n_f, nv) 1 where velocity j moves frame k (its joint's support), else 0.
        self._support = np.zeros((n_f, model.nv))
        for k, f in enumerate(self._fids):
            for joint in model.supports[model.frames[f].parentJoint]:
                if joint > 0:  # 0 is the universe
                    jm = model.joints[joint]
                    self._support[k, jm.idx_v : jm.idx_v + jm.nv] = 1.0
        self._ub = np.full(self.n_rows, np.inf)
        self._d = np.full(self.n_rows, np.inf)
        self._pi = np.array([i for i, _ in self.pairs])
        self._cj = np.array([j for _, j in self.pairs])
        # Per pair (columns), its point, capsule start and capsule end in the flattened
        # H @ local (coordinates x, z, y), stacked (3, 3, m) so that one gather fetches all.
        self._flat_pab = np.stack(
            [flat(self._pi), flat(n_p + self._cj), flat(n_p + n_k + self._cj)]
        )
        # 1 / |b - a|^2 of each pair's capsule segment (fixed in its frame; 0 for a sphere).
        seg = np.array([np.subtract(c.end_m, c.start_m) for c in self.capsules]).reshape(-1, 3)
        len2 = (seg * seg).sum(axis=1)[self._cj]
        self._inv_len2 = np.divide(1.0, len2, out=np.zeros_like(len2), where=len2 > 0)
        # The placements of self._fids, kept between ticks (see _placements).
        self._data: pin.Data | None = None
        self._frames: list[pin.SE3] = []
        # Per pair: the point frame's support minus the capsule frame's (+1 moves the point
        # only, -1 the capsule only, 0 both or neither).
        self._support_diff = (
            self._support[self._point_slot[self._pi]] - self._support[self._capsule_slot[self._cj]]
        )
        self._radii = (
            np.array([self.points[i].radius_m + self.capsules[j].radius_m for i, j in self.pairs])
            + self.margin_m
        )

    def _frame(self, model: pin.Model, name: str) -> int:
        for frame_type in (pin.FrameType.OP_FRAME, pin.FrameType.BODY):
            if model.existFrame(name, frame_type):
                return model.getFrameId(name, frame_type)
        raise HqpError(f"{self.name}: no site or body frame {name!r} in model {model.name!r}")

    # -- geometry ---------------------------------------------------------------------------
    def _placements(self, state: KinematicState) -> list[pin.SE3]:
        """The world placements of ``self._fids`` in ``state``'s data.

        pinocchio's ``data.oMf[f]`` is a reference to the entry, which every kinematics update
        overwrites in place, so the references are fetched once per data object."""
        if state.data is not self._data:
            placements = state.data.oMf
            self._frames = [placements[f] for f in self._fids]
            self._data = state.data
        return self._frames

    def _geometry(self, state: KinematicState) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(d, dist, pdx)`` of every pair: gaps (m,), ``|p - c|`` (m,), and (3, 3, m) with
        ``pdx[0]`` the points ``p``, ``pdx[1]`` = ``p - c`` (world, m; coordinates x, z, y
        along axis 1; ``pdx[2]`` scratch)."""
        hom = np.concatenate([frame.homogeneous for frame in self._placements(state)])
        pdx = np.dot(hom, self._local).take(self._flat_pab)  # (4 n_f, 4) @ (4, n_l), gathered
        p, delta, ab = pdx  # delta = a, ab = b so far
        np.subtract(ab, delta, out=ab)
        np.subtract(p, delta, out=delta)
        t = np.add.reduce(delta * ab)  # ufunc reduce: no Python layer of ndarray.sum
        t *= self._inv_len2
        np.minimum(np.maximum(t, 0.0, out=t), 1.0, out=t)  # np.clip is slow on small arrays
        ab *= t
        delta -= ab  # p - c, c = a + t (b - a) the closest point
        dist = np.sqrt(np.add.reduce(delta * delta))
        return dist - self._radii, dist, pdx

    def distances_m(self, state: KinematicState) -> np.ndarray:
        """(m,) gap ``d`` of every pair (beyond radii and margin), m; negative = too close."""
        return self._geometry(state)[0]

    def _rows(self, state: KinematicState, dist: np.ndarray, pdx: np.ndarray) -> np.ndarray:
        """(m, nv) ``n^T (J_p - J_c)`` of every pair from :meth:`_geometry`'s ``dist`` and
        ``pdx`` (whose ``p - c`` it turns into the normals ``n``)."""
        n = pdx[1]
        # A point exactly on the axis has no normal; any unit vector is a valid subgradient.
        if np.minimum.reduce(dist) <= 1e-12:
            on_axis = dist <= 1e-12
            n[:, on_axis] = ((0.0,), (1.0,), (0.0,))  # z (stored x, z, y)
            dist = np.where(on_axis, 1.0, dist)
        n /= dist
        # With the WORLD joint Jacobian J (columns [v_O; w]), a point x on frame F moves at
        # v_O + w x x over F's support, so n.v_x = [n; x x n] . J v there. For the pair's
        # closest point c, c x n = p x n (n is parallel to p - c): one row [n; p x n] . J,
        # masked by the point frame's support minus the capsule frame's.
        rows = pdx[:2].reshape(6, -1).take(_ROW_TAKE, axis=0)
        products = rows[3:9] * rows[9:]
        w = np.concatenate([rows[:3], np.subtract(products[:3], products[3:])])  # (6, m)
        rates = np.dot(w.T, state.joint_jacobians_world)
        rates *= self._support_diff
        return rates

    def gradient(self, state: KinematicState, row: int) -> np.ndarray:
        """(nv,) ``d d / d v`` of pair ``row``: ``n^T (J_p - J_c)``."""
        _, dist, pdx = self._geometry(state)
        return self._rows(state, dist, pdx)[row]

    @property
    def last_distances_m(self) -> np.ndarray:
        """(m,) gaps computed by the last :meth:`compute` (inf before the first), a copy."""
        return self._d.copy()

    def compute(
        self, state: KinematicState, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d, dist, pdx = self._geometry(state)
        self._d = d
        # A NaN gap is not far: its NaN bound flags the level invalid.
        lb = np.where(d > self.activation_m, -np.inf, d * (-self.gain / dt))
        return self._rows(state, dist, pdx), lb, self._ub
