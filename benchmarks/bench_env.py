"""Speed of the NaoImitation-v0 environment against Gymnasium's Humanoid-v5, in the same run.

Run from the project root::

    python benchmarks/bench_env.py [--steps N]

Each environment is stepped with zero/random actions for ``--steps`` steps (resetting at the
end of an episode; reset time is excluded) and timed per step. The three are stepped in turn,
``--block`` steps at a time, so that each sees the same machine: on a shared machine the speed
drifts by up to 2x within minutes, which one environment after the other would put into the
ratio. Printed per environment: median and 99th percentile step time, steps per second, and the
real-time factor (simulated seconds per wall-clock second: one NaoImitation step is a 20 ms
control tick with the full controller, one Humanoid-v5 step is 15 ms of physics); then each
one's mean CPU time per step (steadier than the wall clock when other jobs share the machine)
and last the ratio of the step rates. Humanoid-v5 is the baseline: a MuJoCo humanoid of
similar size with no controller in the loop.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)


class Stepper:
    """Steps one environment on, a block at a time, keeping the wall-clock and CPU seconds
    (this thread's) of every step; an episode that ends is reset, outside the timing."""

    def __init__(self, env: gym.Env, action_fn, seed: int = 0) -> None:
        self.env, self.action_fn = env, action_fn
        self.wall: list[float] = []
        self.cpu: list[float] = []
        self.dt_s = float(env.unwrapped.dt)
        env.reset(seed=seed)

    def run(self, steps: int) -> None:
        env, action_fn = self.env, self.action_fn
        for _ in range(steps):
            action = action_fn()
            c0, t0 = time.thread_time(), time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            self.wall.append(time.perf_counter() - t0)
            self.cpu.append(time.thread_time() - c0)
            if terminated or truncated:
                env.reset()


def line(name: str, t: np.ndarray, dt_s: float) -> str:
    med, p99 = float(np.median(t)), float(np.percentile(t, 99))
    return (
        f"{name:<34} median {med * 1e3:7.3f} ms  p99 {p99 * 1e3:7.3f} ms  "
        f"{1 / np.mean(t):8,.0f} steps/s  RTF {dt_s / np.mean(t):6.1f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per environment")
    parser.add_argument(
        "--block", type=int, default=100, help="steps of one environment before the next"
    )
    args = parser.parse_args()

    humanoid = gym.make("Humanoid-v5")
    rng = np.random.default_rng(0)
    steppers = {
        "Humanoid-v5, random actions": Stepper(humanoid, lambda: humanoid.action_space.sample()),
        "NaoImitation-v0, zero action": Stepper(
            gym.make("NaoImitation-v0"), lambda: np.zeros(2, dtype=np.float32)
        ),
        "NaoImitation-v0, random actions": Stepper(
            gym.make("NaoImitation-v0"), lambda: rng.uniform(-1, 1, 2).astype(np.float32)
        ),
    }
    for done in range(0, args.steps, args.block):
        for stepper in steppers.values():
            stepper.run(min(args.block, args.steps - done))

    for name, stepper in steppers.items():
        print(line(name, np.array(stepper.wall), stepper.dt_s))
    base, zero, rand = (np.mean(s.wall) for s in steppers.values())
    base_cpu, zero_cpu, rand_cpu = (np.mean(s.cpu) for s in steppers.values())
    print(
        f"CPU time per step, mean: Humanoid-v5 {base_cpu * 1e3:.3f} ms, "
        f"NaoImitation-v0 {zero_cpu * 1e3:.3f} ms (zero action), "
        f"{rand_cpu * 1e3:.3f} ms (random); CPU-time step rate "
        f"{base_cpu / zero_cpu:.3f} / {base_cpu / rand_cpu:.3f}"
    )
    print(
        f"NaoImitation-v0 / Humanoid-v5 step rate: {base / zero:.3f} "
        f"(zero action), {base / rand:.3f} (random)"
    )


if __name__ == "__main__":
    main()
