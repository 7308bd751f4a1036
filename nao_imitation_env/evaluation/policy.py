"""Trained residual policies (Stable-Baselines3) as :data:`~.episode.ResidualPolicy` callables.

A policy file is an SB3 ``.zip`` trained on the ``NaoImitation-v0`` environment; at every tick
it sees the environment's observation of the running loop and its action becomes the residual
CoM offset exactly as in the environment, so evaluation replays what training optimised.
Stable-Baselines3 (and torch) come with the ``train`` extra and are imported only here.
"""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from nao_imitation_env.errors import NaoImitationError

#: SB3 algorithms tried, in order, to load a policy file (the file does not name its class).
ALGORITHMS: tuple[str, ...] = ("PPO", "SAC", "TD3", "A2C", "DDPG")


class PolicyError(NaoImitationError):
    """A policy cannot be loaded (missing file, missing ``train`` extra, not an SB3 policy)."""


class SB3ResidualPolicy:
    """Calls an SB3 model on the environment's observation of a :class:`ClosedLoop`."""

    def __init__(self, model: Any, name: str) -> None:
        from nao_imitation_env.envs.observation import Observer

        self.model = model
        self.name = name
        self._observer = Observer()
        self._loop = None

    def __call__(self, loop) -> np.ndarray:
        from nao_imitation_env.envs.observation import residual_bound_m, residual_from_action

        if loop is not self._loop:  # a new episode
            self._loop = loop
            self._observer.reset()
        action, _ = self.model.predict(self._observer(loop), deterministic=True)
        return residual_from_action(action, residual_bound_m(loop))


def load_policy(path: str | os.PathLike, data: bytes | None = None) -> SB3ResidualPolicy:
    """Load an SB3 policy file; :class:`PolicyError` says what is wrong.

    ``data``: the file's bytes, read elsewhere (a cluster worker that cannot see ``path``);
    ``path`` then only names the policy."""
    path = Path(path)
    if data is None and not path.is_file():
        raise PolicyError(f"{path}: no such policy file")
    try:
        import stable_baselines3 as sb3
    except ImportError as exc:
        raise PolicyError(
            f"--policy {path} needs Stable-Baselines3 and torch ({exc}); install the train "
            "extra: pip install 'nao-imitation[train]'"
        ) from exc
    errors = []
    for algorithm in ALGORITHMS:
        try:
            source = str(path) if data is None else io.BytesIO(data)
            model = getattr(sb3, algorithm).load(source, device="cpu")
        except Exception as exc:  # SB3 raises various errors for a mismatching class
            errors.append(f"{algorithm}: {type(exc).__name__}")
            continue
        return SB3ResidualPolicy(model, str(path))
    raise PolicyError(f"{path}: not a Stable-Baselines3 policy ({'; '.join(errors)})")
