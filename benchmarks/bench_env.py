"""Speed of the NaoImitation-v0 environment against Gymnasium's Humanoid-v5, in the same run.

Run from the project root::

    python benchmarks/bench_env.py [--steps N]

Each environment is stepped with zero/random actions for ``--steps`` steps (resetting at the
end of an episode; reset time is excluded) and timed per step. Printed per environment: median
and 99th percentile step time, steps per second, and the real-time factor (simulated seconds
per wall-clock second: one NaoImitation step is a 20 ms control tick with the full controller,
one Humanoid-v5 step is 15 ms of physics); then the ratio of the step rates. Humanoid-v5 is the
baseline: a MuJoCo humanoid of similar size with no controller in the loop.
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)


def time_steps(env: gym.Env, steps: int, action_fn, seed: int = 0) -> tuple[np.ndarray, float]:
    """Seconds per step (one value per step) and the simulated seconds per step."""
    env.reset(seed=seed)
    out = np.empty(steps)
    for i in range(steps):
        action = action_fn()
        t0 = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        out[i] = time.perf_counter() - t0
        if terminated or truncated:
            env.reset()
    return out, float(env.unwrapped.dt)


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
    base, base_dt = time_steps(humanoid, args.steps, lambda: humanoid.action_space.sample())
    nao = gym.make("NaoImitation-v0")
    zero, dt = time_steps(nao, args.steps, lambda: np.zeros(2, dtype=np.float32))
    rand, _ = time_steps(nao, args.steps, lambda: rng.uniform(-1, 1, 2).astype(np.float32))

    print(line("Humanoid-v5, random actions", base, base_dt))
    print(line("NaoImitation-v0, zero action", zero, dt))
    print(line("NaoImitation-v0, random actions", rand, dt))
    print(
        f"NaoImitation-v0 / Humanoid-v5 step rate: {np.mean(base) / np.mean(zero):.3f} "
        f"(zero action), {np.mean(base) / np.mean(rand):.3f} (random)"
    )


if __name__ == "__main__":
    main()
