"""Train a residual balance policy on ``NaoImitation-v0`` with Stable-Baselines3.

The policy learns the bounded CoM offset (x, y) that the environment adds to the analytic
balance filter's reference (see :mod:`nao_imitation_env.envs.nao_imitation`). Run from the
project root, with the ``train`` extra installed::

    python train/train_residual.py --name ppo_fast --timesteps 50000 --speeds 1.5,3

Defaults come from ``train/configs/residual_ppo.json`` (``--config`` another file); flags
override them. Writes, under ``--out`` (default ``runs/<name>``):

- ``model.zip``: the final policy (loadable by ``nao-imitate evaluate --policy``);
- ``checkpoints/<name>_<steps>_steps/`` every ``checkpoint_every`` steps: a policy folder as
  below (``model.zip``, its normalisation, ``policy.npz``), for ``evaluate --policy``;
- ``tb/``: TensorBoard logs (``tensorboard --logdir runs``);
- ``policy.npz`` + ``policy.json``: the same policy for the numpy forward pass (no torch);
- ``training.json``: what the model card needs: algorithm, hyperparameters, takes (file stems),
  speeds, seed, steps, wall time, library versions.

With ``"normalize": true`` (the config's default) the environments run behind SB3's
``VecNormalize``: observations and rewards normalised by running statistics, whose
observation part is saved as ``obs_normalization.npz`` beside ``model.zip`` and goes into
``policy.npz``. Without it the CoM and CoP entries (cm, in m) reach the network a hundred
times smaller than the joint velocities.

Config keys besides the flags' and the algorithm's hyperparameters: ``reward_weights``
(the environment's, by term), ``take_weights`` (``{file stem: weight}``, the others weigh 1: how
often each training take is drawn), ``action_bias_init`` (PPO: the fresh policy's mean
action, so training starts from that constant residual instead of from zero) and
``learn_action_dims`` (PPO: the action indices it learns, for example ``[0]`` for x only;
the others stay at their starting value).

Environments run in worker processes when there is more than one (default: one per core), else
in-process. The workers are :class:`~nao_imitation_env.envs.subproc.PrefetchingSubprocVecEnv`'s:
SB3's ``SubprocVecEnv`` whose workers build each next episode while they wait, so that one
environment's reset does not hold the others up (the same episodes). Everything is seeded from
``--seed`` (environment draws and network initialisation); SB3 on CPU with one environment
repeats a run exactly, more workers repeat it up to the order of floating-point reductions.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
DEFAULT_CONFIG = HERE / "configs" / "residual_ppo.json"


def parse_speeds(text: str) -> tuple[float, float]:
    """``"1.5,3"`` -> (1.5, 3.0); one number means a fixed speed."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speeds {text!r}: expected MIN,MAX") from None
    if len(values) == 1:
        values *= 2
    if len(values) != 2 or values[0] > values[1]:
        raise argparse.ArgumentTypeError(f"--speeds {text!r}: expected MIN,MAX with MIN <= MAX")
    return values[0], values[1]


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="JSON defaults")
    p.add_argument("--name", default=None, help="run name (default: <algo>_seed<seed>)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<name>)")
    p.add_argument("--algo", choices=("ppo", "sac"), default=None)
    p.add_argument("--timesteps", type=int, default=None, help="environment steps in total")
    p.add_argument("--n-envs", type=int, default=None, help="parallel envs (0: one per core)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--speeds", type=parse_speeds, default=None, help="MIN,MAX playback speed")
    p.add_argument(
        "--takes", nargs="+", default=None, help="MVNX files/folders (default: env default)"
    )
    p.add_argument("--world", choices=("nominal", "robot"), default=None, help="simulated world")
    p.add_argument("--checkpoint-every", type=int, default=None, help="steps between saves")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def load_config(args: argparse.Namespace) -> dict[str, Any]:
    """The config file with the flags given on the command line applied over it."""
    try:
        config = json.loads(Path(args.config).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise SystemExit(f"train_residual: cannot read config {args.config}: {exc}") from None
    config.pop("_comment", None)
    for key in ("algo", "timesteps", "n_envs", "seed", "takes", "checkpoint_every", "world"):
        value = getattr(args, key)
        if value is not None:
            config[key] = value
    if args.speeds is not None:
        config["speeds"] = list(args.speeds)
    if not config.get("n_envs"):
        config["n_envs"] = max(1, os.cpu_count() or 1)
    config["name"] = args.name or f"{config['algo']}_seed{config['seed']}"
    return config


def make_env_fn(
    takes: list[str] | None,
    speeds: tuple[float, float],
    rank: int,
    seed: int,
    world: str,
    reward_weights: dict[str, float] | None = None,
    take_weights: list[float] | None = None,
):
    """A picklable factory of one monitored environment (for SubprocVecEnv workers)."""

    def make():
        import gymnasium as gym
        from stable_baselines3.common.monitor import Monitor

        from nao_imitation_env.envs import ENV_ID  # importing it registers the environment

        env = gym.make(
            ENV_ID,
            takes=takes or None,
            speed_range=speeds,
            world=world,
            reward_weights=reward_weights,
            take_weights=take_weights,
        )
        env.action_space.seed(seed + rank)  # reset seeds come from VecEnv.seed(seed) in SB3
        return Monitor(env, info_keywords=("take", "speed"))

    return make


def weights_per_take(takes: list[str], by_stem: dict[str, float] | None):
    """The environment's ``take_weights`` for ``takes`` (files or their stems, in the
    environment's order) from the config's ``{file stem: weight}`` (takes not named weigh 1);
    None when the config has none. A stem that names no take is an error."""
    if not by_stem:
        return None
    stems = [Path(p).stem for p in takes]
    unknown = sorted(set(by_stem) - set(stems))
    if unknown:
        raise SystemExit(f"train_residual: take_weights names no training take: {unknown}")
    return [float(by_stem.get(stem, 1.0)) for stem in stems]


def save_policy_folder(model, folder: Path, card: dict[str, Any]) -> Path:
    """Write a policy folder: ``model.zip``, ``obs_normalization.npz`` (when the environments
    are normalised) and the numpy ``policy.npz`` + ``policy.json``; returns the zip's path.
    Each file runs with ``--policy`` on its own, the zip with the normalisation beside it."""
    from nao_imitation_env.policy.export import export_sb3
    from nao_imitation_env.policy.normalization import ObsNormalization

    folder.mkdir(parents=True, exist_ok=True)
    model_path = folder / "model.zip"
    tb_dir, model.tensorboard_log = model.tensorboard_log, None  # no machine paths in the file
    try:
        model.save(str(model_path))
    finally:
        model.tensorboard_log = tb_dir
    normalization = ObsNormalization.of_vec_normalize(model.get_env())
    if not normalization.is_identity:
        normalization.save(folder)  # for model.zip; policy.npz carries it itself
    card = card | {"num_timesteps": int(model.num_timesteps)}
    export_sb3(model, folder, card=card, normalization=normalization)
    return model_path


class PolicyCheckpoints:
    """SB3 callback factory: every ``every`` calls (``every * n_envs`` steps) a policy folder
    ``<folder>/<name>_<steps>_steps/`` (:func:`save_policy_folder`), so a checkpoint of a
    normalised run carries its normalisation and can be evaluated like the final policy."""

    @staticmethod
    def create(every: int, folder: Path, name: str, card: dict[str, Any]):
        from stable_baselines3.common.callbacks import BaseCallback

        class _Save(BaseCallback):
            def _on_step(self) -> bool:
                if self.n_calls % every == 0:
                    steps = self.num_timesteps
                    save_policy_folder(self.model, folder / f"{name}_{steps}_steps", card)
                return True

        return _Save()


class TqdmProgress:
    """SB3 callback factory: a tqdm bar over the environment steps (tqdm is a core dependency;
    SB3's own bar needs ``rich``)."""

    @staticmethod
    def create(total: int):
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm import tqdm

        class _Bar(BaseCallback):
            def _on_training_start(self) -> None:
                self.bar = tqdm(total=total, unit="step", desc="training", smoothing=0.05)

            def _on_step(self) -> bool:
                # SB3 stops at a whole rollout past the total: keep the bar at most full.
                self.bar.update(min(self.training_env.num_envs, total - self.bar.n))
                return True

            def _on_training_end(self) -> None:
                self.bar.close()

        return _Bar()


def build_model(config: dict[str, Any], env, tb_dir: Path):
    import stable_baselines3 as sb3

    algo = config["algo"]
    params = dict(config.get(algo, {}))
    cls = {"ppo": sb3.PPO, "sac": sb3.SAC}[algo]
    return cls(
        "MlpPolicy",
        env,
        seed=config["seed"],
        tensorboard_log=str(tb_dir),
        device="cpu",
        verbose=0,
        **params,
    )


def start_from_action(model, action: list[float]) -> None:
    """Set a fresh PPO policy's output bias so that its mean action is ``action`` (2,) at the
    start: the last layer is initialised near zero, so the mean is then ``action`` for every
    observation. Training starts from that constant residual (a prior, for example a lean that
    is known to keep soft robots up) instead of from the analytic controller."""
    import torch

    if type(model).__name__ != "PPO":
        raise SystemExit("train_residual: action_bias_init is for PPO (a Gaussian mean) only")
    bias = torch.as_tensor(action, dtype=torch.float32)
    net = model.policy.action_net
    if bias.shape != net.bias.shape or not bool(torch.all(bias.abs() <= 1.0)):
        raise SystemExit(f"train_residual: action_bias_init {action} is not 2 values in [-1, 1]")
    with torch.no_grad():
        net.bias.copy_(bias)


#: log std of an action dimension that is held: 0.0025 of the bound, 0.05 mm at 20 mm.
HELD_LOG_STD = -6.0


def hold_action_dims(model, learned: list[int]) -> None:
    """Let PPO learn only the action dimensions in ``learned``; hold the others at the output
    bias they start with (0, or ``action_bias_init``'s value) for every observation.

    A held dimension's row of the last layer is zeroed and its exploration std set to
    ``exp(HELD_LOG_STD)``; gradient hooks zero their gradients, so Adam never moves them (its
    step is ``m / (sqrt(v) + eps)`` with ``m = v = 0``). The policy keeps the v0 layout: the
    exported ``policy.npz`` outputs the held value exactly."""
    import torch

    if type(model).__name__ != "PPO":
        raise SystemExit("train_residual: learn_action_dims is for PPO (a Gaussian mean) only")
    net, log_std = model.policy.action_net, model.policy.log_std
    n = net.bias.shape[0]
    if not learned or any(not isinstance(i, int) or not 0 <= i < n for i in learned):
        raise SystemExit(
            f"train_residual: learn_action_dims {learned} must be indices of the {n} actions"
        )
    keep = torch.zeros(n)
    keep[list(learned)] = 1.0
    with torch.no_grad():
        net.weight.mul_(keep[:, None])
        log_std.copy_(torch.where(keep > 0, log_std, torch.full_like(log_std, HELD_LOG_STD)))
    net.weight.register_hook(lambda g: g * keep[:, None])
    net.bias.register_hook(lambda g: g * keep)
    log_std.register_hook(lambda g: g * keep)


def train(config: dict[str, Any], out: Path, progress: bool = True) -> Path:
    """Train per ``config``; returns the path of the final ``model.zip``."""
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from nao_imitation_env.envs import ENV_ID
    from nao_imitation_env.envs.nao_imitation import default_takes
    from nao_imitation_env.envs.subproc import PrefetchingSubprocVecEnv
    from nao_imitation_env.evaluation.takes import resolve_takes
    from nao_imitation_env.policy.export import CARD_KEYS

    takes = [str(p) for p in resolve_takes(config["takes"])] if config["takes"] else None
    speeds = tuple(float(v) for v in config["speeds"])
    n_envs, seed = int(config["n_envs"]), int(config["seed"])
    torch.set_num_threads(1)  # the workers use the cores; torch threads would fight them
    world = config.get("world", "nominal")
    weights = config.get("reward_weights") or None
    take_stems = [Path(p).stem for p in (takes or [str(p) for p in default_takes()])]
    take_weights = weights_per_take(take_stems, config.get("take_weights"))
    fns = [
        make_env_fn(takes, speeds, rank, seed, world, weights, take_weights)
        for rank in range(n_envs)
    ]
    env = PrefetchingSubprocVecEnv(fns) if n_envs > 1 else DummyVecEnv(fns)
    if config.get("normalize", False):
        gamma = float(config.get(config["algo"], {}).get("gamma", 0.99))
        env = VecNormalize(env, norm_obs=True, norm_reward=True, clip_obs=10.0, gamma=gamma)
    out.mkdir(parents=True, exist_ok=True)
    model = build_model(config, env, out / "tb")
    if config.get("action_bias_init") is not None:
        start_from_action(model, config["action_bias_init"])
    if config.get("learn_action_dims") is not None:
        hold_action_dims(model, config["learn_action_dims"])
    run = {**config, "env_id": ENV_ID, "takes": take_stems}
    card = {k: run[k] for k in CARD_KEYS if k in run}
    every = max(1, int(config["checkpoint_every"]) // n_envs)
    callbacks = [PolicyCheckpoints.create(every, out / "checkpoints", config["name"], card)]
    if progress:
        callbacks.append(TqdmProgress.create(int(config["timesteps"])))
    t0 = time.perf_counter()
    try:
        model.learn(
            int(config["timesteps"]), callback=CallbackList(callbacks), tb_log_name=config["name"]
        )
    finally:
        env.close()
    wall_s = time.perf_counter() - t0
    record = {
        **run,
        "num_timesteps": int(model.num_timesteps),
        "wall_time_s": round(wall_s, 1),
        "steps_per_s": round(model.num_timesteps / wall_s, 1),
        "versions": {
            "python": platform.python_version(),
            "stable_baselines3": sb3.__version__,
            "torch": torch.__version__,
        },
    }
    (out / "training.json").write_text(json.dumps(record, indent=2) + "\n")
    model_path = save_policy_folder(model, out, card)
    return model_path


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    config = load_config(args)
    out = args.out or Path("runs") / config["name"]
    try:
        import stable_baselines3  # noqa: F401
    except ImportError as exc:
        print(f"train_residual: {exc}; install the train extra", file=sys.stderr)
        return 1
    from nao_imitation_env.errors import NaoImitationError

    try:
        path = train(config, out, progress=not args.no_progress)
    except NaoImitationError as exc:  # a bad take list, a bad NAO_IMITATION_TAKES
        print(f"train_residual: {exc}", file=sys.stderr)
        return 1
    print(f"saved {path} ({config['timesteps']} steps, {config['n_envs']} envs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
