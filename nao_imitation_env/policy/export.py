"""An SB3 model (PPO, A2C or SAC with an MLP policy) as ``policy.npz`` + ``policy.json``.

Needs Stable-Baselines3 and torch (the ``train`` extra); what it writes needs neither. The
exported forward pass is SB3's deterministic ``predict``: for PPO and A2C the Gaussian mean of
``action_net(policy_net(obs))`` clipped to the action space [-1, 1]; for SAC the actor's
``tanh(mu(latent_pi(obs)))``. The observation normalisation the model was trained behind
(:class:`~.normalization.ObsNormalization`; for a ``model.zip``, the ``obs_normalization.npz``
beside it) goes into the file with it.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from nao_imitation_env.policy.errors import PolicyError
from nao_imitation_env.policy.mlp import MlpPolicy
from nao_imitation_env.policy.normalization import ObsNormalization
from nao_imitation_env.policy.observation import OBS_SIZE, OBSERVATION_LAYOUT


def _linear_layers(modules, where: str) -> tuple[list[tuple[np.ndarray, np.ndarray]], str]:
    """Weights of the Linear layers of a Sequential and its one activation's name."""
    import torch.nn as nn

    layers, activations = [], set()
    for module in modules:
        if isinstance(module, nn.Linear):
            w = module.weight.detach().cpu().numpy().astype(np.float64)
            b = module.bias.detach().cpu().numpy().astype(np.float64)
            layers.append((w, b))
        elif isinstance(module, nn.Tanh):
            activations.add("tanh")
        elif isinstance(module, nn.ReLU):
            activations.add("relu")
        else:
            raise PolicyError(f"{where}: cannot export a {type(module).__name__} layer")
    if len(activations) > 1:
        raise PolicyError(f"{where}: mixed activations {sorted(activations)}")
    return layers, (activations.pop() if activations else "tanh")


def sb3_to_arrays(
    model: Any, action_scale_m: np.ndarray, normalization: ObsNormalization | None = None
) -> dict:
    """The arrays of ``policy.npz`` (see :mod:`.mlp`) for an SB3 ``model`` trained behind
    ``normalization`` (None: none)."""
    import torch.nn as nn

    policy = model.policy
    where = type(model).__name__
    if getattr(model.observation_space, "shape", None) != (OBS_SIZE,):
        raise PolicyError(
            f"{where}: observation shape {model.observation_space.shape}, expected ({OBS_SIZE},)"
        )
    if hasattr(policy, "actor") and hasattr(policy.actor, "mu"):  # SAC
        hidden, activation = _linear_layers(policy.actor.latent_pi, where)
        head, _ = _linear_layers([policy.actor.mu], where)
        squash = "tanh"
    elif hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):  # PPO, A2C
        if not isinstance(policy.action_net, nn.Linear) or getattr(policy, "use_sde", False):
            raise PolicyError(f"{where}: only a Gaussian MLP policy can be exported")
        hidden, activation = _linear_layers(policy.mlp_extractor.policy_net, where)
        head, _ = _linear_layers([policy.action_net], where)
        squash = "clip"
    else:
        raise PolicyError(f"{where}: not an MLP actor-critic or SAC policy")
    norm = normalization or ObsNormalization.identity()
    arrays: dict[str, np.ndarray] = {
        "layout": np.array(OBSERVATION_LAYOUT),
        "activation": np.array(activation),
        "squash": np.array(squash),
        "obs_mean": norm.mean,
        "obs_std": norm.std,
        "obs_clip": np.array(norm.clip),
        "action_scale": np.asarray(action_scale_m, dtype=np.float64).reshape(2),
    }
    for k, (w, b) in enumerate(hidden + head):
        arrays[f"w{k}"], arrays[f"b{k}"] = w, b
    return arrays


#: The training record's keys that a policy's ``policy.json`` summary repeats (when known).
CARD_KEYS = (
    "algo",
    "env_id",
    "world",
    "takes",
    "speeds",
    "seed",
    "num_timesteps",
    "normalize",
    "action_bias_init",
    "learn_action_dims",
)


def export_sb3(
    model_or_path: Any,
    folder: str | os.PathLike,
    action_scale_m: float = 0.02,
    card: dict[str, Any] | None = None,
    normalization: ObsNormalization | None = None,
) -> Path:
    """Write ``folder/policy.npz`` and ``folder/policy.json`` for an SB3 model (or its .zip).

    ``action_scale_m`` is the residual bound per unit action the policy was trained with (the
    balance filter's ``residual_bound_m``); ``normalization`` its observation normalisation
    (default: for a .zip the one saved beside it, else none). Returns the npz path."""
    model = model_or_path
    if isinstance(model_or_path, (str, os.PathLike)):
        from nao_imitation_env.policy.runner import load_sb3

        model = load_sb3(model_or_path)
        if normalization is None:
            normalization = ObsNormalization.beside(model_or_path)
    arrays = sb3_to_arrays(model, np.full(2, float(action_scale_m)), normalization)
    mlp = MlpPolicy(arrays, name=str(folder))
    extra = {"algorithm": type(model).__name__} | (card or {})
    return mlp.save(folder, extra)
