"""NaoImitation-v0 with Stable-Baselines3: its env checker, and a real PPO run whose saved policy
drives evaluation (``run_episode(..., policy=PATH)``) exactly as it acted in the environment."""

from __future__ import annotations

import warnings
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from conftest import PROJECT_ROOT
from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env

import nao_imitation_env  # noqa: F401  (registers NaoImitation-v0)
from nao_imitation_env.envs.nao_imitation import DEFAULT_REWARD_WEIGHTS
from nao_imitation_env.evaluation.episode import run_episode
from nao_imitation_env.evaluation.policy import PolicyError, load_policy
from nao_imitation_env.policy.export import export_sb3
from nao_imitation_env.policy.mlp import MlpPolicy
from nao_imitation_env.policy.normalization import ObsNormalization
from nao_imitation_env.policy.runner import load_runner, load_sb3

SHORT_TAKE = PROJECT_ROOT / "mocap" / "demo" / "weight_shift_left.mvnx"
TIMING = ("step_ms_median", "step_ms_p99", "policy")


def test_passes_stable_baselines3_env_checker():
    env = gym.make("NaoImitation-v0").unwrapped
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # SB3 reports problems as warnings: none allowed
        check_env(env, warn=True, skip_render_check=True)


def test_ppo_trains_saves_reloads_and_drives_evaluation(tmp_path):
    env = gym.make("NaoImitation-v0", takes=[SHORT_TAKE], speed_range=(1.5, 2.5))
    model = PPO(
        "MlpPolicy",
        env,
        n_steps=64,
        batch_size=32,
        n_epochs=2,
        seed=0,
        device="cpu",
        policy_kwargs={"net_arch": [32, 32]},
    )
    model.learn(256)
    assert model.num_timesteps == 256
    path = tmp_path / "residual.zip"
    model.save(path)

    policy = load_policy(path)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(policy.runner.act(obs), model.predict(obs, deterministic=True)[0])
    # Exported to policy.npz, the numpy forward pass gives SB3's actions.
    npz = export_sb3(path, tmp_path / "exported")
    mlp = MlpPolicy.load(npz)
    rng = np.random.default_rng(0)
    for obs in rng.uniform(-3.0, 3.0, (50, 75)).astype(np.float32):
        np.testing.assert_allclose(
            mlp.action(obs), model.predict(obs, deterministic=True)[0], atol=1e-5
        )

    # The loaded policy through the environment, then through evaluation: the same episode.
    obs, info = env.reset(seed=11, options={"take": SHORT_TAKE, "speed": 2.0})
    actions = []
    while True:
        action, _ = model.predict(obs, deterministic=True)
        actions.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    assert np.abs(np.asarray(actions)).max() > 1e-3  # a real residual, not the analytic loop
    in_env = info["episode_metrics"]
    evaluated = run_episode(SHORT_TAKE, 2.0, info["sim_seed"], policy=path)
    assert evaluated["policy"] == str(path)
    assert {k: v for k, v in evaluated.items() if k not in TIMING} == {
        k: v for k, v in in_env.items() if k not in TIMING
    }
    # And it is not the analytic controller's episode.
    analytic = run_episode(SHORT_TAKE, 2.0, info["sim_seed"])
    assert analytic["com_error_mm"] != evaluated["com_error_mm"]
    # The numpy policy drives the same episode (its actions equal SB3's to float32 rounding).
    numpy_run = run_episode(SHORT_TAKE, 2.0, info["sim_seed"], policy=npz)
    assert numpy_run["fell"] == evaluated["fell"]
    assert numpy_run["com_error_mm"] == pytest.approx(evaluated["com_error_mm"], abs=0.05)
    assert numpy_run["hand_error_mm"] == pytest.approx(evaluated["hand_error_mm"], abs=0.05)


