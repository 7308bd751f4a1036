"""One priority level of the hierarchy: equality tasks plus inequality constraints."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from nao_imitation_env.hqp.task import Constraint, Task


@dataclass
class Level:
    """A priority level.

    Attributes:
        name: label used in diagnostics.
        tasks: equality tasks; the level minimises the sum of their weighted residuals.
        constraints: inequalities; the level minimises their weighted violation (slack).
        damping: damped-least-squares ``lambda`` of this level (see :class:`HierarchicalQP`);
            None uses the solver's default (undamped for level 0).

    In level 0 (the hard level) every :class:`~nao_imitation_env.hqp.task.BoxConstraint` is a
    bound that always holds; the level's tasks (support feet, joint coupling) are met exactly
    whenever that is possible within the bounds.
    """

    name: str
    tasks: Sequence[Task] = field(default_factory=tuple)
    constraints: Sequence[Constraint] = field(default_factory=tuple)
    damping: float | None = None
