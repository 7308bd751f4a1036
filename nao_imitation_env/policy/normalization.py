"""The observation normalisation a policy was trained with, as plain arrays.

A policy trained behind SB3's ``VecNormalize`` sees ``x = clip((o - mean) / std, +-clip)``, not
the observation ``o`` itself: joint velocities of a few rad/s and CoM offsets of a few cm
would otherwise enter its first layer at scales a hundred times apart. ``policy.npz`` carries
these arrays itself (:mod:`.mlp`); an SB3 ``model.zip`` does not, so training writes them
beside it as ``obs_normalization.npz`` (``mean``, ``std`` (75,), ``clip`` ()), read with
``allow_pickle=False`` like every policy file.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from nao_imitation_env.files import write_npz_atomically
from nao_imitation_env.policy.errors import PolicyError
from nao_imitation_env.policy.observation import OBS_SIZE

OBS_NORMALIZATION_NPZ = "obs_normalization.npz"


@dataclass(frozen=True)
class ObsNormalization:
    """``x = clip((o - mean) / std, -clip, clip)``; mean and std (75,), std > 0."""

    mean: np.ndarray
    std: np.ndarray
    clip: float

    def __post_init__(self) -> None:
        for name in ("mean", "std"):
            value = getattr(self, name)
            if np.shape(value) != (OBS_SIZE,) or not np.all(np.isfinite(value)):
                raise PolicyError(f"observation normalisation: {name} is not {OBS_SIZE} numbers")
        if not np.all(self.std > 0.0) or not self.clip > 0.0:
            raise PolicyError("observation normalisation: std and clip must be positive")

    @classmethod
    def identity(cls) -> ObsNormalization:
        """No normalisation: mean 0, std 1, no clip."""
        return cls(np.zeros(OBS_SIZE), np.ones(OBS_SIZE), float("inf"))

    @classmethod
    def of_vec_normalize(cls, vec_normalize: Any) -> ObsNormalization:
        """The statistics of an SB3 ``VecNormalize`` (identity when it does not normalise
        observations): ``std = sqrt(var + epsilon)``, as it divides."""
        if not getattr(vec_normalize, "norm_obs", False):
            return cls.identity()
        rms = vec_normalize.obs_rms
        return cls(
            np.asarray(rms.mean, dtype=np.float64),
            np.sqrt(np.asarray(rms.var, dtype=np.float64) + vec_normalize.epsilon),
            float(vec_normalize.clip_obs),
        )

    @classmethod
    def beside(cls, model_path: str | os.PathLike) -> ObsNormalization:
        """The normalisation saved next to an SB3 ``model.zip``, identity if there is none."""
        path = Path(model_path).with_name(OBS_NORMALIZATION_NPZ)
        if not path.is_file():
            return cls.identity()
        try:
            with np.load(path, allow_pickle=False) as npz:
                return cls(
                    npz["mean"].astype(np.float64),
                    npz["std"].astype(np.float64),
                    float(npz["clip"]),
                )
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise PolicyError(f"{path}: not an observation normalisation ({exc})") from exc

    def save(self, folder: str | os.PathLike) -> Path:
        """Write ``folder/obs_normalization.npz``; returns its path."""
        path = Path(folder) / OBS_NORMALIZATION_NPZ
        write_npz_atomically(
            path, {"mean": self.mean, "std": self.std, "clip": np.array(self.clip)}
        )
        return path

    @property
    def is_identity(self) -> bool:
        """Mean 0, std 1 and no clip: the observation passes unchanged."""
        unit = np.all(self.mean == 0.0) and np.all(self.std == 1.0)
        return bool(unit and self.clip == float("inf"))

    def apply(self, obs: np.ndarray) -> np.ndarray:
        """The normalised (75,) observation."""
        return np.clip((obs - self.mean) / self.std, -self.clip, self.clip)
