"""A trained residual policy as plain arrays, and its forward pass in numpy.

``policy.npz`` (read with ``np.load(..., allow_pickle=False)``: nothing is unpickled) holds:

=================  ==========  =================================================================
array              shape       meaning
=================  ==========  =================================================================
``layout``         ()          str: the observation layout (``OBSERVATION_LAYOUT``)
``activation``     ()          str: ``tanh`` or ``relu``, after every hidden layer
``squash``         ()          str: ``clip`` (Gaussian mean, clipped to [-1, 1]; PPO, A2C) or
                               ``tanh`` (SAC's squashed mean)
``obs_mean``       (75,)       observation normalisation: ``x = clip((o - mean) / std, +-clip)``
``obs_std``        (75,)       (mean 0, std 1 and clip inf when the policy had none)
``obs_clip``       ()          float
``w0, b0, ...``    (h, n), h   the layers, ``y = W x + b``; the last one gives the 2 actions
``action_scale``   (2,)        m per unit action: the residual CoM offset is ``a * action_scale``
=================  ==========  =================================================================

The action is ``a = squash(W_k act(... act(W_0 x + b_0) ...) + b_k)``, as SB3's deterministic
``predict``. ``policy.json`` beside it is the card summary (layout, sizes, activation, where the
weights came from); the forward pass needs only the npz.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nao_imitation_env.files import write_npz_atomically, write_text_atomically
from nao_imitation_env.policy.errors import PolicyError
from nao_imitation_env.policy.normalization import ObsNormalization
from nao_imitation_env.policy.observation import OBS_SIZE, OBSERVATION_LAYOUT

ACTION_SIZE = 2
ACTIVATIONS = ("tanh", "relu")
SQUASHES = ("clip", "tanh")
POLICY_NPZ = "policy.npz"
POLICY_JSON = "policy.json"


class MlpPolicy:
    """The numpy forward pass of a policy file (see the module docstring).

    Build it with :meth:`load` (a file) or directly from checked arrays."""

    def __init__(self, arrays: dict[str, np.ndarray], name: str = "policy") -> None:
        self.name = name
        _check(arrays, name)
        self.activation = str(arrays["activation"])
        self.squash = str(arrays["squash"])
        self.normalization = ObsNormalization(
            arrays["obs_mean"].astype(np.float64),
            arrays["obs_std"].astype(np.float64),
            float(arrays["obs_clip"]),
        )
        self.action_scale = arrays["action_scale"].astype(np.float64)
        self.layers = [
            (arrays[f"w{k}"].astype(np.float64), arrays[f"b{k}"].astype(np.float64))
            for k in range(_n_layers(arrays))
        ]

    @classmethod
    def random(
        cls, hidden: tuple[int, ...] = (64, 64), seed: int = 0, action_scale_m: float = 0.02
    ) -> MlpPolicy:
        """A policy of this layout with random weights (tanh layers, clipped output, weights
        ``N(0, 1 / fan_in)``, no normalisation): what a trained policy costs per tick, and a
        valid file for tests of the loading and running paths."""
        rng = np.random.default_rng(seed)
        sizes = (OBS_SIZE, *hidden, ACTION_SIZE)
        arrays = _plain_arrays(action_scale_m)
        for k, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            arrays[f"w{k}"] = rng.normal(0.0, 1.0 / np.sqrt(n_in), (n_out, n_in))
            arrays[f"b{k}"] = np.zeros(n_out)
        return cls(arrays, "random " + "-".join(str(h) for h in hidden))

    @classmethod
    def constant(cls, action: Sequence[float], action_scale_m: float = 0.02) -> MlpPolicy:
        """A policy whose action is ``action`` (2,) in [-1, 1] whatever it observes (zero
        weights, the output bias ``action``): a fixed residual, such as a constant lean,
        evaluated and deployed through the same path as a trained policy, as its baseline."""
        a = np.asarray(action, dtype=float)
        if a.shape != (ACTION_SIZE,) or not np.all(np.abs(a) <= 1.0):
            raise PolicyError(f"a constant policy's action must be {ACTION_SIZE} values in [-1, 1]")
        arrays = _plain_arrays(action_scale_m) | {
            "w0": np.zeros((1, OBS_SIZE)),
            "b0": np.zeros(1),
            "w1": np.zeros((ACTION_SIZE, 1)),
            "b1": a,
        }
        return cls(arrays, "constant " + ",".join(f"{v:g}" for v in a))

    @classmethod
    def load(cls, path: str | os.PathLike, data: bytes | None = None) -> MlpPolicy:
        """Read ``policy.npz`` (or the folder holding it); :class:`PolicyError` if it is not a
        valid policy for this observation layout. ``data``: the file's bytes, read elsewhere (a
        cluster worker that cannot see ``path``); ``path`` then only names the policy."""
        path = Path(path)
        if data is None:
            if path.is_dir():
                path = path / POLICY_NPZ
            if not path.is_file():
                raise PolicyError(f"{path}: no such policy file")
        source = path if data is None else io.BytesIO(data)
        try:
            with np.load(source, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise PolicyError(f"{path}: not a policy.npz ({exc})") from exc
        return cls(arrays, str(path))

    def action(self, obs: np.ndarray) -> np.ndarray:
        """(2,) action in [-1, 1] for one (75,) observation."""
        x = self.normalization.apply(np.asarray(obs, dtype=np.float64).reshape(OBS_SIZE))
        last = len(self.layers) - 1
        for k, (w, b) in enumerate(self.layers):
            x = w @ x + b
            if k < last:
                x = np.tanh(x) if self.activation == "tanh" else np.maximum(x, 0.0)
        return np.tanh(x) if self.squash == "tanh" else np.clip(x, -1.0, 1.0)

    def residual_com_m(self, obs: np.ndarray) -> np.ndarray:
        """(2,) residual CoM offset, support frame, m."""
        return self.action(obs) * self.action_scale

    def card(self) -> dict[str, Any]:
        """The summary ``policy.json`` carries (sizes and settings of this file)."""
        return {
            "format": "nao_imitation policy.npz",
            "layout": OBSERVATION_LAYOUT,
            "observation_size": OBS_SIZE,
            "action_size": ACTION_SIZE,
            "hidden_sizes": [int(w.shape[0]) for w, _ in self.layers[:-1]],
            "activation": self.activation,
            "squash": self.squash,
            "action_scale_m": [float(v) for v in self.action_scale],
            "observation_normalised": not self.normalization.is_identity,
        }

    def save(self, folder: str | os.PathLike, extra_card: dict[str, Any] | None = None) -> Path:
        """Write ``policy.npz`` and ``policy.json`` into ``folder``; returns the npz path."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, np.ndarray] = {
            "layout": np.array(OBSERVATION_LAYOUT),
            "activation": np.array(self.activation),
            "squash": np.array(self.squash),
            "obs_mean": self.normalization.mean,
            "obs_std": self.normalization.std,
            "obs_clip": np.array(self.normalization.clip),
            "action_scale": self.action_scale,
        }
        for k, (w, b) in enumerate(self.layers):
            arrays[f"w{k}"], arrays[f"b{k}"] = w, b
        npz = folder / POLICY_NPZ
        write_npz_atomically(npz, arrays)
        card = self.card() | (extra_card or {})
        write_text_atomically(folder / POLICY_JSON, json.dumps(card, indent=2) + "\n")
        return npz


