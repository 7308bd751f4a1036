"""Where a NaoImitation-v0 step spends its CPU time, stage by stage.

Run from the project root::

    python benchmarks/env_stages.py [--world nominal|robot ...] [--steps N] [--seed S]

Each world named (default: nominal) gets its own environment, stepped with the zero action for
``--steps`` steps from ``reset(seed=S)`` (resetting at the end of an episode; the resets are
left out). With several worlds the environments are stepped in turn, ``--block`` steps at a
time, so that a drift of the machine's speed (up to 2x within minutes on a shared machine)
falls on all of them alike. Each stage below is a method or function wrapped by a timer of this
thread's CPU time (``time.thread_time``). A stage's *self* time is its own time less that of
the stages called inside it, so the self times add up to the whole step; its *total* time
includes them. Printed per world: per stage, in the order of first calls and indented under
the stage that calls it, the mean self and total CPU ms per step and the self share of the
step; last the step's CPU time with and without the timers (the timers' own cost is in the
difference: a few microseconds per wrapped call).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import gymnasium as gym
import numpy as np

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)
from nao_imitation_env.control import controller, cop, feasibility, safety, servo, stiffness
from nao_imitation_env.envs import nao_imitation
from nao_imitation_env.evaluation import episode, metrics
from nao_imitation_env.hqp import solver
from nao_imitation_env.human import source
from nao_imitation_env.policy import observation
from nao_imitation_env.retarget import retargeter
from nao_imitation_env.transport import mujoco_sim

#: (owner, attribute, label): the stages timed. An owner is a class or a module (a function
#: is wrapped where its caller looks it up).
STAGES = (
    (nao_imitation.NaoImitationEnv, "step", "env.step"),
    (source.TakeSource, "latest", "take frame interpolation"),
    (controller.Controller, "prepare", "controller.prepare"),
    (controller.Controller, "_make_info", "step info (the last tick's)"),
    (feasibility.MeasuredCapturePoint, "update", "measured capture point"),
    (cop.FsrCop, "measure", "measured CoP"),
    (solver.HierarchicalQP, "prepare", "hierarchy: kinematics, configuration rows"),
    (controller.Controller, "step", "controller.step"),
    (retargeter.Retargeter, "step", "retargeter"),
    (retargeter, "human_keypoints", "keypoints"),
    (retargeter, "scale_to_robot", "scaling"),
    (retargeter, "map_joints", "joint mapping"),
    (controller.Controller, "_update_contact", "contact"),
    (controller.Controller, "_balance", "balance filter"),
    (controller.Controller, "_set_hqp_targets", "task targets"),
    (solver.HierarchicalQP, "solve", "hierarchy solve"),
    (stiffness.LegStiffnessEstimate, "measured", "leg-gain estimate"),
    (servo.ServoFeedforward, "command", "servo feedforward"),
    (safety.SafetyLayer, "filter", "safety layer"),
    (mujoco_sim.MujocoTransport, "send", "sim.send"),
    (mujoco_sim.MujocoTransport, "wait_next_tick", "physics (substeps)"),
    (mujoco_sim.MujocoTransport, "read_state", "readings"),
    (mujoco_sim.MujocoTransport, "ground_truth", "ground truth"),
    (metrics.EpisodeMetrics, "add", "metrics"),
    (nao_imitation, "observe_loop", "observation"),
    (observation.ComPreview, "at", "CoM preview"),
    (observation.Observer, "observe", "observation vector"),
    (nao_imitation.NaoImitationEnv, "_reward_terms", "reward"),
    (nao_imitation.NaoImitationEnv, "_info", "info"),
    (episode.ClosedLoop, "result", "episode record"),
)


class StageTimer:
    """Wraps each stage; keeps per label the CPU seconds in total and less its inner stages,
    in the books of the world :meth:`select` chose."""

    def __init__(self) -> None:
        self.books: dict[str, tuple[dict[str, float], dict[str, float], dict[str, int]]] = {}
        self.select("")
        self._inner_s = [0.0]  # per open stage: CPU seconds of the stages inside it
        self._originals: list[tuple[object, str, object]] = []

    def select(self, world: str) -> None:
        """Book the stages' times to ``world`` from now on."""
        book = self.books.setdefault(world, (defaultdict(float), defaultdict(float), {}))
        self.total_s, self.self_s, self.depth = book

    def wrap(self, owner: object, name: str, label: str) -> None:
        if not hasattr(owner, name):
            raise AttributeError(f"env_stages: {owner!r} has no {name!r}; update STAGES")
        original = getattr(owner, name)
        self._originals.append((owner, name, original))

        def timed(*args, **kwargs):
            self.depth.setdefault(label, len(self._inner_s) - 1)
            self._inner_s.append(0.0)
            t0 = time.thread_time()
            try:
                return original(*args, **kwargs)
            finally:
                spent = time.thread_time() - t0
                inner = self._inner_s.pop()
                self.total_s[label] += spent
                self.self_s[label] += spent - inner
                self._inner_s[-1] += spent

        setattr(owner, name, timed)

    def unwrap(self) -> None:
        for owner, name, original in reversed(self._originals):
            setattr(owner, name, original)
        self._originals.clear()


