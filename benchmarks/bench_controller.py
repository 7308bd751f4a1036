"""Time of one controller tick on a real take, by stage, with the full hierarchy's share.

Run from the project root::

    python benchmarks/bench_controller.py [TAKE] [--repeats N]

The take (default: the bundled ``both_arms_raise``) is retargeted offline at 50 Hz with the
kinematic robot (``nao-imitate retarget``'s loop) ``--repeats`` times. Printed: median and p99 of
the whole :meth:`Controller.step` (with its part after :meth:`Controller.prepare`, the part
a real-time tick computes once it has the pose) and of its HQP solve (the strict hierarchy on
the real NAO stack, self-collision rows included), and, as the baseline measured in the same
run, one weighted QP over the same tasks and constraints (``hqp.WeightedQP``) at the same
configurations.
Then the residual policy's compute per tick on the same ticks: the observation
(:class:`~nao_imitation_env.policy.observation.Observer` with the take's CoM preview) and the
numpy forward pass of a ``policy.npz`` (``--policy``, default a 64-64 tanh MLP of the shipped
policies' shape with random weights: its time does not depend on the weights).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from nao_imitation_env.control.controller import Controller
from nao_imitation_env.control.kinematic import KinematicRobot
from nao_imitation_env.evaluation.takes import DEFAULT_TAKE
from nao_imitation_env.hqp import WeightedQP
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.source import TakeSource
from nao_imitation_env.policy.mlp import MlpPolicy
from nao_imitation_env.policy.observation import ComPreview, Observer
from nao_imitation_env.robot.model import NaoModel


def stats(label: str, seconds: list[float], base: float | None = None) -> float:
    ms = np.asarray(seconds) * 1e3
    med, p99 = float(np.median(ms)), float(np.percentile(ms, 99))
    ratio = "" if base is None else f"   x{med / base:5.2f} weighted QP"
    print(f"  {label:38s} median {med:7.3f} ms   p99 {p99:7.3f} ms{ratio}")
    return med


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("take", nargs="?", type=Path, default=DEFAULT_TAKE)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--policy", type=Path, default=None, help="a policy.npz to time")
    args = parser.parse_args()
    mlp = MlpPolicy.load(args.policy) if args.policy else MlpPolicy.random()
    nao = NaoModel.load()
    take = read_mvnx(args.take)
    step, after_pose, hqp, weighted, observe, forward = [], [], [], [], [], []
    preview = ComPreview(take)
    for _ in range(args.repeats):
        controller = Controller(nao)
        baseline = WeightedQP(nao.pin_model, controller.stack.levels, controller.dt_s)
        robot = KinematicRobot(nao)
        controller.reset(robot.state(nao.stand_q(), 0.0))
        q = controller.q_plan
        source = TakeSource(take)
        observer = Observer(controller.dt_s)
        t = 0.0
        while not source.finished(t):
            q_before = q
            state = robot.state(q, t)
            t0 = time.perf_counter()
            controller.prepare(state)
            t1 = time.perf_counter()
            controller.step(source.latest(t), state)
            t2 = time.perf_counter()
            step.append(t2 - t0)
            after_pose.append(t2 - t1)
            info = controller.last
            hqp.append(info.hqp.solve_time_s)
            t0 = time.perf_counter()
            baseline.solve(q_before)
            weighted.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            obs = observer.observe(state, info, 1.0, preview.at(source.take_time(t)))
            t1 = time.perf_counter()
            mlp.residual_com_m(obs)
            t2 = time.perf_counter()
            observe.append(t1 - t0)
            forward.append(t2 - t1)
            q = info.q_plan
            t += controller.dt_s
    print(f"{args.take.name}: {len(step)} ticks at 50 Hz ({args.repeats} repeats)")
    base = stats("one weighted QP, same tasks (baseline)", weighted)
    stats("strict hierarchy (HierarchicalQP)", hqp, base)
    stats("whole Controller.step", step, base)
    stats("  of it after prepare (needs the pose)", after_pose, base)
    print(f"residual policy ({mlp.name}), per tick:")
    stats("observation (Observer + CoM preview)", observe)
    stats("numpy forward pass (policy.npz)", forward)
    total = np.asarray(observe) + np.asarray(forward)
    stats("policy total", list(total))


if __name__ == "__main__":
    main()