def test_a_file_that_is_not_a_policy_is_a_clear_error(tmp_path):
    bad = tmp_path / "notes.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(PolicyError, match="notes.zip: not a policy .*: not a zip archive"):
        load_policy(bad)
    with zipfile.ZipFile(bad, "w") as archive:
        archive.writestr("notes.txt", "a zip, but not of a model")
    with pytest.raises(PolicyError, match="notes.zip: not a Stable-Baselines3 policy"):
        load_policy(bad)
    with pytest.raises(PolicyError, match="no such policy file"):
        load_policy(tmp_path / "missing.zip")


def test_training_entry_point_writes_model_checkpoints_logs_and_record(tmp_path):
    import importlib.util
    import json

    spec = importlib.util.spec_from_file_location(
        "train_residual", PROJECT_ROOT / "train" / "train_residual.py"
    )
    train_residual = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(train_residual)
    config = json.loads((PROJECT_ROOT / "train" / "configs" / "residual_ppo.json").read_text())
    config["ppo"].update(n_steps=64, batch_size=32, n_epochs=1)
    config_path = tmp_path / "tiny.json"
    config_path.write_text(json.dumps(config))
    out = tmp_path / "run"
    argv = ["--config", str(config_path), "--name", "tiny", "--out", str(out), "--timesteps",
            "256", "--n-envs", "2", "--seed", "7", "--speeds", "2,2.5", "--takes", str(SHORT_TAKE),
            "--checkpoint-every", "128", "--no-progress"]  # fmt: skip
    assert train_residual.main(argv) == 0
    record = json.loads((out / "training.json").read_text())
    assert record["takes"] == ["weight_shift_left"] and record["speeds"] == [2.0, 2.5]
    assert record["seed"] == 7 and record["n_envs"] == 2 and record["num_timesteps"] == 256
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "tiny_128_steps",
        "tiny_256_steps",
    ]
    for folder in (out / "checkpoints").iterdir():
        assert {"model.zip", "obs_normalization.npz", "policy.npz", "policy.json"} <= {
            p.name for p in folder.iterdir()
        }
    assert any((out / "tb").rglob("events.out.tfevents.*"))
    assert type(load_sb3(out / "model.zip")).__name__ == "PPO"
    card = json.loads((out / "policy.json").read_text())
    assert card["algo"] == "ppo" and card["world"] == "robot" and card["observation_size"] == 75
    # Trained behind VecNormalize: its observation statistics are beside model.zip and in
    # policy.npz, and both forward passes apply them.
    norm = ObsNormalization.beside(out / "model.zip")
    assert not norm.is_identity and card["observation_normalised"] and record["normalize"]
    model, mlp = load_sb3(out / "model.zip"), MlpPolicy.load(out / "policy.npz")
    np.testing.assert_array_equal(mlp.normalization.mean, norm.mean)
    obs = np.random.default_rng(0).normal(0.0, 0.05, (20, 75)).astype(np.float32)
    sb3 = load_runner(out / "model.zip", 0.02).act
    for o in obs:
        expected = model.predict(norm.apply(o), deterministic=True)[0]
        np.testing.assert_allclose(mlp.action(o), expected, atol=1e-5)
        np.testing.assert_allclose(sb3(o), expected, atol=1e-5)
    # A checkpoint runs like the final policy: its zip with the normalisation saved beside it
    # and its policy.npz act alike (SB3 checkpoints during the rollout, before its update).
    first = out / "checkpoints" / "tiny_128_steps"
    first_mlp = MlpPolicy.load(first / "policy.npz")
    first_sb3 = load_runner(first / "model.zip", 0.02)
    # Its own statistics.
    assert not np.array_equal(first_mlp.normalization.mean, mlp.normalization.mean)
    for o in obs[:5]:
        np.testing.assert_allclose(first_sb3.act(o), first_mlp.action(o), atol=1e-5)
    assert json.loads((first / "policy.json").read_text())["num_timesteps"] == 128
    # A config's reward weights reach the environments.
    make = train_residual.make_env_fn([str(SHORT_TAKE)], (2.0, 2.0), 0, 7, "robot", {"fall": 50.0})
    weighted = make()
    assert weighted.unwrapped.reward_weights == DEFAULT_REWARD_WEIGHTS | {"fall": 50.0}
    weighted.close()
    # A config's take weights, by file stem, reach the environments in the takes' order.
    takes = [str(SHORT_TAKE), str(PROJECT_ROOT / "mocap" / "demo" / "kick.mvnx")]
    assert train_residual.weights_per_take(takes, {"kick": 3.0}) == [1.0, 3.0]
    assert train_residual.weights_per_take(takes, None) is None
    with pytest.raises(SystemExit, match="names no training take: \\['squat'\\]"):
        train_residual.weights_per_take(takes, {"squat": 2.0})
    make = train_residual.make_env_fn(takes, (2.0, 2.0), 0, 7, "robot", None, [0.0, 1.0])
    kicks = make()
    assert {kicks.reset(seed=s)[1]["take"] for s in range(3)} == {"kick"}
    kicks.close()
    # A run can start from a constant residual: the fresh policy's mean action is the config's
    # action_bias_init for any observation; anything but 2 values in [-1, 1] is refused.
    small = gym.make("NaoImitation-v0", takes=[SHORT_TAKE])
    fresh = PPO("MlpPolicy", small, n_steps=64, batch_size=32, seed=0, device="cpu")
    train_residual.start_from_action(fresh, [-1.0, 0.25])
    np.testing.assert_allclose(
        fresh.predict(obs, deterministic=True)[0], [[-1.0, 0.25]] * 20, atol=0.02
    )
    with pytest.raises(SystemExit, match="not 2 values in \\[-1, 1\\]"):
        train_residual.start_from_action(fresh, [-2.0, 0.0])
    # learn_action_dims [0]: PPO learns x; y stays at its starting value through the updates.
    train_residual.hold_action_dims(fresh, [0])
    before = fresh.predict(obs, deterministic=True)[0]
    fresh.learn(128)
    after = fresh.predict(obs, deterministic=True)[0]
    assert np.all(after[:, 1] == np.float32(0.25))
    assert not np.allclose(after[:, 0], before[:, 0], atol=1e-6)
    for bad in ([], [2], [0.5]):
        with pytest.raises(SystemExit, match="must be indices of the 2 actions"):
            train_residual.hold_action_dims(fresh, bad)
    # A bad take list is one clear line and exit code 1 (the later --takes wins).
    assert train_residual.main([*argv, "--takes", str(tmp_path / "none.mvnx")]) == 1


