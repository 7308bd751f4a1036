"""Building the next episode ahead (``NaoImitationEnv.prepare_next_episode``) and the vectorised
environment whose workers do it while they wait (``PrefetchingSubprocVecEnv``): the episodes are
the ones a plain reset and SB3's ``SubprocVecEnv`` give, bit for bit."""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest
from conftest import PROJECT_ROOT
from stable_baselines3.common.vec_env import SubprocVecEnv

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)
from nao_imitation_env.envs.subproc import PrefetchingSubprocVecEnv
from nao_imitation_env.errors import NaoImitationError

DEMO = PROJECT_ROOT / "mocap" / "demo"
#: Short takes, played fast: an episode lasts some hundred steps.
TAKES = [DEMO / "weight_shift_left.mvnx", DEMO / "kick_fast.mvnx", DEMO / "left_arm_raise.mvnx"]
SPEEDS = (2.5, 3.0)
#: The stand and the preroll (0.5 s + 1.5 s at 50 Hz) and the loop's construction: more calls
#: than this are needed to build an episode by calling ``prepare_next_episode`` alone.
BUILD_CALLS = 101


def make_env(world: str = "robot") -> gym.Env:
    return gym.make("NaoImitation-v0", takes=TAKES, speed_range=SPEEDS, world=world)


def record(obs, reward=None, terminated=None, truncated=None, info=None):
    """One step as bytes and reprs (compute times left out)."""
    info = dict(info or {})
    metrics = info.pop("episode_metrics", None)
    if metrics is not None:
        info["episode_metrics"] = {
            k: v for k, v in metrics.items() if k not in ("step_ms_median", "step_ms_p99")
        }
    return obs.tobytes(), reward, terminated, truncated, repr(sorted(info.items()))


def rollout(n_steps: int, prepare_calls, seed: int = 3) -> tuple[list, int]:
    """Steps with random actions across episode ends, calling ``prepare_next_episode``
    ``prepare_calls(i)`` times after step ``i``; the records and the number of resets."""
    env = make_env()
    obs, info = env.reset(seed=seed)
    out, resets = [record(obs, info=info)], 0
    actions = np.random.default_rng(1).uniform(-1, 1, (n_steps, 2)).astype(np.float32)
    for i, action in enumerate(actions):
        out.append(record(*env.step(action)))
        if out[-1][2] or out[-1][3]:
            obs, info = env.reset()
            out.append(record(obs, info=info))
            resets += 1
        for _ in range(prepare_calls(i)):
            env.unwrapped.prepare_next_episode()
    env.close()
    return out, resets


def test_an_episode_built_ahead_is_the_one_reset_builds():
    plain, resets = rollout(600, lambda i: 0)
    assert resets >= 3  # the comparison crosses several episode ends
    partly, _ = rollout(600, lambda i: (7 * i) % 5)  # a few ticks between steps, unfinished
    ahead, _ = rollout(600, lambda i: 2 * BUILD_CALLS)  # ready long before the reset
    assert partly == plain
    assert ahead == plain


def test_prepare_next_episode_reports_its_progress():
    env = make_env().unwrapped
    assert env.prepare_next_episode() is False  # nothing to prepare before the first reset
    env.reset(seed=0)
    calls = 1
    while env.prepare_next_episode():
        calls += 1
        assert calls < 10 * BUILD_CALLS
    assert calls >= BUILD_CALLS - 1
    assert env.prepare_next_episode() is False  # ready: nothing more to do
    env.reset()
    assert env.prepare_next_episode() is True  # the episode after it is drawn
    env.close()


@pytest.mark.parametrize(
    "reset_kwargs",
    [{"seed": 9}, {"options": {"speed": 2.0}}, {"options": {"take": TAKES[1], "settle_s": 0.1}}],
)
def test_a_reset_with_a_seed_or_options_discards_the_episode_built_ahead(reset_kwargs):
    def episode_starts(prepare: bool) -> list:
        env = make_env()
        env.reset(seed=4)
        for _ in range(20):
            env.step(np.zeros(2, dtype=np.float32))
        if prepare:
            for _ in range(BUILD_CALLS // 2):
                env.unwrapped.prepare_next_episode()
        starts = [record(*env.reset(**reset_kwargs))]
        starts.append(record(*env.reset()))  # the draws after it did not move either
        env.close()
        return starts

    assert episode_starts(prepare=True) == episode_starts(prepare=False)


def test_an_episode_that_cannot_be_built_ahead_fails_at_its_reset(tmp_path):
    good = tmp_path / "good.mvnx"
    good.write_bytes(TAKES[0].read_bytes())
    broken = tmp_path / "broken.mvnx"
    broken.write_bytes(TAKES[0].read_bytes()[:5000])  # truncated mid-file
    failures = 0
    for seed in range(12):
        env = gym.make("NaoImitation-v0", takes=[good, broken], world="nominal").unwrapped
        try:
            env.reset(seed=seed)
        except NaoImitationError:
            continue  # the broken take drawn first
        if env.prepare_next_episode():
            continue  # the good take drawn next: built as usual
        failures += 1
        with pytest.raises(NaoImitationError, match="broken.mvnx"):
            env.reset()
        env.close()
    assert failures >= 1


def vec_rollout(vec_cls, n_steps: int) -> tuple[list, int]:
    env = vec_cls([make_env for _ in range(2)])
    try:
        env.seed(11)
        out = [env.reset().tobytes()]
        dones_seen = 0
        for i in range(n_steps):
            if i % 20 == 0:
                time.sleep(0.05)  # a wait long enough for the workers to build ahead
            obs, rewards, dones, infos = env.step(np.zeros((2, 2), dtype=np.float32))
            dones_seen += int(dones.sum())
            infos = [
                record(info.pop("terminal_observation", obs[k]), info=info)
                for k, info in enumerate(infos)
            ]
            out.append((obs.tobytes(), rewards.tobytes(), dones.tobytes(), infos))
        assert env.get_attr("speed_range") == [SPEEDS, SPEEDS]
        assert env.env_is_wrapped(gym.Wrapper) == [True, True]
        return out, dones_seen
    finally:
        env.close()


def test_prefetching_workers_run_the_episodes_of_subprocvecenv():
    plain, dones = vec_rollout(SubprocVecEnv, 420)
    assert dones >= 3
    prefetching, _ = vec_rollout(PrefetchingSubprocVecEnv, 420)
    assert prefetching == plain


def test_prefetching_workers_build_the_next_episode_while_they_wait():
    env = PrefetchingSubprocVecEnv([make_env])
    try:
        env.seed(0)
        env.reset()
        env.step(np.zeros((1, 2), dtype=np.float32))
        # Each call below adds one tick at most; fewer calls than an episode needs end with it
        # ready only if the worker built it meanwhile.
        for _ in range(BUILD_CALLS // 2):
            time.sleep(0.5)
            if env.env_method("prepare_next_episode") == [False]:
                break
        else:
            pytest.fail("the worker did not build the next episode while it waited")
    finally:
        env.close()