class WorldRun:
    """One world's environment, stepped on a block at a time (zero action); resets are left
    out of its CPU time and of the stage times."""

    def __init__(self, world: str, seed: int) -> None:
        self.world = world
        self.env = gym.make("NaoImitation-v0", world=world)
        self.env.reset(seed=seed)
        self.cpu_s = 0.0
        self.steps = 0

    def run(self, steps: int, timer: StageTimer | None) -> None:
        action = np.zeros(2, dtype=np.float32)
        for _ in range(steps):
            if timer is not None:
                timer.select(self.world)
            t0 = time.thread_time()
            _, _, terminated, truncated, _ = self.env.step(action)
            self.cpu_s += time.thread_time() - t0
            self.steps += 1
            if terminated or truncated:
                if timer is not None:
                    timer.select("")  # the reset's stages go to no world
                self.env.reset()


def run_in_turn(runs: list[WorldRun], steps: int, block: int, timer: StageTimer | None) -> None:
    """``steps`` steps of each run, ``block`` at a time, one run after the other."""
    for done in range(0, steps, block):
        for run in runs:
            run.run(min(block, steps - done), timer)


def print_stages(
    world: str, timer: StageTimer, steps: int, seed: int, plain: WorldRun, timed: WorldRun
) -> None:
    total_s, self_s, depth = timer.books[world]
    step_s = total_s["env.step"]
    print(f"{steps} zero-action steps, {world} world, seed {seed}; CPU ms per step")
    print(f"{'stage':<48} {'self':>7} {'total':>7} {'self share':>10}")
    for label in depth:
        name = "  " * depth[label] + label
        print(
            f"{name:<48} {self_s[label] / steps * 1e3:7.3f} "
            f"{total_s[label] / steps * 1e3:7.3f} "
            f"{self_s[label] / step_s:10.1%}"
        )
    print(
        f"CPU per step: {plain.cpu_s / plain.steps * 1e3:.3f} ms without the timers, "
        f"{timed.cpu_s / timed.steps * 1e3:.3f} ms with them"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--world", choices=("nominal", "robot"), nargs="+", default=["nominal"])
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--block", type=int, default=100, help="steps of one world at a time")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    worlds = list(dict.fromkeys(args.world))
    plain = [WorldRun(w, args.seed) for w in worlds]
    run_in_turn(plain, args.steps, args.block, None)
    timed = [WorldRun(w, args.seed) for w in worlds]
    timer = StageTimer()
    for owner, name, label in STAGES:
        timer.wrap(owner, name, label)
    try:
        run_in_turn(timed, args.steps, args.block, timer)
    finally:
        timer.unwrap()
        for run in plain + timed:
            run.env.close()
    for k, world in enumerate(worlds):
        if k:
            print()
        print_stages(world, timer, args.steps, args.seed, plain[k], timed[k])


if __name__ == "__main__":
    main()
