"""``Controller.prepare(state)`` then ``step(frame, state)`` is the same tick as one whose
solver prepares nothing ahead (everything computed when it solves, as before the split).

The real-time loop prepares each tick between its sensor read and the pose; evaluation and
training call ``step`` only. Both run here in closed loop in MuJoCo on the bundled fast kick
(double and single support, lifts, a landing, the swing leg's velocity box rescaled as the
phase changes), and every command, plan and balance output must be the same, bit for bit.
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PROJECT_ROOT

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.control.controller import Controller
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.source import TakeSource
from nao_imitation_env.robot.model import NaoModel
from nao_imitation_env.transport.mujoco_sim import MujocoTransport

TAKE = PROJECT_ROOT / "mocap" / "demo" / "kick_fast.mvnx"


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def _solve_unprepared(solver) -> None:
    """Make ``solver`` ignore every ``prepare`` but its own, so that each ``solve`` computes the
    kinematics and rows at the moment it runs, as before the split (the reference)."""
    real_prepare, real_solve = solver.prepare, solver.solve
    inside = False

    def prepare(q):
        if inside:
            real_prepare(q)

    def solve(q):
        nonlocal inside
        inside = True
        try:
            return real_solve(q)
        finally:
            inside = False

    solver.prepare, solver.solve = prepare, solve


def _episode(nao: NaoModel, prepared: bool, ticks: int) -> list[tuple]:
    """What every tick gave: command, plan, support phase, CoM reference, measured CoP. The
    plain episode's solver prepares nothing ahead of its solve."""
    sim = MujocoTransport(nao)
    controller = Controller(nao)
    if not prepared:
        _solve_unprepared(controller.solver)
    state = sim.reset()
    controller.reset(state)
    source = TakeSource(read_mvnx(TAKE))
    out = []
    for k in range(ticks):
        if prepared:
            controller.prepare(state)
        command = controller.step(source.latest(k * controller.dt_s), state)
        info = controller.last
        out.append(
            (command.q_cmd_rad, info.q_plan, int(info.support_phase), info.com_ref_world_m,
             info.cop_world_m)
        )  # fmt: skip
        sim.send(command)
        sim.wait_next_tick()
        state = sim.read_state()
    return out


def test_prepared_ticks_equal_plain_steps_in_closed_loop(nao):
    ticks = 250  # 5 s: the kick lifts the right foot and puts it down again
    plain = _episode(nao, prepared=False, ticks=ticks)
    prepared = _episode(nao, prepared=True, ticks=ticks)
    phases = {tick[2] for tick in plain}
    assert SupportPhase.DOUBLE in phases and len(phases) > 1, "the take must leave double support"
    for k, (a, b) in enumerate(zip(plain, prepared, strict=True)):
        for x, y in zip(a, b, strict=True):
            if x is None or y is None:
                assert x is y, f"tick {k}"
            else:
                assert np.array_equal(x, y), f"tick {k} differs"


def test_step_refuses_a_state_other_than_the_prepared_one(nao):
    sim = MujocoTransport(nao)
    controller = Controller(nao)
    state = sim.reset()
    controller.reset(state)
    controller.prepare(state)
    with pytest.raises(RuntimeError, match="already prepared"):
        controller.prepare(state)
    other = sim.read_state()
    frame = TakeSource(read_mvnx(TAKE)).latest(0.0)
    with pytest.raises(ValueError, match="prepare"):
        controller.step(frame, other)
    controller.reset(state)  # a reset forgets what was prepared
    controller.prepare(other)
    controller.step(frame, other)


def test_solver_prepared_at_another_configuration_prepares_again(nao):
    """``HierarchicalQP.prepare(q1)`` then ``solve(q2)``: the bounds and the self-collision rows
    are those of ``q2`` (the same solution as without the prepare)."""
    sim = MujocoTransport(nao)
    state = sim.reset()
    a, b = Controller(nao), Controller(nao)
    a.reset(state)
    b.reset(state)
    assert any(c.configuration_only for lv in a.stack.levels for c in lv.constraints)
    q1 = a.q_plan
    q2 = q1.copy()
    q2[nao.pin_q_idx] += np.random.default_rng(0).uniform(-0.3, 0.3, len(nao.pin_q_idx))
    b.solver.prepare(q1)
    plain, prepared = a.solver.solve(q2), b.solver.solve(q2)
    assert np.array_equal(plain.v, prepared.v)
    assert np.array_equal(a.solver.box_lower, b.solver.box_lower)
    b.solver.prepare(q2)
    assert np.array_equal(a.solver.solve(q1).v, b.solver.solve(q1).v)


def test_solver_whose_kinematics_moved_after_prepare_prepares_again(nao):
    """``prepare(q1)``, the shared kinematics moved to ``q2`` by someone else, ``solve(q2)``:
    the bounds and rows are those of ``q2``, and ``solve(q1)`` then is at ``q1`` again."""
    sim = MujocoTransport(nao)
    state = sim.reset()
    a, b = Controller(nao), Controller(nao)
    a.reset(state)
    b.reset(state)
    q1 = a.q_plan
    q2 = q1.copy()
    q2[nao.pin_q_idx] += np.random.default_rng(1).uniform(-0.3, 0.3, len(nao.pin_q_idx))
    b.solver.prepare(q1)
    b.solver.state.update(q2)
    assert np.array_equal(a.solver.solve(q2).v, b.solver.solve(q2).v)
    b.solver.prepare(q1)
    b.solver.state.update(q2)
    assert np.array_equal(a.solver.solve(q1).v, b.solver.solve(q1).v)
