"""The strict hierarchical QP at the velocity level.

Levels are solved highest first. With ``v_k`` the solution after level k and ``Z_k`` an
orthonormal basis of the directions that keep every higher level's equalities where they are,
level k+1 solves over ``v = v_k + Z_k z``:

    min_z,s  || W (J (v_k + Z_k z) - e) ||^2  +  sum_i w_i^2 s_i^2  +  lambda^2 ||z||^2
    s.t.     lb_b  <= (v_k + Z_k z)[box]  <= ub_b              hard bounds (level 0 boxes)
             lb'_j <= C_j (v_k + Z_k z)   <= ub'_j             inequalities of higher levels
             lb_i  <= C_i (v_k + Z_k z) - s_i <= ub_i          this level's inequalities

where ``lb'``, ``ub'`` are the higher levels' bounds relaxed by exactly their optimal slack
(``lb' = min(lb, C v*)``, ``ub' = max(ub, C v*)``). Then ``J v = J v_{k+1}`` is frozen for all
lower levels by ``Z_{k+1} = Z_k N``, ``N`` a basis of the null space of ``W J Z_k`` (from a
pivoted QR, :mod:`nullspace`). This is the lexicographic order of DESIGN.md: a lower level can
neither change a higher level's equality residual nor increase its slack. ``z = 0`` is always
feasible, so each level QP is feasible and strictly convex.

``lambda`` is the level's damping (damped least squares): directions in which the level's tasks
barely move (near singularities, or where the level conflicts with higher ones) get small
velocities instead of huge ones, which would break the linearisation of every level. Level 0
is undamped (``lambda^2`` = ``regularization``) so its constraints hold exactly.

Speed: the QR that gives the null space also gives the unconstrained (damped) least-squares
minimiser; if it satisfies every inequality it is the level's optimum and no QP is solved.
Otherwise the level goes to piqp (dense, set up once and updated while the dimensions stay the
same).

Level 0 is hard: its box constraints are intersected into bounds that always hold (a joint
outside its margin returns at its velocity limit), and its tasks (support feet, joint coupling)
are met exactly whenever the bounds allow. Whatever happens, ``v`` is finite and inside the
bounds: a failing level keeps the higher levels' solution, and a non-finite result is replaced
by the bound projection of zero velocity.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.level import Level
from nao_imitation_env.hqp.nullspace import lstsq_nullspace
from nao_imitation_env.hqp.qp import RETRY_SETTINGS, DenseQP
from nao_imitation_env.hqp.result import (
    DEGRADED_STATUSES,
    FAILED,
    INVALID,
    RELAXED,
    SKIPPED,
    SOLVED,
    LevelDiagnostics,
    SolveResult,
)
from nao_imitation_env.hqp.stacking import StackedLevel
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import BoxConstraint

nan = float("nan")
#: Rows of a level QP whose coefficients are all below this no longer depend on the variables.
_ZERO_ROW = 1e-12


class HierarchicalQP:
    """Strict task hierarchy over the generalized velocity of a pinocchio model.

    Args:
        model: pinocchio model (free-flyer root or fixed base).
        levels: priority levels, highest first; ``levels[0]`` is the hard level.
        dt: control period, s (the step over which limits and errors are linearised).
        data: optional pinocchio data to reuse.
        damping: ``lambda`` of every level below level 0 whose :class:`Level` gives none (task
            units/s per unit of velocity). A task direction that 1 rad/s (or m/s) of motion
            changes by much less than ``lambda`` task units/s is then left mostly alone.
        regularization: Tikhonov weight on ``||z||^2`` for undamped levels (strict
            convexity).
        rank_rtol: pivoted-QR diagonal entries below ``rank_rtol * |R_00|`` count as zero
            (the level's numerical rank, which decides what it freezes).
        feasibility_tol: tolerance on inequalities when accepting a solution, velocity units.
        hard_tol: residual of the hard level's tasks (task units/s; 1e-5 m/s is 0.2 um per 20 ms
            step) above which the step is degraded.
        slack_tol: slack norm above which a level is reported relaxed.
        qp_settings: piqp settings overriding :data:`nao_imitation_env.hqp.qp.DEFAULT_SETTINGS`.

    Use :meth:`solve` once per control tick.
    """

    def __init__(
        self,
        model: pin.Model,
        levels: Sequence[Level],
        dt: float,
        *,
        data: pin.Data | None = None,
        damping: float = 1e-2,
        regularization: float = 1e-8,
        rank_rtol: float = 1e-7,
        feasibility_tol: float = 1e-7,
        hard_tol: float = 1e-5,
        slack_tol: float = 1e-6,
        qp_settings: dict[str, float | int | bool] | None = None,
    ) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise HqpError(f"dt must be a positive number of seconds, got {dt}")
        if not levels:
            raise HqpError("the hierarchy needs at least one level")
        names = [level.name for level in levels]
        if len(set(names)) != len(names):
            raise HqpError(f"level names must be unique, got {names}")
        if not (regularization > 0 and damping >= 0 and 0 < rank_rtol < 1):
            raise HqpError("need regularization > 0, damping >= 0 and rank_rtol in (0, 1)")
        self.model = model
        self.levels = tuple(levels)
        self.dt = float(dt)
        self.state = KinematicState(model, data)
        # Tikhonov weight lambda^2 per level (at least the regularization).
        self._eps = [
            max(
                float(regularization),
                (0.0 if k == 0 else damping) ** 2 if level.damping is None else level.damping**2,
            )
            for k, level in enumerate(levels)
        ]
        self._rtol = float(rank_rtol)
        self._ftol = float(feasibility_tol)
        self._hard_tol = float(hard_tol)
        self._slack_tol = float(slack_tol)
        nv = model.nv

        # Hard bounds: every box of level 0, intersected per velocity entry.
        self._boxes = [c for c in levels[0].constraints if isinstance(c, BoxConstraint)]
        self._box_idx = (
            np.unique(np.concatenate([b.indices for b in self._boxes]))
            if self._boxes
            else np.zeros(0, dtype=int)
        )
        self._box_pos = [np.searchsorted(self._box_idx, b.indices) for b in self._boxes]
        self._box_whole = [np.array_equal(b.indices, self._box_idx) for b in self._boxes]
        self.box_lower = np.full(len(self._box_idx), -np.inf)
        self.box_upper = np.full(len(self._box_idx), np.inf)

        self._stacks = [
            StackedLevel(
                level.tasks,
                [c for c in level.constraints if not (k == 0 and isinstance(c, BoxConstraint))],
                nv,
                f"level {level.name!r}",
            )
            for k, level in enumerate(levels)
        ]
        n_ineq = sum(s.n_ineq for s in self._stacks)
        # Inequalities of the levels solved so far, with bounds relaxed by their optimal slack.
        self._inh_con = np.zeros((n_ineq, nv))
        self._inh_lower = np.zeros(n_ineq)
        self._inh_upper = np.zeros(n_ineq)
        self._n_inh = 0
        self._qps = [DenseQP(qp_settings) for _ in levels]
        # Second attempt with piqp's own preconditioning, for the rare level the first fails.
        self._retry_qps = [DenseQP({**RETRY_SETTINGS, **(qp_settings or {})}) for _ in levels]
        self._identity = np.eye(nv)
        self._v_start = np.zeros(nv)
        self._lo_tol = np.full(nv, -np.inf)
        self._hi_tol = np.full(nv, np.inf)
        self.last_result: SolveResult | None = None

    @property
    def box_indices(self) -> np.ndarray:
        """(nb,) velocity indices carrying a hard bound (``box_lower``/``box_upper`` order)."""
        return self._box_idx

    # -- one control tick ---------------------------------------------------------------------

    def solve(self, q: np.ndarray) -> SolveResult:
        """Solve the hierarchy at configuration ``q`` (nq,).

        Raises:
            HqpError: ``q`` has the wrong shape or non-finite entries (nothing is changed).
        """
        t_start = time.perf_counter()
        self.state.update(q)
        self._update_bounds()
        v = self._v_start.copy()
        basis = self._identity
        self._n_inh = 0
        diagnostics: list[LevelDiagnostics] = []
        for k, stack in enumerate(self._stacks):
            diag, v, basis = self._solve_level(k, stack, v, basis)
            diagnostics.append(diag)

        fallback = not np.isfinite(v).all()
        if fallback:
            v = self._v_start.copy()
        # Close the last 1e-7-sized gaps of tolerances: the bounds hold exactly.
        vb = np.maximum(v[self._box_idx], self.box_lower)
        v[self._box_idx] = np.minimum(vb, self.box_upper, out=vb)
        q_next = pin.integrate(self.model, self.state.q, v * self.dt)
        degraded = fallback or any(d.status in DEGRADED_STATUSES for d in diagnostics)
        result = SolveResult(
            v=v,
            q_next=q_next,
            levels=tuple(diagnostics),
            degraded=degraded,
            fallback=fallback,
            solve_time_s=time.perf_counter() - t_start,
        )
        self.last_result = result
        return result

    def _update_bounds(self) -> None:
        """Intersect the hard boxes; where they cross, keep the bound nearer to zero velocity."""
        lower, upper = self.box_lower, self.box_upper
        lower.fill(-np.inf)
        upper.fill(np.inf)
        for box, pos, whole in zip(self._boxes, self._box_pos, self._box_whole, strict=True):
            lo, hi = box.bounds(self.state, self.dt)
            if whole:  # the box covers every bounded entry in order: no fancy indexing
                np.maximum(lower, lo, out=lower)
                np.minimum(upper, hi, out=upper)
            else:
                lower[pos] = np.maximum(lower[pos], lo)
                upper[pos] = np.minimum(upper[pos], hi)
        if not (lower <= upper).all():  # crossed bounds, or a NaN from a box
            crossed = lower > upper
            nearer = np.where(np.abs(lower) < np.abs(upper), lower, upper)
            lower[crossed] = upper[crossed] = nearer[crossed]
            bad = np.isnan(lower) | np.isnan(upper)
            lower[bad] = upper[bad] = 0.0  # a NaN bound cannot be honoured: hold that joint
        # Zero velocity projected into the bounds (np.clip is slow on small arrays).
        self._v_start[self._box_idx] = np.minimum(np.maximum(lower, 0.0), upper)
        # Full-length copies with the tolerance applied, for fast feasibility checks.
        self._lo_tol[self._box_idx] = lower - self._ftol
        self._hi_tol[self._box_idx] = upper + self._ftol

    def _feasible(self, v: np.ndarray, loose: bool = False) -> bool:
        """True if ``v`` meets the hard bounds and the inherited inequalities within tolerance."""
        if loose:
            vb = v[self._box_idx]
            if _outside(vb, self.box_lower, self.box_upper, 10 * self._ftol):
                return False
        elif (v < self._lo_tol).any() or (v > self._hi_tol).any():
            return False
        n = self._n_inh
        tol = 10 * self._ftol if loose else self._ftol
        if not n:
            return True
        return not _outside(self._inh_con[:n] @ v, self._inh_lower[:n], self._inh_upper[:n], tol)

    def _solve_level(
        self, k: int, stack: StackedLevel, v: np.ndarray, basis: np.ndarray
    ) -> tuple[LevelDiagnostics, np.ndarray, np.ndarray]:
        t0 = time.perf_counter()
        name = self.levels[k].name
        n_z = basis.shape[1]
        if not n_z and not stack.n_ineq:
            # No freedom left and nothing to check: the level cannot change v; not evaluated.
            elapsed = time.perf_counter() - t0
            return LevelDiagnostics(name, SKIPPED, "none", nan, 0.0, elapsed, 0, 0), v, basis
        if not stack.evaluate(self.state, self.dt):
            elapsed = time.perf_counter() - t0
            return LevelDiagnostics(name, INVALID, "none", nan, nan, elapsed, 0, n_z), v, basis

        weighted_jac = stack.weight[:, None] * stack.jac
        target = stack.weight * stack.rhs
        target -= weighted_jac @ v  # the level wants A z = target, A = W J Z
        con = lower = upper = slack_w = None
        if stack.n_ineq:
            # Rows with no finite bound (inactive self-collision pairs, polygon padding) bind
            # nothing: leave them out of the QP and of what is passed down.
            bounded = np.isfinite(stack.lower) | np.isfinite(stack.upper)
            if bounded.all():
                con, lower, upper = stack.con, stack.lower, stack.upper
                slack_w = stack.slack_weight
            elif bounded.any():
                con, lower, upper = stack.con[bounded], stack.lower[bounded], stack.upper[bounded]
                slack_w = stack.slack_weight[bounded]
        method, iterations, failed = "none", 0, False
        identity = basis is self._identity  # level 0: skip the products with the identity
        a_mat = weighted_jac if identity else weighted_jac @ basis
        z = None
        null = None
        if n_z:
            if stack.n_eq:
                z, null, _ = lstsq_nullspace(a_mat, target, self._eps[k], self._rtol)
                v_try = v + (z if identity else basis @ z)
            else:
                z, v_try = np.zeros(n_z), v
            method = "closed_form"
            ok = self._feasible(v_try)
            if ok and con is not None:
                ok = not _outside(con @ v_try, lower, upper, self._ftol)
            if not ok:
                method = "qp"
                x, iterations = self._solve_qp(
                    k, a_mat, target, basis, v, con, lower, upper, slack_w
                )
                if x is None:
                    # Keep the higher levels' solution for this level (z = 0), still hold its
                    # rows there, and let the lower levels go on.
                    failed = True
                    z, v_try = np.zeros(n_z), v
                else:
                    z = x[:n_z]
                    v_try = v + basis @ z
            v = v_try
            if null is not None:  # freeze J v of this level for all lower levels
                basis = null if identity else basis @ null
            residual = _norm(a_mat @ z - target)
        else:
            residual = _norm(target)

        slack = 0.0
        if con is not None:
            # Pass this level's inequalities down, relaxed by exactly the slack it needed (none
            # in closed form: they held there within the tolerance the checks allow).
            n, p = self._n_inh, con.shape[0]
            self._inh_con[n : n + p] = con
            if method == "closed_form":
                self._inh_lower[n : n + p] = lower
                self._inh_upper[n : n + p] = upper
            else:
                cv = con @ v
                slack = _violation_norm(cv, lower, upper)
                np.minimum(lower, cv, out=self._inh_lower[n : n + p])
                np.maximum(upper, cv, out=self._inh_upper[n : n + p])
            self._n_inh = n + p
        relaxed = slack > self._slack_tol or (k == 0 and residual > self._hard_tol)
        status = FAILED if failed else RELAXED if relaxed else SOLVED if n_z else SKIPPED
        elapsed = time.perf_counter() - t0
        diag = LevelDiagnostics(
            name, status, method, residual, slack, elapsed, iterations, basis.shape[1]
        )
        return diag, v, basis

    def _solve_qp(
        self,
        k: int,
        a_mat: np.ndarray,
        target: np.ndarray,
        basis: np.ndarray,
        v: np.ndarray,
        con: np.ndarray | None,
        lower: np.ndarray | None,
        upper: np.ndarray | None,
        slack_w: np.ndarray | None,
    ) -> tuple[np.ndarray | None, int]:
        """The level's QP over ``x = [z; s]`` (see the module docstring) and piqp's iteration
        count; None if neither piqp set-up gave a usable answer."""
        # con holds only rows with a finite bound (_solve_level leaves the others out).
        n_z, n_s = basis.shape[1], (0 if con is None else con.shape[0])
        n_x = n_z + n_s
        p_mat = np.zeros((n_x, n_x), order="F")
        p_mat[:n_z, :n_z] = a_mat.T @ a_mat
        diag = p_mat.T.reshape(-1)[:: n_x + 1]  # a view: p_mat.T is C-contiguous
        diag += self._eps[k]
        if n_s:
            diag[n_z:] += slack_w**2
        c_vec = np.zeros(n_x)
        c_vec[:n_z] = -a_mat.T @ target
        n, nb = self._n_inh, len(self._box_idx)
        g_mat = np.zeros((nb + n + n_s, n_x), order="F")
        h_l = np.empty(nb + n + n_s)
        h_u = np.empty(nb + n + n_s)
        vb = v[self._box_idx]
        g_mat[:nb, :n_z] = basis[self._box_idx]
        np.subtract(self.box_lower, vb, out=h_l[:nb])
        np.subtract(self.box_upper, vb, out=h_u[:nb])
        if n:
            inh = self._inh_con[:n]
            g_mat[nb : nb + n, :n_z] = inh @ basis
            cv = inh @ v
            np.subtract(self._inh_lower[:n], cv, out=h_l[nb : nb + n])
            np.subtract(self._inh_upper[:n], cv, out=h_u[nb : nb + n])
        x0 = np.zeros(n_x)
        if n_s:
            rows = slice(nb + n, nb + n + n_s)
            g_mat[rows, :n_z] = con @ basis
            np.fill_diagonal(g_mat[rows, n_z:], -1.0)  # writes through the view
            cv = con @ v
            np.subtract(lower, cv, out=h_l[rows])
            np.subtract(upper, cv, out=h_u[rows])
            # z = 0 with the slacks at the current violation is feasible (see below).
            x0[n_z:] = cv - np.minimum(np.maximum(cv, lower), upper)
        # z = 0 meets the inherited rows (v did, within tolerance): make that exact, so rounding
        # cannot make the QP infeasible, and drop rows that no longer depend on z at all.
        fixed = slice(0, nb + n)
        np.minimum(h_l[fixed], 0.0, out=h_l[fixed])
        np.maximum(h_u[fixed], 0.0, out=h_u[fixed])
        keep = np.ones(nb + n + n_s, dtype=bool)
        keep[fixed] = np.abs(g_mat[fixed, :n_z]).max(axis=1, initial=0.0) > _ZERO_ROW
        keep &= np.isfinite(h_l) | np.isfinite(h_u)
        if not keep.all():
            g_mat, h_l, h_u = np.asfortranarray(g_mat[keep]), h_l[keep], h_u[keep]
        # A usable answer must be feasible and no worse than x0 (piqp can stall, or claim
        # infeasibility, on degenerate levels whose optimum sits at a vertex near z = 0).
        f0 = 0.5 * x0 @ p_mat @ x0 + c_vec @ x0
        iterations = 0
        for qp in (self._qps[k], self._retry_qps[k]):
            x = qp.solve(p_mat, c_vec, g_mat, h_l, h_u)
            iterations += qp.iterations
            if x is None:
                continue
            f = 0.5 * x @ p_mat @ x + c_vec @ x
            if f <= f0 + 1e-9 * (1.0 + abs(f0)) and self._feasible(v + basis @ x[:n_z], loose=True):
                return x, iterations
        return None, iterations


def _outside(values: np.ndarray, lower: np.ndarray, upper: np.ndarray, tol: float) -> bool:
    """True if any entry lies more than ``tol`` outside ``[lower, upper]``."""
    return bool((values < lower - tol).any() or (values > upper + tol).any())


def _norm(x: np.ndarray) -> float:
    return float(np.sqrt(x @ x))


def _violation_norm(cv: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Norm of how far ``cv`` lies outside ``[lower, upper]`` (0 inside)."""
    if cv.size == 0:
        return 0.0
    return float(np.linalg.norm(np.maximum(np.maximum(lower - cv, cv - upper), 0.0)))
