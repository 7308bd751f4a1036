"""Digests of whole episodes, to show that a speed-up leaves them the same, bit for bit.

Run from the project root, before and after a change, and compare the printed lines::

    python benchmarks/episode_digest.py > before.txt
    ... change the code ...
    python benchmarks/episode_digest.py | diff before.txt -

Each line is the SHA-256 of everything one run produced, byte for byte (arrays by their raw
float64 bytes, floats by ``repr``), compute times left out:

- ``env``: ``NaoImitation-v0`` episodes (nominal and robot world, zero and random actions):
  observation, reward, ``info`` (with the final ``episode_metrics``), the servo targets sent to
  MuJoCo and the MuJoCo state after every step;
- ``fall``: two episodes pushed over (a strong force on the torso), then 80 ticks of the robot
  lying on the floor: the ground truth (other bodies touching the floor) and the readings;
- ``offline``: ``retarget_offline`` (the kinematic robot) of bundled takes;
- ``evaluate``: ``run_episode`` records (``nao-imitate evaluate``'s episodes) in MuJoCo.

The real takes (``NAO_IMITATION_TAKES`` or ``../shared/mocap``) are used when present. Digests
depend on the machine's floating-point libraries: compare runs on one machine.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import gymnasium as gym
import numpy as np

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)
from nao_imitation_env.control.offline import retarget_offline
from nao_imitation_env.evaluation.episode import run_episode
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.robot.model import NaoModel

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "mocap" / "demo"


def shared_take(name: str) -> Path | None:
    folder = Path(os.environ.get("NAO_IMITATION_TAKES", ROOT.parent / "shared" / "mocap"))
    path = folder / name
    return path if path.is_file() else None


class Digest:
    """SHA-256 of a stream of values (nested dicts, lists, arrays, numbers, strings)."""

    def __init__(self) -> None:
        self._h = hashlib.sha256()

    def add(self, value) -> None:
        h = self._h
        if isinstance(value, dict):
            for key in sorted(value, key=str):
                if not str(key).startswith("step_ms"):  # compute times
                    h.update(str(key).encode())
                    self.add(value[key])
        elif isinstance(value, (list, tuple)):
            h.update(f"[{len(value)}".encode())
            for item in value:
                self.add(item)
        elif isinstance(value, np.ndarray):
            h.update(f"{value.dtype}{value.shape}".encode())
            h.update(np.ascontiguousarray(value).tobytes())
        elif hasattr(value, "__dataclass_fields__"):
            self.add({k: getattr(value, k) for k in value.__dataclass_fields__})
        else:  # numbers, strings, None, enums
            h.update(repr(float(value) if isinstance(value, np.floating) else value).encode())

    def hex(self) -> str:
        return self._h.hexdigest()


def env_episode(digest: Digest, take: Path, speed: float, seed: int, action: str, world: str):
    env = gym.make("NaoImitation-v0", takes=[take], speed_range=(speed, speed), world=world)
    rng = np.random.default_rng(seed)
    try:
        obs, info = env.reset(seed=seed)
        digest.add([obs, info])
        loop = env.unwrapped.loop
        for _ in range(400):
            a = rng.uniform(-1, 1, 2) if action == "random" else np.zeros(2)
            obs, reward, terminated, truncated, info = env.step(a)
            digest.add([obs, reward, terminated, truncated, info])
            digest.add([loop.sim.data.ctrl, loop.sim.data.qpos, loop.sim.data.qvel])
            if terminated or truncated:
                break
    finally:
        env.close()


def fall_episode(digest: Digest, seed: int, force_n: list[float]) -> None:
    env = gym.make("NaoImitation-v0", takes=[DEMO / "both_arms_raise.mvnx"], speed_range=(1, 1))
    rng = np.random.default_rng(seed)
    try:
        digest.add(list(env.reset(seed=seed)))
        loop = env.unwrapped.loop
        for i in range(300):
            if i == 40:
                loop.sim.apply_force(np.array(force_n))
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
            digest.add([obs, reward, terminated, info, loop.truth])
            if terminated or truncated:
                break
        for _ in range(80):  # lying on the floor
            loop.sim.wait_next_tick()
            digest.add([loop.sim.read_state(), loop.sim.ground_truth()])
    finally:
        env.close()


def main() -> None:
    nao = NaoModel.load()
    both_hands_up, left_arm_up = shared_take("both_hands_up.mvnx"), shared_take("left_arm_up.mvnx")
    bending_down = shared_take("bending_down.mvnx")
    runs = {
        "env": [
            (DEMO / "kick.mvnx", 2.0, 4, "random", "nominal"),
            (DEMO / "both_arms_raise.mvnx", 1.0, 1, "zero", "nominal"),
            (both_hands_up or DEMO / "squat.mvnx", 1.5, 2, "random", "nominal"),
            (DEMO / "single_leg_stance_left.mvnx", 1.0, 3, "random", "robot"),
            (DEMO / "kick_fast.mvnx", 3.0, 5, "zero", "robot"),
        ],
        "fall": [(1, [60.0, 0.0, 0.0]), (2, [0.0, -45.0, 0.0])],
        "offline": [
            (DEMO / "both_arms_raise.mvnx", 1.0),
            (DEMO / "kick.mvnx", 2.0),
            (left_arm_up or DEMO / "left_arm_raise.mvnx", 1.0),
        ],
        "evaluate": [
            (DEMO / "kick.mvnx", 1.5, 0),
            (bending_down or DEMO / "bend_forward.mvnx", 1.0, 1),
            (DEMO / "weight_shift_left.mvnx", 2.0, 2),
        ],
    }
    for part, specs in runs.items():
        for spec in specs:
            digest = Digest()
            if part == "env":
                env_episode(digest, *spec)
            elif part == "fall":
                fall_episode(digest, *spec)
            elif part == "offline":
                take, speed = spec
                digest.add(retarget_offline(read_mvnx(take), speed=speed, nao_model=nao))
            else:
                take, speed, seed = spec
                digest.add(run_episode(take, speed, seed, nao=nao))
            label = " ".join(Path(s).stem if isinstance(s, Path) else str(s) for s in spec)
            print(f"{part:<9} {label:<45} {digest.hex()[:32]}")


if __name__ == "__main__":
    main()
