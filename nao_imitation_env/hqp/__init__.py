"""Strict hierarchical QP at the velocity level, on any pinocchio (free-flyer) model.

Tasks (equalities, ``min ||W (J v - e)||^2``): :class:`FrameTask`, :class:`ComTask`,
:class:`JointTask`, :class:`PostureTask`, :class:`DampingTask`, :class:`JointCoupling`,
:class:`FixedFrameConstraint`. Constraints (inequalities, ``lb <= C v <= ub``):
:class:`ComPolygonConstraint`, :class:`JointPositionLimit`, :class:`JointVelocityLimit`.
Group them in :class:`Level` objects, highest priority first, and solve each control tick with
:class:`HierarchicalQP`; :func:`build_imitation_stack` assembles the levels of DESIGN.md and
:mod:`nao_imitation_env.control.scenario` shows a controller feeding it. :class:`WeightedQP` is the
single weighted QP over the same levels (the baseline of ``benchmarks/bench_hqp.py``).

Example::

    solver = HierarchicalQP(model, stack.levels, dt=0.02)
    result = solver.solve(q)          # SolveResult: v, q_next, per-level diagnostics
    q = result.q_next
"""

from nao_imitation_env.hqp.com_polygon import ComPolygonConstraint, halfspaces_from_vertices
from nao_imitation_env.hqp.com_task import ComTask
from nao_imitation_env.hqp.damping_task import DampingTask
from nao_imitation_env.hqp.errors import (
    HqpError,
    InvalidTargetError,
    UnknownFrameError,
    UnknownJointError,
)
from nao_imitation_env.hqp.fixed_frame import FixedFrameConstraint
from nao_imitation_env.hqp.frame_task import FrameTask
from nao_imitation_env.hqp.imitation_stack import ImitationStack, build_imitation_stack
from nao_imitation_env.hqp.joint_coupling import JointCoupling
from nao_imitation_env.hqp.joint_limits import JointPositionLimit, JointVelocityLimit
from nao_imitation_env.hqp.joint_task import JointTask
from nao_imitation_env.hqp.level import Level
from nao_imitation_env.hqp.posture_task import PostureTask
from nao_imitation_env.hqp.result import LevelDiagnostics, SolveResult
from nao_imitation_env.hqp.solver import HierarchicalQP
from nao_imitation_env.hqp.state import KinematicState
from nao_imitation_env.hqp.task import BoxConstraint, Constraint, Task
from nao_imitation_env.hqp.weighted import WeightedQP

__all__ = [
    "BoxConstraint",
    "ComPolygonConstraint",
    "ComTask",
    "Constraint",
    "DampingTask",
    "FixedFrameConstraint",
    "FrameTask",
    "HierarchicalQP",
    "HqpError",
    "ImitationStack",
    "InvalidTargetError",
    "JointCoupling",
    "JointPositionLimit",
    "JointTask",
    "JointVelocityLimit",
    "KinematicState",
    "Level",
    "LevelDiagnostics",
    "PostureTask",
    "SolveResult",
    "Task",
    "UnknownFrameError",
    "UnknownJointError",
    "WeightedQP",
    "build_imitation_stack",
    "halfspaces_from_vertices",
]
