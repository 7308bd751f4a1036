"""Training-side throughput: NaoImitation-v0 in SB3's SubprocVecEnv against
PrefetchingSubprocVecEnv (workers build the next episode while they wait), in the same run.

Run from the project root, with the ``train`` extra installed::

    python benchmarks/bench_vec_env.py [--envs 2] [--steps 3000] [--repeats 3] [--world robot]
        [--speeds 1.5,3] [--policy-ms 0.3]

Each vectorised environment is built, reset with one seed and stepped with zero actions for
``--steps`` environment steps in all (after one reset per take, which fills the per-take
caches), the two alternating ``--repeats`` times. ``--policy-ms`` sleeps that
long per vectorised step in the main process, as a stand-in for the policy's forward pass and
the rollout buffer (the workers wait meanwhile). Printed per run: environment steps per second
(wall clock); then each one's median and 99th percentile wall time of a vectorised step over
all its runs, and last the median steps per second of each and their ratio. Both run the same
episodes (the test suite checks they are the same bit for bit); only the waiting differs.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from nao_imitation_env.envs import ENV_ID


def _make(world: str, speeds: tuple[float, float], rank: int):
    def make():
        import gymnasium as gym

        import nao_imitation_env.envs  # noqa: F401  (registers the environment)

        env = gym.make(ENV_ID, world=world, speed_range=speeds)
        env.action_space.seed(rank)
        return env

    return make


def steps_per_s(
    vec_cls, n_envs: int, steps: int, world: str, speeds, policy_s: float
) -> tuple[float, list[float]]:
    """Environment steps per second and each vectorised step's wall time, s."""
    env = vec_cls([_make(world, speeds, rank) for rank in range(n_envs)])
    try:
        for take in env.get_attr("takes")[0]:  # fill each worker's per-take caches
            env.env_method("reset", options={"take": take})
        env.seed(0)
        env.reset()
        action = np.zeros((n_envs, 2), dtype=np.float32)
        t0, done, step_s = time.perf_counter(), 0, []
        while done < steps:
            t_step = time.perf_counter()
            env.step(action)
            step_s.append(time.perf_counter() - t_step)
            if policy_s:
                time.sleep(policy_s)
            done += n_envs
        return done / (time.perf_counter() - t0), step_s
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=2, help="worker processes")
    parser.add_argument("--steps", type=int, default=3000, help="environment steps per run")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--world", default="robot", choices=("nominal", "robot"))
    parser.add_argument("--speeds", default="1.5,3", help="MIN,MAX playback speed")
    parser.add_argument("--policy-ms", type=float, default=0.3)
    args = parser.parse_args()
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from nao_imitation_env.envs.subproc import PrefetchingSubprocVecEnv

    speeds = tuple(float(v) for v in args.speeds.split(","))
    classes = {"SubprocVecEnv": SubprocVecEnv, "PrefetchingSubprocVecEnv": PrefetchingSubprocVecEnv}
    runs: dict[str, list[float]] = {name: [] for name in classes}
    steps_s: dict[str, list[float]] = {name: [] for name in classes}
    for repeat in range(args.repeats):
        for name, cls in classes.items():
            rate, step_s = steps_per_s(
                cls, args.envs, args.steps, args.world, speeds, args.policy_ms * 1e-3
            )
            runs[name].append(rate)
            steps_s[name] += step_s
            print(f"run {repeat + 1}: {name:<26} {rate:7.1f} steps/s", flush=True)
    for name, step_s in steps_s.items():
        ms = np.array(step_s) * 1e3
        print(
            f"{name:<26} vectorised step median {np.median(ms):6.2f} ms, "
            f"p99 {np.percentile(ms, 99):7.2f} ms (a reset inside it: the tail)"
        )
    base, fast = (statistics.median(runs[name]) for name in classes)
    print(
        f"median over {args.repeats} runs ({args.envs} workers, {args.world} world, speeds "
        f"{args.speeds}): SubprocVecEnv {base:.1f} steps/s, PrefetchingSubprocVecEnv "
        f"{fast:.1f} steps/s; ratio {fast / base:.2f}"
    )


if __name__ == "__main__":
    main()
