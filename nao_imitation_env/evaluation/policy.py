"""Trained residual policies as :data:`~.episode.ResidualPolicy` callables on a ClosedLoop.

A policy file is a ``policy.npz`` (numpy forward pass, no torch) or an SB3 ``.zip`` trained on
``NaoImitation-v0`` (:mod:`nao_imitation_env.policy.runner`); at every tick it sees the
environment's observation of the running loop (:func:`observe_loop`) and its action becomes the
residual CoM offset exactly as in the environment, so evaluation replays what training
optimised.
"""

from __future__ import annotations

import os

import numpy as np

from nao_imitation_env.policy.errors import PolicyError
from nao_imitation_env.policy.observation import ComPreview, Observer
from nao_imitation_env.policy.runner import ResidualRunner, load_runner

__all__ = ["LoopPolicy", "PolicyError", "load_policy", "observe_loop", "residual_bound_m"]


def residual_bound_m(loop) -> float:
    """The per-axis bound (m) that an action of 1 maps to in this loop's controller."""
    return float(loop.controller.config.balance.residual_bound_m)


def loop_preview_m(loop, preview: ComPreview | None) -> np.ndarray | None:
    """The human CoM preview at a ClosedLoop's current take time (None before the take)."""
    if preview is None or loop.source is None:
        return None
    return preview.at(loop.source.take_time(loop.sim.time_s))


def observe_loop(observer: Observer, loop, preview: ComPreview | None) -> np.ndarray:
    """The observation of a :class:`~.episode.ClosedLoop` at its current tick."""
    preview_m = loop_preview_m(loop, preview)
    return observer.observe(loop.state, loop.controller.last, loop.speed, preview_m)


class LoopPolicy:
    """A :class:`ResidualRunner` fed from a running ClosedLoop (one episode after another)."""

    def __init__(self, runner: ResidualRunner) -> None:
        self.runner = runner
        self.name = runner.name
        self._loop = None
        self._preview: ComPreview | None = None

    def __call__(self, loop) -> np.ndarray:
        runner = self.runner
        if loop is not self._loop:  # a new episode
            self._loop = loop
            runner.observer.control_period_s = loop.sim.control_period_s
            runner.reset()
            self._preview = ComPreview(loop.take)
        preview_m = loop_preview_m(loop, self._preview)
        return runner.step(loop.state, loop.controller.last, loop.speed, preview_m)


def load_policy(
    path: str | os.PathLike, data: bytes | None = None, residual_bound: float = 0.02
) -> LoopPolicy:
    """Load ``policy.npz``, a policy folder or an SB3 .zip; :class:`PolicyError` says what is
    wrong. ``data``: the policy file's bytes, read elsewhere (a cluster worker that cannot see
    ``path``); ``path`` then only names the policy."""
    return LoopPolicy(load_runner(path, 0.02, residual_bound, data))
