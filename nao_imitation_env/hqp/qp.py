"""A small wrapper around piqp's dense solver that reuses its setup between ticks.

Solves ``min 1/2 x^T P x + c^T x  s.t.  h_l <= G x <= h_u`` (optionally ``A x = b``). When the
problem dimensions are the same as last time, the existing solver is updated in place (piqp's
allocation-free ``update``); otherwise it is set up anew. piqp is an interior-point method and
its Python API has no primal warm start, so the reuse is of the factorisation workspace.
"""

from __future__ import annotations

import numpy as np
import piqp

# A capped solve may still be usable: the caller checks feasibility of what comes back.
_USABLE = (piqp.PIQP_SOLVED, piqp.PIQP_MAX_ITER_REACHED)


#: piqp settings for the level QPs. Measured on the imitation stack: piqp's Ruiz
#: preconditioner made feasible level QPs (tight bounds at z = 0) report primal infeasibility
#: and doubled iteration counts, so it is off; the duality-gap tolerance is in objective units
#: ((task units/s)^2), and piqp's default 1e-8 sent degenerate levels (many bounds active at
#: an optimum near z = 0) to the iteration cap for no useful gain.
DEFAULT_SETTINGS: dict[str, float | int | bool] = {
    "preconditioner_iter": 0,
    "eps_abs": 1e-8,
    "eps_rel": 1e-9,
    "eps_duality_gap_abs": 1e-6,
    "eps_duality_gap_rel": 1e-6,
    "max_iter": 100,
}

#: Overrides for a second attempt when the first gives nothing usable: piqp's preconditioner
#: (off above) solves some degenerate levels the plain set-up does not, and vice versa.
RETRY_SETTINGS: dict[str, float | int | bool] = {
    "preconditioner_iter": 10,
    "preconditioner_scale_cost": True,
    "max_iter": 250,
}


class DenseQP:
    """Reusable piqp dense solver.

    Args:
        settings: piqp settings overriding :data:`DEFAULT_SETTINGS` (attribute names of
            ``piqp.Settings``).
    """

    def __init__(self, settings: dict[str, float | int | bool] | None = None) -> None:
        self._settings = {**DEFAULT_SETTINGS, **(settings or {})}
        self._solver: piqp.DenseSolver | None = None
        self._dims: tuple[int, int, int] | None = None
        self.iterations = 0
        self.status = "unsolved"

    def _new_solver(self) -> piqp.DenseSolver:
        solver = piqp.DenseSolver()
        for key, value in self._settings.items():
            setattr(solver.settings, key, value)
        solver.settings.verbose = False
        solver.settings.compute_timings = False
        return solver

    def solve(
        self,
        p_mat: np.ndarray,
        c: np.ndarray,
        g_mat: np.ndarray,
        h_l: np.ndarray,
        h_u: np.ndarray,
        a_mat: np.ndarray | None = None,
        b: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """The minimiser (a copy), or None if piqp failed or returned non-finite values.

        A solve that hit ``max_iter`` is returned too; the caller must check feasibility.
        """
        n_eq = 0 if a_mat is None else a_mat.shape[0]
        dims = (c.shape[0], n_eq, g_mat.shape[0])
        try:
            if self._solver is not None and dims == self._dims:
                self._solver.update(P=p_mat, c=c, A=a_mat, b=b, G=g_mat, h_l=h_l, h_u=h_u)
            else:
                self._solver = self._new_solver()
                self._solver.setup(p_mat, c, a_mat, b, g_mat, h_l, h_u)
                self._dims = dims
            status = self._solver.solve()
        except (RuntimeError, ValueError) as exc:  # piqp rejects malformed data this way
            self._solver, self._dims = None, None
            self.status, self.iterations = f"error: {exc}", 0
            return None
        self.iterations = int(self._solver.result.info.iter)
        self.status = status.name
        x = np.array(self._solver.result.x)
        if status not in _USABLE or not np.isfinite(x).all():
            return None
        return x