def test_shipped_policies_fit_the_env_and_carry_a_model_card():
    import json

    folders = sorted(p.parent for p in (PROJECT_ROOT / "policies").glob("*/policy.npz"))
    index = (PROJECT_ROOT / "policies" / "README.md").read_text()
    if not folders:  # the index must say so rather than point at a policy that is not there
        assert "No policy is shipped" in index
    env = gym.make("NaoImitation-v0")
    sections = ("## Policy", "## Data", "## Speeds", "## Seed", "## Training", "## Metrics")
    for folder in folders:
        assert (folder / "model.zip").stat().st_size < 5_000_000
        model = load_sb3(folder / "model.zip")
        assert model.observation_space == env.observation_space
        assert model.action_space == env.action_space
        mlp = MlpPolicy.load(folder / "policy.npz")
        obs = env.observation_space.sample()
        norm = ObsNormalization.beside(folder / "model.zip")
        np.testing.assert_allclose(
            mlp.action(obs), model.predict(norm.apply(obs), deterministic=True)[0], atol=1e-5
        )
        card = (folder / "README.md").read_text()
        assert all(s in card for s in sections), f"{folder.name}: model card lacks a section"
        record = json.loads((folder / "training.json").read_text())
        assert {"takes", "speeds", "seed", "num_timesteps"} <= set(record)
        assert f"--speeds {record['speeds'][0]:g},{record['speeds'][1]:g}" in card
