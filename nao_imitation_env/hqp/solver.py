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
Otherwise the level QP (the same problem, slacks and all) goes to a primal active-set method
(:mod:`active_set`), warm-started with the working set this level had the last time it
needed one: it returns only a point that meets the KKT conditions of the level QP (every row
within its bounds, every multiplier of the right sign), which is the level's optimum, the one
an exact QP solver would return. If it gives up (a few dozen linear solves without a verified
optimum, or numerical trouble), piqp solves the level (dense, set up once and updated while the
dimensions stay the same), with a second, preconditioned attempt if the first is unusable.
``LevelDiagnostics.method`` says which was used: ``closed_form``, ``active_set`` or ``qp``.
A level whose optimum sat on a bound at the last tick skips the closed form (it would most
likely break the same bound again) and goes to the active-set method directly; that returns
the same optimum, with an empty working set if the closed form would have held after all.
The products with the basis, the QR, the check and the active-set method of one level are one
call to compiled code (:func:`~nao_imitation_env.hqp.level_qp.solve_level`): at these sizes
(tens of rows and columns) numpy's per-call overhead was most of the time.

Every inequality row of the tick (the hard boxes, the inherited rows, the level's own rows)
lives in one stacked buffer in velocity space, so a level's rows in ``z`` and their values at
``v`` are one product each.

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
from nao_imitation_env.hqp.level_qp import solve_level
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
        data: optional pinocchio data to reuse (this solver's alone: see
            :class:`~nao_imitation_env.hqp.state.KinematicState`).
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
        active_set_max_iter: linear solves the active-set method may use on a level before
            piqp takes over (0: piqp only).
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
        active_set_max_iter: int = 30,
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
        if active_set_max_iter < 0:
            raise HqpError(f"active_set_max_iter must be >= 0, got {active_set_max_iter}")
        self._as_max_iter = int(active_set_max_iter)
        nv = model.nv

        # Hard bounds: every box of level 0, intersected per velocity entry.
        self._boxes = [c for c in levels[0].constraints if isinstance(c, BoxConstraint)]
        self._box_idx = (
            np.unique(np.concatenate([b.indices for b in self._boxes]))
            if self._boxes
            else np.zeros(0, dtype=int)
        )
        nb = len(self._box_idx)
        self._box_pos = [np.searchsorted(self._box_idx, b.indices) for b in self._boxes]
        self._box_whole = [np.array_equal(b.indices, self._box_idx) for b in self._boxes]

        self._stacks = [
            StackedLevel(
                level.tasks,
                [c for c in level.constraints if not (k == 0 and isinstance(c, BoxConstraint))],
                nv,
                f"level {level.name!r}",
            )
            for k, level in enumerate(levels)
        ]
        # Every inequality row of a tick, stacked in velocity space: the hard boxes (rows
        # 0..nb-1, a selection), then the rows of each level in the order the levels are
        # solved, with their bounds relaxed by the optimal slack once the level is done.
        n_rows = nb + sum(s.n_ineq for s in self._stacks)
        self._rows_v = np.zeros((n_rows, nv))
        self._rows_v[np.arange(nb), self._box_idx] = 1.0
        self._row_lower = np.zeros(n_rows)
        self._row_upper = np.zeros(n_rows)
        self.box_lower = self._row_lower[:nb]  # views: the hard bounds, box_indices order
        self.box_upper = self._row_upper[:nb]
        # 1 / (slack weight^2 + lambda^2) on the rows of the level being solved, else 0 (hard).
        self._row_soft_inv = np.zeros(n_rows)
        self._n_rows = nb
        # Row identities for warm starts: box row i is i; row j of level k is
        # _id_start[k] + j. _row_at[id] is where that row sits this tick (-1: not placed).
        starts = np.cumsum([nb] + [s.n_ineq for s in self._stacks])
        self._id_start = [int(x) for x in starts[:-1]]
        self._row_id = np.arange(n_rows)
        self._positions = np.arange(n_rows)
        self._row_at = np.full(n_rows, -1)
        self._row_at[:nb] = np.arange(nb)
        self._soft_inv = [
            1.0 / (stack.slack_weight**2 + eps)
            for stack, eps in zip(self._stacks, self._eps, strict=True)
        ]
        # Last non-empty working set of each level's active-set solve: (row ids, sides).
        self._guess: list[tuple[np.ndarray, np.ndarray] | None] = [None] * len(levels)
        # Whether each level's last optimum had rows in its working set.
        self._bound_last = [False] * len(levels)
        self._qps = [DenseQP(qp_settings) for _ in levels]
        # Second attempt with piqp's own preconditioning, for the rare level the first fails.
        self._retry_qps = [DenseQP({**RETRY_SETTINGS, **(qp_settings or {})}) for _ in levels]
        self._identity = np.eye(nv)
        self._v_start = np.zeros(nv)
        self.last_result: SolveResult | None = None
        self._prepared_q: np.ndarray | None = None  # the q of the prepared rows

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
        if not self._prepared_for(q):
            self.prepare(q)
        self._prepared_q = None
        self._update_bounds()  # here, not in prepare: a caller may scale a box in between
        v = self._v_start.copy()
        basis = self._identity
        nb = len(self._box_idx)
        self._n_rows = nb
        self._row_at[nb:] = -1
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

    def prepare(self, q: np.ndarray) -> None:
        """The part of :meth:`solve` that depends on ``q`` (nq,) alone: the kinematics and the
        rows of the configuration-only constraints (``Constraint.configuration_only``, e.g.
        self-collision). A following ``solve(q)`` at the same ``q`` starts from them; ``solve``
        prepares itself otherwise.

        Raises:
            HqpError: ``q`` has the wrong shape or non-finite entries.
        """
        self._prepared_q = None
        self.state.update(q)
        for stack in self._stacks:
            stack.prepare(self.state, self.dt)
        self._prepared_q = self.state.q.copy()

    def _prepared_for(self, q: np.ndarray) -> bool:
        """True if the prepared rows are those of ``q`` and the kinematics still are."""
        prepared = self._prepared_q
        return (
            prepared is not None and np.array_equal(q, prepared) and np.array_equal(q, self.state.q)
        )

    def _update_bounds(self) -> None:
        """Intersect the hard boxes; where they cross, keep the bound nearer to zero velocity."""
        lower, upper = self.box_lower, self.box_upper
        first = True
        for box, pos, whole in zip(self._boxes, self._box_pos, self._box_whole, strict=True):
            lo, hi = box.bounds(self.state, self.dt)
            if whole and first:  # the first box covering every bounded entry: a copy
                np.copyto(lower, lo)
                np.copyto(upper, hi)
            elif whole:  # no fancy indexing
                np.maximum(lower, lo, out=lower)
                np.minimum(upper, hi, out=upper)
            else:
                if first:
                    lower.fill(-np.inf)
                    upper.fill(np.inf)
                lower[pos] = np.maximum(lower[pos], lo)
                upper[pos] = np.minimum(upper[pos], hi)
            first = False
        if first:  # no box at all
            lower.fill(-np.inf)
            upper.fill(np.inf)
        if not (lower <= upper).all():  # crossed bounds, or a NaN from a box
            crossed = lower > upper
            nearer = np.where(np.abs(lower) < np.abs(upper), lower, upper)
            lower[crossed] = upper[crossed] = nearer[crossed]
            bad = np.isnan(lower) | np.isnan(upper)
            lower[bad] = upper[bad] = 0.0  # a NaN bound cannot be honoured: hold that joint
        # Zero velocity projected into the bounds (np.clip is slow on small arrays).
        self._v_start[self._box_idx] = np.minimum(np.maximum(lower, 0.0), upper)

    def _place_rows(self, k: int, stack: StackedLevel) -> int:
        """Append the level's inequality rows with a finite bound to the stacked rows (soft
        for now); return the new row count. Rows with no finite bound (inactive
        self-collision pairs, polygon padding) bind nothing and are left out."""
        n_old = self._n_rows
        bounded = np.isfinite(stack.lower) | np.isfinite(stack.upper)
        sel = None if bounded.all() else np.flatnonzero(bounded)
        p = stack.n_ineq if sel is None else len(sel)
        if not p:
            return n_old
        n_all = n_old + p
        rows = slice(n_old, n_all)
        if sel is None:
            self._rows_v[rows] = stack.con
            self._row_lower[rows] = stack.lower
            self._row_upper[rows] = stack.upper
            self._row_soft_inv[rows] = self._soft_inv[k]
            self._row_id[rows] = self._id_start[k] + np.arange(p)
        else:  # gathers straight into the buffers
            np.take(stack.con, sel, axis=0, out=self._rows_v[rows])
            np.take(stack.lower, sel, out=self._row_lower[rows])
            np.take(stack.upper, sel, out=self._row_upper[rows])
            np.take(self._soft_inv[k], sel, out=self._row_soft_inv[rows])
            np.add(sel, self._id_start[k], out=self._row_id[rows])
        self._row_at[self._row_id[rows]] = self._positions[rows]
        return n_all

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
        if not stack.evaluate(self.state, self.dt, prepared=True):
            elapsed = time.perf_counter() - t0
            return LevelDiagnostics(name, INVALID, "none", nan, nan, elapsed, 0, n_z), v, basis

        n_old = self._n_rows  # hard rows: boxes and the higher levels' rows
        n_all = self._place_rows(k, stack) if stack.n_ineq else n_old
        identity = basis is self._identity  # level 0: no products with the identity
        last = self._guess[k]
        step = solve_level(
            stack.jac,
            stack.rhs,
            stack.weight,
            v,
            None if identity else basis,
            self._rows_v[:n_all],
            self._row_lower[:n_all],
            self._row_upper[:n_all],
            self._row_soft_inv,
            n_old,
            self._eps[k],
            self._rtol,
            self._ftol,
            self._bound_last[k],  # an optimum on a bound last tick: most likely again
            None if last is None else last[0],
            None if last is None else last[1],
            self._row_at,
            self._as_max_iter,
        )
        method, iterations, failed = step.method, step.iterations, False
        z_basis = basis
        v, r, residual = step.v, step.r, step.residual
        if step.basis is not None:  # None: the identity kept (level 0 without task rows)
            basis = step.basis
        if method == "active_set":
            self._bound_last[k] = bool(len(step.active))
            if len(step.active):
                self._guess[k] = (self._row_id[step.active], step.sides)
        elif method == "qp":
            self._bound_last[k] = False
            z, qp_iterations = self._solve_piqp(
                k,
                step.h_mat,
                step.g_vec,
                step.rows,
                step.cv,
                step.h_l,
                step.h_u,
                self._row_soft_inv[:n_all],
                n_old,
            )
            iterations += qp_iterations
            if z is None:
                # Keep the higher levels' solution for this level (z = 0), still hold its
                # rows there, and let the lower levels go on.
                failed = True
            else:
                v = v + (z if identity else z_basis @ z)
                r = step.cv + step.rows @ z
                residual = _norm(step.a_mat @ z - step.target)

        slack = 0.0
        if n_all > n_old:
            lower, upper = self._row_lower, self._row_upper
            # Pass this level's inequalities down (hard from now on), relaxed by exactly the
            # slack it needed (none in closed form: they held there within the tolerance the
            # checks allow).
            own = slice(n_old, n_all)
            if method != "closed_form":
                r_own = r[own]
                slack = _violation_norm(r_own, lower[own], upper[own])
                np.minimum(lower[own], r_own, out=lower[own])
                np.maximum(upper[own], r_own, out=upper[own])
            self._row_soft_inv[own] = 0.0
            self._n_rows = n_all
        relaxed = slack > self._slack_tol or (k == 0 and residual > self._hard_tol)
        status = FAILED if failed else RELAXED if relaxed else SOLVED if n_z else SKIPPED
        elapsed = time.perf_counter() - t0
        diag = LevelDiagnostics(
            name, status, method, residual, slack, elapsed, iterations, basis.shape[1]
        )
        return diag, v, basis

    def _usable(self, rows: np.ndarray, cv: np.ndarray, z: np.ndarray, n_old: int) -> bool:
        """True if ``v + Z z`` meets the hard rows within ten times the tolerance."""
        if not np.isfinite(z).all():
            return False
        r = cv[:n_old] + rows[:n_old] @ z
        return not _outside(r, self._row_lower[:n_old], self._row_upper[:n_old], 10 * self._ftol)

    def _solve_piqp(
        self,
        k: int,
        h_mat: np.ndarray,
        g_vec: np.ndarray,
        rows: np.ndarray,
        cv: np.ndarray,
        h_l: np.ndarray,
        h_u: np.ndarray,
        soft_inv: np.ndarray,
        n_old: int,
    ) -> tuple[np.ndarray | None, int]:
        """The level QP over ``x = [z; s]`` by piqp: ``(z, iterations)``, z None if neither
        set-up gave a usable answer. Slacks ``s`` on the own rows (``n_old`` onwards)."""
        m, n_z = rows.shape
        n_s = m - n_old
        n_x = n_z + n_s
        p_mat = np.zeros((n_x, n_x), order="F")
        p_mat[:n_z, :n_z] = h_mat
        if n_s:
            diag = p_mat.T.reshape(-1)[:: n_x + 1]  # a view: p_mat.T is C-contiguous
            diag[n_z:] = 1.0 / soft_inv[n_old:]
        c_vec = np.zeros(n_x)
        c_vec[:n_z] = g_vec
        g_mat = np.zeros((m, n_x), order="F")
        g_mat[:, :n_z] = rows
        x0 = np.zeros(n_x)
        if n_s:
            np.fill_diagonal(g_mat[n_old:, n_z:], -1.0)  # writes through the view
            # z = 0 with the slacks at the current violation is feasible.
            x0[n_z:] = -np.minimum(np.maximum(0.0, h_l[n_old:]), h_u[n_old:])
        # Drop hard rows that no longer depend on z at all (they hold at z = 0).
        keep = np.ones(m, dtype=bool)
        keep[:n_old] = np.abs(rows[:n_old]).max(axis=1, initial=0.0) > _ZERO_ROW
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
            if f <= f0 + 1e-9 * (1.0 + abs(f0)) and self._usable(rows, cv, x[:n_z], n_old):
                return x[:n_z], iterations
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
