"""Evaluate a level's tasks and constraints into preallocated stacked arrays.

After :meth:`StackedLevel.evaluate`:

* ``jac`` (m, nv), ``rhs`` (m,), ``weight`` (m,): the equality rows ``W (J v - e)``;
* ``con`` (p, nv), ``lower`` (p,), ``upper`` (p,), ``slack_weight`` (p,): the inequality rows.

No arrays are allocated per tick beyond what the tasks themselves return. Tasks whose weights
are all zero are not evaluated (their rows are zero).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import Constraint, Task


class StackedLevel:
    """Row-stacked buffers of a list of tasks and a list of constraints.

    Args:
        tasks: equality tasks, stacked in order.
        constraints: inequality constraints, stacked in order.
        nv: dimension of the generalized velocity.
        what: label for error messages.
    """

    def __init__(
        self, tasks: Sequence[Task], constraints: Sequence[Constraint], nv: int, what: str
    ) -> None:
        for obj in tasks:
            if not isinstance(obj, Task):
                raise HqpError(f"{what}: {obj!r} in tasks is not a Task")
        for obj in constraints:
            if not isinstance(obj, Constraint):
                raise HqpError(f"{what}: {obj!r} in constraints is not a Constraint")
        self.tasks = tuple(tasks)
        self.constraints = tuple(constraints)
        self._task_rows = _row_slices([t.n_rows for t in self.tasks])
        self._con_rows = _row_slices([c.n_rows for c in self.constraints])
        m = sum(t.n_rows for t in self.tasks)
        p = sum(c.n_rows for c in self.constraints)
        # jac, rhs and con are views of one buffer: one sum checks them all for NaN and inf.
        self._values = np.zeros(m * nv + m + p * nv)
        self.jac = self._values[: m * nv].reshape(m, nv)
        self.rhs = self._values[m * nv : m * nv + m]
        self.con = self._values[m * nv + m :].reshape(p, nv)
        self.weight = np.zeros(m)
        self.lower = np.zeros(p)
        self.upper = np.zeros(p)
        self.slack_weight = np.zeros(p)
        for con, rows in zip(self.constraints, self._con_rows, strict=True):
            self.slack_weight[rows] = con.slack_weight
        self._zeroed = [False] * len(self.tasks)
        # The weight array each task had when its rows were last written (a task's weight
        # setter makes a new array, so an identity check sees every change).
        self._weight_src: list[np.ndarray | None] = [None] * len(self.tasks)
        self.n_eq, self.n_ineq = m, p
        # Each task's and constraint's rows of the buffers, as views made once.
        self._task_views = [(self.jac[r], self.rhs[r]) for r in self._task_rows]
        views = [(self.con[r], self.lower[r], self.upper[r]) for r in self._con_rows]
        pairs = list(zip(self.constraints, views, strict=True))
        self._con_prepared = [(c, v) for c, v in pairs if c.configuration_only]
        self._con_each_tick = [(c, v) for c, v in pairs if not c.configuration_only]

    def prepare(self, state: KinematicState, dt: float) -> None:
        """Fill the rows of the constraints that depend on the configuration alone
        (``Constraint.configuration_only``) at ``state``; the next ``evaluate(state, dt,
        prepared=True)`` keeps them."""
        for con, (con_rows, lower_rows, upper_rows) in self._con_prepared:
            con_rows[...], lower_rows[...], upper_rows[...] = con.compute(state, dt)

    def evaluate(self, state: KinematicState, dt: float, prepared: bool = False) -> bool:
        """Fill the buffers at ``state`` (with ``prepared``, all but the rows :meth:`prepare`
        filled at the same ``state``); False if any entry is NaN (or a bound pair crosses)."""
        for i, (task, rows, (jac_rows, rhs_rows)) in enumerate(
            zip(self.tasks, self._task_rows, self._task_views, strict=True)
        ):
            if not task.active:  # zero weight (e.g. the swing-foot task in double support)
                if not self._zeroed[i]:
                    self.jac[rows] = 0.0
                    self.rhs[rows] = 0.0
                    self.weight[rows] = 0.0
                    self._zeroed[i] = True
                    self._weight_src[i] = None
                continue
            self._zeroed[i] = False
            jac_rows[...], rhs_rows[...] = task.compute(state, dt)
            weight = task.weight
            if weight is not self._weight_src[i]:
                self.weight[rows] = weight
                self._weight_src[i] = weight
        for con, (con_rows, lower_rows, upper_rows) in self._con_prepared if not prepared else ():
            con_rows[...], lower_rows[...], upper_rows[...] = con.compute(state, dt)
        for con, (con_rows, lower_rows, upper_rows) in self._con_each_tick:
            con_rows[...], lower_rows[...], upper_rows[...] = con.compute(state, dt)
        # A NaN or inf anywhere in the matrices makes their sum non-finite (finite entries of
        # these sizes cannot overflow). Bounds may be infinite; ``lower <= upper`` is False for
        # a NaN and for crossed bounds.
        # (ufunc reductions: ndarray.sum and .all add a Python layer each.)
        if not math.isfinite(np.add.reduce(self._values)):
            return False
        return not self.n_ineq or bool(np.logical_and.reduce(self.lower <= self.upper))


def _row_slices(counts: Sequence[int]) -> list[slice]:
    out, start = [], 0
    for n in counts:
        out.append(slice(start, start + n))
        start += n
    return out
