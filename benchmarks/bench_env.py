"""Speed of the NaoImitation-v0 environment against Gymnasium's Humanoid-v5, in the same run.

Run from the project root::

    python benchmarks/bench_env.py [--steps N]

Each environment is stepped with zero/random actions for ``--steps`` steps (resetting at the
end of an episode; reset time is excluded) and timed per step. Printed per environment: median
and 99th percentile step time, steps per second, and the real-time factor (simulated seconds
per wall-clock second: one NaoImitation step is a 20 ms control tick with the full controller,
one Humanoid-v5 step is 15 ms of physics); then each one's mean CPU time per step (steadier than
the wall clock when other jobs share the machine) and last the ratio of the step rates.
Humanoid-v5 is the baseline: a MuJoCo humanoid of similar size with no controller in the loop.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)


def time_steps(
    env: gym.Env, steps: int, action_fn, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, float]:
    """Wall-clock and CPU seconds per step (one value per step) and the simulated seconds per
    step. The CPU time (this thread's) is steadier than the wall clock on a shared machine."""
    env.reset(seed=seed)
    wall, cpu = np.empty(steps), np.empty(steps)
    for i in range(steps):
        action = action_fn()
        c0, t0 = time.thread_time(), time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        wall[i], cpu[i] = time.perf_counter() - t0, time.thread_time() - c0
        if terminated or truncated:
            env.reset()
    return wall, cpu, float(env.unwrapped.dt)


def line(name: str, t: np.ndarray, dt_s: float) -> str:
    med, p99 = float(np.median(t)), float(np.percentile(t, 99))
    return (
        f"{name:<34} median {med * 1e3:7.3f} ms  p99 {p99 * 1e3:7.3f} ms  "
        f"{1 / np.mean(t):8,.0f} steps/s  RTF {dt_s / np.mean(t):6.1f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="steps per environment")
    args = parser.parse_args()

    humanoid = gym.make("Humanoid-v5")
    rng = np.random.default_rng(0)
    base, base_cpu, base_dt = time_steps(
        humanoid, args.steps, lambda: humanoid.action_space.sample()
    )
    nao = gym.make("NaoImitation-v0")
    zero, zero_cpu, dt = time_steps(nao, args.steps, lambda: np.zeros(2, dtype=np.float32))
    rand, rand_cpu, _ = time_steps(
        nao, args.steps, lambda: rng.uniform(-1, 1, 2).astype(np.float32)
    )

    print(line("Humanoid-v5, random actions", base, base_dt))
    print(line("NaoImitation-v0, zero action", zero, dt))
    print(line("NaoImitation-v0, random actions", rand, dt))
    print(
        f"CPU time per step, mean: Humanoid-v5 {np.mean(base_cpu) * 1e3:.3f} ms, "
        f"NaoImitation-v0 {np.mean(zero_cpu) * 1e3:.3f} ms (zero action), "
        f"{np.mean(rand_cpu) * 1e3:.3f} ms (random); CPU-time step rate "
        f"{np.mean(base_cpu) / np.mean(zero_cpu):.3f} / {np.mean(base_cpu) / np.mean(rand_cpu):.3f}"
    )
    print(
        f"NaoImitation-v0 / Humanoid-v5 step rate: {np.mean(base) / np.mean(zero):.3f} "
        f"(zero action), {np.mean(base) / np.mean(rand):.3f} (random)"
    )


if __name__ == "__main__":
    main()
