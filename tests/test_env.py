"""NaoImitation-v0: the Gymnasium API, determinism, zero action = the analytic controller,
termination on a fall, truncation at the end of the take, rendering."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from conftest import PROJECT_ROOT
from gymnasium.utils.env_checker import check_env

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)
from nao_imitation_env.evaluation.episode import EpisodeConfig, run_episode
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.policy.observation import OBS_SIZE
from nao_imitation_env.transport.mujoco_sim import Perturbations

SHORT_TAKE = PROJECT_ROOT / "mocap" / "demo" / "weight_shift_left.mvnx"
ARM_TAKE = PROJECT_ROOT / "mocap" / "demo" / "left_arm_raise.mvnx"


def rollout(env, actions, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, info["take"], info["speed"])]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        out.append((obs, reward, info["take"], info["speed"]))
        if terminated or truncated:
            break
    return out


def test_passes_gymnasiums_env_checker():
    env = gym.make("NaoImitation-v0")
    assert env.spec.id == "NaoImitation-v0"
    check_env(env.unwrapped, skip_render_check=True)
    assert env.observation_space.shape == (OBS_SIZE,)
    assert env.action_space.shape == (2,)


def test_deterministic_under_a_seed():
    actions = np.random.default_rng(0).uniform(-1, 1, (40, 2))
    a = rollout(gym.make("NaoImitation-v0"), actions, seed=3)
    b = rollout(gym.make("NaoImitation-v0"), actions, seed=3)
    assert len(a) == len(b)
    for (obs_a, r_a, take_a, v_a), (obs_b, r_b, take_b, v_b) in zip(a, b, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert (r_a, take_a, v_a) == (r_b, take_b, v_b)
    c = rollout(gym.make("NaoImitation-v0"), actions, seed=4)
    assert (c[0][2], c[0][3]) != (a[0][2], a[0][3]) or not np.array_equal(c[-1][0], a[-1][0])


def test_zero_action_is_exactly_the_analytic_controller():
    env = gym.make("NaoImitation-v0")
    env.reset(seed=5, options={"take": SHORT_TAKE, "speed": 1.5})
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(2))
        steps += 1
        if terminated or truncated:
            break
    assert truncated and not terminated  # the take and the settle time ended; the robot stands
    assert info["settling"] and info["guard_events"] == 0
    # One step per control tick over the take at 1.5x, then over the 1.5 s settle time.
    assert steps == pytest.approx((read_mvnx(SHORT_TAKE).duration_s / 1.5 + 1.5) / 0.02, abs=1)
    analytic = run_episode(SHORT_TAKE, 1.5, info["sim_seed"])
    timing = ("step_ms_median", "step_ms_p99", "policy")
    assert {k: v for k, v in info["episode_metrics"].items() if k not in timing} == {
        k: v for k, v in analytic.items() if k not in timing
    }


def test_the_action_shifts_the_com_within_its_bound():
    def mean_com_x(action):
        env = gym.make("NaoImitation-v0")
        env.reset(seed=1, options={"take": ARM_TAKE, "speed": 1.0})
        xs = []
        for _ in range(100):
            env.step(action)
            xs.append(env.unwrapped.loop.truth.com_world_m[0])
        return float(np.mean(xs[50:]))

    still, forward, clipped = (mean_com_x(np.array(a)) for a in ([0, 0], [1, 0], [7, 0]))
    shift_mm = 1000 * (forward - still)
    assert 5.0 < shift_mm < 25.0  # the bound is 20 mm
    assert clipped == forward  # actions are clipped to [-1, 1]


def test_a_fall_terminates_with_the_fall_in_info():
    shove = EpisodeConfig(
        perturbations=Perturbations(push_force_n=70.0, push_interval_s=(0.6, 0.6))
    )
    env = gym.make("NaoImitation-v0", episode_config=shove)
    env.reset(seed=0, options={"take": ARM_TAKE, "speed": 1.0})
    for _ in range(150):
        _, reward, terminated, truncated, info = env.step(np.zeros(2))
        if terminated or truncated:
            break
    assert terminated and not truncated
    assert info["fell"] and info["episode_metrics"]["fell"]
    assert 0.0 < info["fall_time_s"] < 3.0
    assert info["reward_terms"]["fall"] < 0 and reward < 0


def test_renders_rgb_frames():
    script = textwrap.dedent(
        f"""
        import json
        from nao_imitation_env.evaluation.video import prefer_headless_gl
        prefer_headless_gl()
        import gymnasium as gym, numpy as np
        import nao_imitation_env.envs
        env = gym.make("NaoImitation-v0", render_mode="rgb_array")
        env.reset(seed=0, options={{"take": {str(ARM_TAKE)!r}, "speed": 1.0}})
        for _ in range(5):
            env.step(np.zeros(2))
        image = env.render()
        print(json.dumps({{"shape": list(image.shape), "std": float(image.std())}}))
        """
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=300
    )
    if result.returncode != 0:
        import os

        reason = (result.stderr.strip().splitlines() or ["no output"])[-1]
        if os.environ.get("NAO_IMITATION_SKIP_VIDEO") == "1":
            pytest.skip(f"rendering unavailable (NAO_IMITATION_SKIP_VIDEO=1): {reason}")
        pytest.fail(f"rgb_array rendering failed (needs MUJOCO_GL=egl or osmesa): {reason}")
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["shape"] == [480, 640, 3] and out["std"] > 20.0


def test_importing_the_package_registers_the_env_without_loading_mujoco():
    script = (
        "import sys, nao_imitation_env\n"
        "from gymnasium.envs.registration import registry\n"
        "spec = registry['NaoImitation-v0']\n"
        "print(spec.entry_point, 'mujoco' in sys.modules, 'pinocchio' in sys.modules)\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60, check=True
    )
    entry_point, mujoco_loaded, pinocchio_loaded = result.stdout.split()
    assert entry_point == "nao_imitation_env.envs.nao_imitation:NaoImitationEnv"
    assert (mujoco_loaded, pinocchio_loaded) == ("False", "False")


def test_info_carries_the_metrics_and_they_add_up_to_the_episode_record():
    env = gym.make("NaoImitation-v0")
    _, info = env.reset(seed=2, options={"take": ARM_TAKE, "speed": 2.0})
    assert info["take"] == "left_arm_raise" and info["speed"] == 2.0
    rng = np.random.default_rng(1)
    hand, margin, rewards = [], [], []
    while True:
        _, reward, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
        for name in ("hand_error_mm", "foot_error_mm", "joint_rmse_deg", "com_error_mm"):
            assert name in info
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        assert set(info["reward_terms"]) == {"alive", "track", "balance", "action", "fall"}
        if not info["settling"]:  # the episode's errors are the take's alone
            hand.append(info["hand_error_mm"])
        margin.append(info["zmp_margin_mm"])
        rewards.append(reward)
        if terminated or truncated:
            break
    record = info["episode_metrics"]
    assert record["take"] == "left_arm_raise" and record["seed"] == info["sim_seed"]
    assert info["limit_violations"] == record["limit_violations"] == 0
    # The episode's metrics are the aggregates of the per-tick values the env reported.
    assert record["hand_error_mm"] == pytest.approx(np.mean([h for h in hand if h is not None]))
    assert record["zmp_margin_min_mm"] == pytest.approx(min(m for m in margin if m is not None))
    assert record["ticks"] == len(rewards)


def test_default_takes_are_the_bundled_ones_plus_nao_imitation_takes(monkeypatch, real_takes):
    from nao_imitation_env.envs.nao_imitation import default_takes
    from nao_imitation_env.evaluation.takes import TakeNotFoundError, bundled_takes

    monkeypatch.delenv("NAO_IMITATION_TAKES", raising=False)
    assert default_takes() == bundled_takes() and len(bundled_takes()) >= 10
    monkeypatch.setenv("NAO_IMITATION_TAKES", str(real_takes[0].parent))
    assert default_takes() == bundled_takes() + real_takes
    monkeypatch.setenv("NAO_IMITATION_TAKES", str(PROJECT_ROOT / "no-such-folder"))
    with pytest.raises(TakeNotFoundError, match="NAO_IMITATION_TAKES.*no-such-folder"):
        default_takes()


def test_speeds_are_drawn_from_the_range_and_bad_options_are_rejected():
    env = gym.make("NaoImitation-v0", takes=[SHORT_TAKE], speed_range=(1.5, 3.0))
    speeds = [env.reset(seed=s)[1]["speed"] for s in range(8)]
    assert all(1.5 <= v <= 3.0 for v in speeds) and len(set(speeds)) == 8
    with pytest.raises(ValueError, match="speed 5"):
        env.reset(options={"speed": 5.0})
    with pytest.raises(Exception, match="no such take"):
        env.reset(options={"take": PROJECT_ROOT / "missing.mvnx"})
    with pytest.raises(ValueError, match="speed_range"):
        gym.make("NaoImitation-v0", speed_range=(0.1, 2.0))
    with pytest.raises(ValueError, match="unknown terms \\['tracking'\\]"):
        gym.make("NaoImitation-v0", reward_weights={"tracking": 1.0})


def test_reward_weights_scale_their_terms():
    options = {"take": ARM_TAKE, "speed": 1.0}
    plain = gym.make("NaoImitation-v0")
    heavy = gym.make("NaoImitation-v0", reward_weights={"track": 2.0, "action": 0.0})
    plain.reset(seed=0, options=options)
    heavy.reset(seed=0, options=options)
    for _ in range(30):
        _, _, _, _, a = plain.step(np.array([0.5, -0.5]))
        _, _, _, _, b = heavy.step(np.array([0.5, -0.5]))
    assert a["reward_terms"]["track"] > 0
    assert b["reward_terms"]["track"] == pytest.approx(4 * a["reward_terms"]["track"])
    assert a["reward_terms"]["action"] == pytest.approx(-0.1 * 0.5)  # w * ||(0.5, -0.5)||^2
    assert b["reward_terms"]["action"] == 0


def test_take_weights_set_how_often_each_take_is_drawn():
    takes = [SHORT_TAKE, ARM_TAKE]
    only_arm = gym.make("NaoImitation-v0", takes=takes, take_weights=[0.0, 2.0])
    drawn = {only_arm.reset(seed=s)[1]["take"] for s in range(4)}
    assert drawn == {"left_arm_raise"}
    # Without weights the draw is the uniform one of before (both takes within a few seeds).
    uniform = gym.make("NaoImitation-v0", takes=takes)
    assert {uniform.reset(seed=s)[1]["take"] for s in range(6)} == {
        "weight_shift_left",
        "left_arm_raise",
    }
    with pytest.raises(ValueError, match="expected 2 weights"):
        gym.make("NaoImitation-v0", takes=takes, take_weights=[1.0])
    with pytest.raises(ValueError, match="not all 0"):
        gym.make("NaoImitation-v0", takes=takes, take_weights=[0.0, 0.0])
    with pytest.raises(ValueError, match="not all 0"):
        gym.make("NaoImitation-v0", takes=takes, take_weights=[1.0, float("nan")])