def _plain_arrays(action_scale_m: float) -> dict[str, np.ndarray]:
    """The non-weight arrays of a policy of this layout: tanh layers, clipped output, no
    observation normalisation."""
    return {
        "layout": np.array(OBSERVATION_LAYOUT),
        "activation": np.array("tanh"),
        "squash": np.array("clip"),
        "obs_mean": np.zeros(OBS_SIZE),
        "obs_std": np.ones(OBS_SIZE),
        "obs_clip": np.array(np.inf),
        "action_scale": np.full(ACTION_SIZE, action_scale_m),
    }


def _n_layers(arrays: dict[str, np.ndarray]) -> int:
    n = 0
    while f"w{n}" in arrays:
        n += 1
    return n


def _text(arrays: dict[str, np.ndarray], key: str, where: str) -> str:
    value = arrays[key]
    if value.shape != () or value.dtype.kind != "U":
        raise PolicyError(f"{where}: {key} must be a string, got {value.dtype} {value.shape}")
    return str(value)


def _check(arrays: dict[str, np.ndarray], where: str) -> None:
    """:class:`PolicyError` naming the first thing that makes ``arrays`` not a valid policy."""
    required = ("layout", "activation", "squash", "obs_mean", "obs_std", "obs_clip")
    missing = [k for k in (*required, "action_scale", "w0", "b0") if k not in arrays]
    if missing:
        raise PolicyError(f"{where}: missing arrays {', '.join(missing)}")
    layout = _text(arrays, "layout", where)
    if layout != OBSERVATION_LAYOUT:
        raise PolicyError(
            f"{where}: trained for observation layout {layout!r}, this is {OBSERVATION_LAYOUT!r}"
        )
    activation = _text(arrays, "activation", where)
    if activation not in ACTIVATIONS:
        raise PolicyError(f"{where}: activation {activation!r}, expected one of {ACTIVATIONS}")
    squash = _text(arrays, "squash", where)
    if squash not in SQUASHES:
        raise PolicyError(f"{where}: squash {squash!r}, expected one of {SQUASHES}")
    n = _n_layers(arrays)
    names = ["obs_mean", "obs_std", "obs_clip", "action_scale"]
    names += [f"{p}{k}" for k in range(n) for p in ("w", "b")]
    for name in names:
        if name not in arrays:
            raise PolicyError(f"{where}: missing array {name}")
        value = arrays[name]
        if value.dtype.kind not in "fi":
            raise PolicyError(f"{where}: {name} is not numeric ({value.dtype})")
        if not np.all(np.isfinite(value)) and name != "obs_clip":
            raise PolicyError(f"{where}: {name} has NaN or infinite entries")
    for name, shape in (("obs_mean", (OBS_SIZE,)), ("obs_std", (OBS_SIZE,))):
        if arrays[name].shape != shape:
            raise PolicyError(
                f"{where}: {name} has shape {arrays[name].shape}, this observation is {shape}"
            )
    if np.any(arrays["obs_std"] <= 0):
        raise PolicyError(f"{where}: obs_std must be > 0")
    clip = arrays["obs_clip"]
    if clip.shape != () or np.isnan(clip) or clip <= 0:
        raise PolicyError(f"{where}: obs_clip must be a number > 0")
    if arrays["action_scale"].shape != (ACTION_SIZE,):
        raise PolicyError(f"{where}: action_scale must have shape ({ACTION_SIZE},)")
    size = OBS_SIZE
    for k in range(n):
        w, b = arrays[f"w{k}"], arrays[f"b{k}"]
        if w.ndim != 2 or w.shape[1] != size or b.shape != (w.shape[0],):
            raise PolicyError(
                f"{where}: layer {k} has weights {w.shape} and bias {b.shape}, expected "
                f"(h, {size}) and (h,)"
            )
        size = w.shape[0]
    if size != ACTION_SIZE:
        raise PolicyError(f"{where}: the last layer gives {size} outputs, expected {ACTION_SIZE}")
