"""One weighted QP over the same levels: the baseline the strict hierarchy is measured against.

This is what single-QP differential IK (mink, pink) does, with the hierarchy's hard level kept
hard:

    min_v   sum_{k >= 1} mu_k^2 || W_k (J_k v - e_k) ||^2  +  lambda^2 ||v||^2
    s.t.    W_0 J_0 v = W_0 e_0              level-0 tasks (feet, coupling) as equalities
            lb_b <= v[box] <= ub_b           level-0 boxes (joint limits) as bounds
            lb <= C v <= ub                  every other inequality, hard

with ``mu_k`` the level weights (default ``10^-(k-1)``): priorities become weights, so a
lower level always trades a little of every higher one. Solved with piqp's dense solver, set
up once and updated in place while the dimensions stay the same.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.level import Level
from nao_imitation_env.hqp.qp import DenseQP
from nao_imitation_env.hqp.result import FAILED, SOLVED, LevelDiagnostics, SolveResult
from nao_imitation_env.hqp.stacking import StackedLevel
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import BoxConstraint


class WeightedQP:
    """Single weighted QP over ``levels`` (see the module docstring).

    Args:
        model: pinocchio model.
        levels: the same levels as for :class:`~nao_imitation_env.hqp.solver.HierarchicalQP`.
        dt: control period, s.
        level_weights: ``mu_k`` per level (entry 0 is unused); default ``10^-(k-1)``.
        damping: ``lambda`` on the whole velocity.
    """

    def __init__(
        self,
        model: pin.Model,
        levels: Sequence[Level],
        dt: float,
        level_weights: Sequence[float] | None = None,
        damping: float = 1e-2,
    ) -> None:
        if not (np.isfinite(dt) and dt > 0) or not levels:
            raise HqpError("WeightedQP needs dt > 0 and at least one level")
        self.model = model
        self.dt = float(dt)
        self.state = KinematicState(model)
        nv = model.nv
        n = len(levels)
        mu = [10.0 ** -(k - 1) for k in range(n)] if level_weights is None else level_weights
        if len(mu) != n:
            raise HqpError(f"level_weights has {len(mu)} entries for {n} levels")
        self._mu = np.array(mu, dtype=float)
        self._boxes = [c for c in levels[0].constraints if isinstance(c, BoxConstraint)]
        self._hard = StackedLevel(levels[0].tasks, [], nv, "weighted hard level")
        others = [c for c in levels[0].constraints if not isinstance(c, BoxConstraint)]
        self._soft = [StackedLevel(lv.tasks, lv.constraints, nv, lv.name) for lv in levels[1:]]
        self._ineq = StackedLevel([], others, nv, "weighted hard inequalities")
        self._lambda2 = float(damping) ** 2
        self._qp = DenseQP()
        self._x_l = np.full(nv, -np.inf)
        self._x_u = np.full(nv, np.inf)

    def solve(self, q: np.ndarray) -> SolveResult:
        """Solve at configuration ``q`` (nq,); the velocity is finite and within the bounds."""
        t0 = time.perf_counter()
        st, nv, dt = self.state, self.model.nv, self.dt
        st.update(q)
        p_mat = self._lambda2 * np.eye(nv)
        c_vec = np.zeros(nv)
        rows, lows, ups = [], [], []
        ok = self._hard.evaluate(st, dt) and self._ineq.evaluate(st, dt)
        for k, stack in enumerate(self._soft, start=1):
            ok = stack.evaluate(st, dt) and ok
            wj = (self._mu[k] * stack.weight)[:, None] * stack.jac
            p_mat += wj.T @ wj
            c_vec -= wj.T @ (self._mu[k] * stack.weight * stack.rhs)
            rows.append(stack.con)
            lows.append(stack.lower)
            ups.append(stack.upper)
        rows.append(self._ineq.con)
        lows.append(self._ineq.lower)
        ups.append(self._ineq.upper)
        x_l, x_u = self._x_l, self._x_u
        x_l.fill(-np.inf)
        x_u.fill(np.inf)
        for box in self._boxes:
            lo, hi = box.bounds(st, dt)
            x_l[box.indices] = np.maximum(x_l[box.indices], lo)
            x_u[box.indices] = np.minimum(x_u[box.indices], hi)
        crossed = x_l > x_u
        x_l[crossed] = x_u[crossed] = np.where(np.abs(x_l) < np.abs(x_u), x_l, x_u)[crossed]
        # The box goes in as rows of G (piqp's x bounds would need the same treatment anyway).
        limited = np.flatnonzero(np.isfinite(x_l) | np.isfinite(x_u))
        g_mat = np.vstack([np.eye(nv)[limited], *rows])
        h_l = np.concatenate([x_l[limited], *lows])
        h_u = np.concatenate([x_u[limited], *ups])
        bounded = np.isfinite(h_l) | np.isfinite(h_u)  # drop padding rows (no bound at all)
        g_mat, h_l, h_u = g_mat[bounded], h_l[bounded], h_u[bounded]
        a_eq = self._hard.weight[:, None] * self._hard.jac
        b_eq = self._hard.weight * self._hard.rhs
        x = None
        if ok:
            x = self._qp.solve(
                np.asfortranarray(p_mat),
                c_vec,
                np.asfortranarray(g_mat),
                h_l,
                h_u,
                np.asfortranarray(a_eq),
                b_eq,
            )
        failed = x is None
        v = np.clip(np.zeros(nv), x_l, x_u) if failed else np.clip(x, x_l, x_u)
        elapsed = time.perf_counter() - t0
        diag = LevelDiagnostics(
            "weighted",
            FAILED if failed else SOLVED,
            "qp",
            float(np.linalg.norm(a_eq @ v - b_eq)),
            0.0,
            elapsed,
            self._qp.iterations,
            0,
        )
        return SolveResult(
            v=v,
            q_next=pin.integrate(self.model, st.q, v * dt),
            levels=(diag,),
            degraded=failed,
            fallback=failed,
            solve_time_s=elapsed,
        )
