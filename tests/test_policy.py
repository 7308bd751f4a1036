"""Deployment-safe policies: policy.npz's numpy forward pass equals SB3's deterministic predict,
and a file that is not a policy for this observation layout is refused with a clear error."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import PPO, SAC

import nao_imitation_env  # noqa: F401  (registers NaoImitation-v0)
from nao_imitation_env.control.controller import Controller
from nao_imitation_env.evaluation.takes import bundled_takes
from nao_imitation_env.policy.errors import PolicyError
from nao_imitation_env.policy.export import export_sb3, sb3_to_arrays
from nao_imitation_env.policy.mlp import MlpPolicy
from nao_imitation_env.policy.normalization import ObsNormalization
from nao_imitation_env.policy.observation import OBS_SIZE, ComPreview, Observer
from nao_imitation_env.policy.runner import load_runner
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.transport.mujoco_sim import MujocoTransport


@pytest.fixture(scope="module")
def env():
    take = next(p for p in bundled_takes() if p.stem == "weight_shift_left")
    e = gym.make("NaoImitation-v0", takes=[take])
    yield e
    e.close()


def random_obs(n: int = 100) -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.normal(0.0, 2.0, (n, OBS_SIZE)).astype(np.float32)


@pytest.mark.parametrize(
    "algo, kwargs",
    [
        (PPO, {"net_arch": [32, 16]}),
        (PPO, {"net_arch": [24], "activation_fn": __import__("torch").nn.ReLU}),
        (SAC, {"net_arch": [32, 32]}),
    ],
)
def test_numpy_forward_pass_equals_sb3_deterministic_predict(env, tmp_path, algo, kwargs):
    model = algo("MlpPolicy", env, seed=3, device="cpu", policy_kwargs=kwargs)
    # Untrained output layers are near zero: random weights make the comparison count.
    import torch

    torch.manual_seed(0)
    with torch.no_grad():
        for p in model.policy.parameters():
            p.copy_(0.3 * torch.randn_like(p))
    npz = export_sb3(model, tmp_path / "p", action_scale_m=0.02, card={"note": "test"})
    mlp = MlpPolicy.load(tmp_path / "p")  # the folder works like the file
    obs = random_obs()
    expected = np.array([model.predict(o, deterministic=True)[0] for o in obs])
    got = np.array([mlp.action(o) for o in obs])
    np.testing.assert_allclose(got, expected, atol=1e-5)
    assert np.abs(expected).max() > 0.1  # not all zeros
    if algo is PPO:  # the Gaussian mean is clipped to the action space, as SB3 does
        assert 0 < np.mean(np.abs(expected) == 1.0) < 1
    card = __import__("json").loads((npz.parent / "policy.json").read_text())
    assert card["observation_size"] == OBS_SIZE and card["note"] == "test"
    assert card["activation"] == ("relu" if algo is SAC or "activation_fn" in kwargs else "tanh")
    # The runner turns actions into the residual CoM offset.
    runner = load_runner(npz, 0.02)
    assert runner.name == str(npz)
    np.testing.assert_allclose(runner.action_scale_m, [0.02, 0.02])


def good_arrays(env) -> dict:
    model = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    return sb3_to_arrays(model, np.full(2, 0.02))


def save(path, arrays) -> str:
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return str(path)


def test_files_that_are_not_a_valid_policy_are_refused(env, tmp_path):
    good = good_arrays(env)
    MlpPolicy(good)  # the reference is fine
    cases = {
        "layout": ({**good, "layout": np.array("nao_imitation_v1_obs80")}, "observation layout"),
        "size": ({**good, "obs_mean": np.zeros(80)}, "obs_mean has shape"),
        "w0": ({**good, "w0": good["w0"][:, :70]}, "layer 0 has weights"),
        "missing": ({k: v for k, v in good.items() if k != "b0"}, "missing arrays b0"),
        "nan": ({**good, "w1": np.full_like(good["w1"], np.nan)}, "w1 has NaN"),
        "act": ({**good, "activation": np.array("sigmoid")}, "activation 'sigmoid'"),
        "out": ({**good, "w1": good["w1"][:1], "b1": good["b1"][:1]}, "gives 1 outputs"),
    }
    for name, (arrays, message) in cases.items():
        path = save(tmp_path / f"{name}.npz", arrays)
        with pytest.raises(PolicyError, match=message):
            MlpPolicy.load(path)
    # Nothing is unpickled: an object array is refused, not loaded.
    path = save(tmp_path / "pickled.npz", {**good, "w0": np.array([object()], dtype=object)})
    with pytest.raises(PolicyError, match="pickled.npz: not a policy.npz"):
        MlpPolicy.load(path)
    (tmp_path / "text.npz").write_text("hello")
    with pytest.raises(PolicyError, match="text.npz: not a policy.npz"):
        MlpPolicy.load(tmp_path / "text.npz")
    with pytest.raises(PolicyError, match="no such policy file"):
        MlpPolicy.load(tmp_path / "absent.npz")


def test_a_model_zip_runs_behind_the_normalisation_saved_beside_it(env, tmp_path):
    model = PPO("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [8]})
    import torch

    with torch.no_grad():
        for p in model.policy.parameters():
            p.copy_(0.3 * torch.randn_like(p))
    folder = tmp_path / "p"
    folder.mkdir()
    model.save(str(folder / "model.zip"))
    rng = np.random.default_rng(2)
    norm = ObsNormalization(rng.normal(0.0, 1.0, OBS_SIZE), rng.uniform(0.01, 2.0, OBS_SIZE), 5.0)
    norm.save(folder)
    obs = random_obs(30)
    expected = np.array([model.predict(norm.apply(o), deterministic=True)[0] for o in obs])
    assert not np.allclose(expected, [model.predict(o, deterministic=True)[0] for o in obs])
    sb3 = load_runner(folder / "model.zip", 0.02).act
    mlp = MlpPolicy.load(export_sb3(folder / "model.zip", folder))  # reads it from beside
    np.testing.assert_allclose([sb3(o) for o in obs], expected, atol=1e-6)
    np.testing.assert_allclose([mlp.action(o) for o in obs], expected, atol=1e-5)
    # A cluster gets the file's bytes alone: the head refuses to send a normalised model.zip.
    from nao_imitation_env.evaluation.ray_backend import _policy_bytes

    with pytest.raises(PolicyError, match="observation normalisation; run its policy.npz"):
        _policy_bytes(str(folder / "model.zip"))
    # A broken normalisation file is refused, not ignored.
    (folder / "obs_normalization.npz").write_text("garbage")
    with pytest.raises(PolicyError, match="obs_normalization.npz: not an observation"):
        load_runner(folder / "model.zip", 0.02)
    np.savez(folder / "obs_normalization.npz", mean=norm.mean, std=-norm.std, clip=5.0)
    with pytest.raises(PolicyError, match="std and clip must be positive"):
        load_runner(folder / "model.zip", 0.02)


def test_observer_works_from_controller_and_robot_state_alone():
    """Deploy builds observations without the evaluation loop: state, step info, speed."""
    nao = NaoModel.load()
    take_path = next(p for p in bundled_takes() if p.stem == "both_arms_raise")
    from nao_imitation_env.human.mvnx import read_mvnx
    from nao_imitation_env.human.source import TakeSource

    take = read_mvnx(take_path)
    sim = MujocoTransport(nao, seed=0)
    controller = Controller(nao)
    state = sim.read_state()
    controller.reset(state)
    observer = Observer(sim.control_period_s)
    preview = ComPreview(take)
    source = TakeSource(take, 1.0, start_s=sim.time_s)
    observations = []
    for _ in range(20):
        sim.send(controller.step(source.latest(sim.time_s), state))
        sim.wait_next_tick()
        state = sim.read_state()
        t_take = source.take_time(sim.time_s)
        observations.append(observer.observe(state, controller.last, 1.0, preview.at(t_take)))
    obs = np.array(observations)
    assert obs.shape == (20, OBS_SIZE) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[-1, 0:24], state.q_rad, atol=1e-6)
    assert obs[-1, 61:64].sum() == 1.0  # one support phase
    assert obs[-1, 60] == 1.0  # the feet carry load
    assert np.all(obs[:, 74] == 1.0)
    # Without a preview (a live stream) the preview entries are zero, the rest the same.
    live = Observer(sim.control_period_s)
    live_obs = live.observe(state, controller.last, 1.0)
    assert np.all(live_obs[68:74] == 0.0)


def test_a_constant_policy_acts_the_same_whatever_it_observes(tmp_path):
    import importlib.util

    from conftest import PROJECT_ROOT

    spec = importlib.util.spec_from_file_location(
        "constant_policy", PROJECT_ROOT / "train" / "constant_policy.py"
    )
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main(["-1", "0.5", "--out", str(tmp_path / "lean")]) == 0
    policy = MlpPolicy.load(tmp_path / "lean" / "policy.npz")
    for obs in random_obs(20):
        np.testing.assert_array_equal(policy.action(obs), [-1.0, 0.5])
    runner = load_runner(tmp_path / "lean" / "policy.npz", 0.02)
    np.testing.assert_allclose(runner.act(random_obs(1)[0]), [-1.0, 0.5])
    assert script.main(["-1.5", "0", "--out", str(tmp_path / "bad")]) == 1
    assert not (tmp_path / "bad").exists()
    with pytest.raises(PolicyError, match="2 values in \\[-1, 1\\]"):
        MlpPolicy.constant([0.0, 0.0, 0.0])
