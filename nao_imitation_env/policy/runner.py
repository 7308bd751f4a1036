"""A residual policy for the running loop: an observer and a policy file as one callable.

``load_runner(path)`` reads ``policy.npz`` (or a folder holding it) with the numpy forward pass,
or an SB3 ``model.zip`` (needs the ``train`` extra) with the observation normalisation saved
beside it. Each tick, :meth:`ResidualRunner.step` turns the robot's measurements and the
controller's last step into the residual CoM offset (2,) m, support frame, for the next step.
"""

from __future__ import annotations

import io
import os
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from nao_imitation_env.control.state import RobotState
from nao_imitation_env.files import sha256_of_files
from nao_imitation_env.policy.errors import PolicyError
from nao_imitation_env.policy.mlp import POLICY_NPZ, MlpPolicy
from nao_imitation_env.policy.normalization import OBS_NORMALIZATION_NPZ, ObsNormalization
from nao_imitation_env.policy.observation import Observer, residual_from_action

#: SB3 algorithms tried, in order, to load a policy file (the file does not name its class).
ALGORITHMS: tuple[str, ...] = ("PPO", "SAC", "TD3", "A2C", "DDPG")


class ResidualRunner:
    """Observer + action function (obs -> action in [-1, 1]) + the residual per unit action.

    Args:
        act: the policy's deterministic action for one observation.
        action_scale_m: (2,) or scalar m per unit action.
        control_period_s: seconds between ticks.
        name: what reports call the policy.
    """

    def __init__(
        self,
        act: Callable[[np.ndarray], np.ndarray],
        action_scale_m: np.ndarray | float,
        control_period_s: float,
        name: str,
    ) -> None:
        self.act = act
        self.action_scale_m = np.broadcast_to(np.asarray(action_scale_m, dtype=float), (2,))
        self.observer = Observer(control_period_s)
        self.name = name

    def reset(self) -> None:
        self.observer.reset()

    def step(
        self, state: RobotState, info: Any, speed: float, preview_m: np.ndarray | None = None
    ) -> np.ndarray:
        """(2,) residual CoM offset, support frame, m, for the next controller step."""
        obs = self.observer.observe(state, info, speed, preview_m)
        action = np.clip(np.asarray(self.act(obs), dtype=float).reshape(2), -1.0, 1.0)
        return action * self.action_scale_m


def load_sb3(path: str | os.PathLike, data: bytes | None = None) -> Any:
    """An SB3 model from its .zip (or its bytes, ``data``); :class:`PolicyError` says what is
    wrong."""
    path = Path(path)
    if data is None and not path.is_file():
        raise PolicyError(f"{path}: no such policy file")
    if not zipfile.is_zipfile(path if data is None else io.BytesIO(data)):
        raise PolicyError(
            f"{path}: not a policy (a policy.npz, a folder with one, or a Stable-Baselines3 "
            ".zip): not a zip archive"
        )
    try:
        import stable_baselines3 as sb3
    except ImportError as exc:
        raise PolicyError(
            f"{path} needs Stable-Baselines3 and torch ({exc}); install the train extra "
            "(pip install 'nao-imitation[train]') or use the policy's policy.npz"
        ) from exc
    errors = []
    for algorithm in ALGORITHMS:
        try:
            source = str(path) if data is None else io.BytesIO(data)
            return getattr(sb3, algorithm).load(source, device="cpu")
        except Exception as exc:  # SB3 raises various errors for a mismatching class
            errors.append(f"{algorithm}: {type(exc).__name__}")
    raise PolicyError(f"{path}: not a Stable-Baselines3 policy ({'; '.join(errors)})")


def policy_file(path: str | os.PathLike) -> Path:
    """The file a policy path names: a folder's ``policy.npz`` (else its ``model.zip``), or the
    path itself."""
    path = Path(path)
    if path.is_dir():
        return path / POLICY_NPZ if (path / POLICY_NPZ).is_file() else path / "model.zip"
    return path


def policy_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of what a policy path's actions come from: its :func:`policy_file`, and
    beside an SB3 .zip its observation normalisation if there is one. Raises OSError."""
    file = policy_file(path)
    norm = file.with_name(OBS_NORMALIZATION_NPZ)
    return sha256_of_files(file, *([norm] if file.suffix == ".zip" and norm.is_file() else []))


def _is_npz(data: bytes) -> bool:
    """A policy.npz holds only ``.npy`` members; an SB3 .zip holds ``data`` and ``.pth`` ones."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            names = archive.namelist()
    except zipfile.BadZipFile:
        return False
    return bool(names) and all(n.endswith(".npy") for n in names)


def load_runner(
    path: str | os.PathLike,
    control_period_s: float,
    residual_bound_m: float = 0.02,
    data: bytes | None = None,
) -> ResidualRunner:
    """A runner for ``policy.npz``, a folder with one (or with a ``model.zip``), or an SB3 .zip.

    ``residual_bound_m`` scales an SB3 model's actions (a policy.npz carries its own scale).
    ``data``: the file's bytes, read elsewhere (a cluster worker that cannot see ``path``); the
    kind of policy is then told by its contents."""
    path = policy_file(path) if data is None else Path(path)
    if path.suffix == ".npz" if data is None else _is_npz(data):
        mlp = MlpPolicy.load(path, data)
        return ResidualRunner(mlp.action, mlp.action_scale, control_period_s, str(path))
    model = load_sb3(path, data)
    # Bytes come without the file beside them: the sender refuses a normalised model.zip.
    norm = ObsNormalization.beside(path) if data is None else ObsNormalization.identity()

    def act(obs: np.ndarray) -> np.ndarray:
        action, _ = model.predict(norm.apply(obs), deterministic=True)
        return action

    return ResidualRunner(act, residual_bound_m, control_period_s, str(path))


__all__ = [
    "ALGORITHMS",
    "ResidualRunner",
    "load_runner",
    "load_sb3",
    "policy_file",
    "policy_sha256",
    "residual_from_action",
]
