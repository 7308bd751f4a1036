"""Base classes: equality tasks and inequality constraints on the generalized velocity.

The decision variable of every level is the generalized velocity ``v`` (nv,) in pinocchio's
tangent convention; the next configuration is ``pin.integrate(model, q, v * dt)``.

* A :class:`Task` (equality) contributes the least-squares objective ``|| W (J v - e) ||^2``
  with ``J`` (m, nv), ``e`` (m,) and diagonal row weights ``W``. Tasks define an ``error`` such
  that ``e = gain * error / dt``: one step of ``J v = e`` removes the fraction ``gain`` of the
  error (to first order), and ``d error / dt = -J v``.
* A :class:`Constraint` (inequality) contributes ``lb <= C v <= ub`` (``C`` (m, nv), bounds in
  velocity units, ``-inf`` / ``+inf`` allowed). In the hard level it must hold; in other levels
  its violation (slack) is minimised with weight ``slack_weight``.
* A :class:`BoxConstraint` is a constraint on single entries of ``v``; in the hard level the
  solver treats it as a bound that always holds.
"""

from __future__ import annotations

import abc

import numpy as np

from nao_imitation_env.hqp.errors import HqpError, InvalidTargetError
from nao_imitation_env.hqp.state import KinematicState


def as_row_weights(weight: float | np.ndarray, n_rows: int, what: str) -> np.ndarray:
    """A scalar or (n_rows,) weight as a (n_rows,) finite non-negative float array."""
    w = np.asarray(weight, dtype=float)
    w = np.full(n_rows, float(w)) if w.ndim == 0 else w.copy()
    if w.shape != (n_rows,):
        raise HqpError(f"{what}: weight has shape {w.shape}, expected a scalar or ({n_rows},)")
    if not np.all(np.isfinite(w)) or np.any(w < 0):
        raise HqpError(f"{what}: weights must be finite and >= 0, got {w}")
    return w


def check_finite(value: np.ndarray, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` (not a copy if it is one already: the callers
    copy it into their buffers); :class:`InvalidTargetError` if not or if NaN."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise InvalidTargetError(f"{what} has shape {arr.shape}, expected {shape}")
    if not np.isfinite(arr).all():
        raise InvalidTargetError(f"{what} has non-finite entries: {arr}")
    return arr


def check_gain(gain: float, what: str) -> float:
    """A gain in (0, 1]: the fraction of the error removed per control step."""
    gain = float(gain)
    if not 0.0 < gain <= 1.0:
        raise HqpError(f"{what}: gain must be in (0, 1], got {gain}")
    return gain


class Task(abc.ABC):
    """Equality task ``min || W (J v - e) ||^2`` (see the module docstring).

    Args:
        n_rows: number of task rows m.
        weight: scalar or (m,) row weights ``W`` (>= 0).
        gain: fraction of the error removed per step, in (0, 1].
        name: label used in diagnostics.
    """

    def __init__(self, n_rows: int, weight: float | np.ndarray, gain: float, name: str) -> None:
        self.n_rows = int(n_rows)
        self.name = name
        self.gain = check_gain(gain, name)
        self.weight = weight

    @property
    def weight(self) -> np.ndarray:
        """(m,) row weights ``W`` (read-only: assign a new weight to change it)."""
        return self._weight

    @weight.setter
    def weight(self, value: float | np.ndarray) -> None:
        weight = as_row_weights(value, self.n_rows, self.name)
        weight.setflags(write=False)  # a new array per change: the stacking sees it by identity
        self._weight = weight
        self._active = bool(weight.any())

    @property
    def active(self) -> bool:
        """False when every row weight is zero: the task then neither acts nor constrains."""
        return self._active

    @abc.abstractmethod
    def error(self, state: KinematicState) -> np.ndarray:
        """(m,) current task error (target minus current, in the task's units)."""

    @abc.abstractmethod
    def jacobian(self, state: KinematicState) -> np.ndarray:
        """(m, nv) task Jacobian ``J`` (``d error / dt = -J v``)."""

    def compute(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(J, e)`` with ``e = gain * error / dt`` (m,) in task units per second."""
        return self.jacobian(state), (self.gain / dt) * self.error(state)


class Constraint(abc.ABC):
    """Inequality ``lb <= C v <= ub`` on the generalized velocity.

    Args:
        n_rows: number of rows m.
        slack_weight: weight ``w`` of the slack ``s`` (cost ``w^2 ||s||^2``) outside the hard
            level. High by default: a constraint gives way only when it cannot be met.
        name: label used in diagnostics.
    """

    #: True when :meth:`compute` depends on the configuration and ``dt`` alone (no target,
    #: nothing set between ticks), so that it can run before a tick's targets are set.
    configuration_only = False

    def __init__(self, n_rows: int, slack_weight: float, name: str) -> None:
        self.n_rows = int(n_rows)
        self.name = name
        slack_weight = float(slack_weight)
        if not (np.isfinite(slack_weight) and slack_weight > 0):
            raise HqpError(f"{name}: slack_weight must be finite and > 0, got {slack_weight}")
        self.slack_weight = slack_weight

    @abc.abstractmethod
    def compute(
        self, state: KinematicState, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(C, lb, ub)``: (m, nv), (m,), (m,); bounds may be infinite."""


class BoxConstraint(Constraint):
    """Bounds ``lb <= v[indices] <= ub`` on single velocity entries.

    Subclasses set ``indices`` ((m,) int, unique) and implement :meth:`bounds`.
    """

    def __init__(self, indices: np.ndarray, nv: int, slack_weight: float, name: str) -> None:
        super().__init__(len(indices), slack_weight, name)
        self.indices = np.asarray(indices, dtype=int)
        self._selection = np.zeros((len(self.indices), nv))
        self._selection[np.arange(len(self.indices)), self.indices] = 1.0

    @abc.abstractmethod
    def bounds(self, state: KinematicState, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """``(lb, ub)`` of ``v[indices]``, each (m,), velocity units."""

    def compute(
        self, state: KinematicState, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        lb, ub = self.bounds(state, dt)
        return self._selection, lb, ub
