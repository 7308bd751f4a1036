"""``NaoImitation-v0``: learn residual balance corrections on top of the imitation controller.

One episode plays one take at one speed through the same closed loop as ``nao-imitate
evaluate`` (:class:`~nao_imitation_env.evaluation.episode.ClosedLoop`: TakeSource ->
Controller -> its safety layer -> MujocoTransport). Each environment step is one control tick
(20 ms at 50 Hz).

**Episodes.** ``reset(seed=..., options=...)`` picks a take uniformly from ``takes`` (default:
the bundled synthetic takes plus the ``*.mvnx`` in ``NAO_IMITATION_TAKES`` when set) and a
speed uniformly from ``speed_range``; ``options={"take": path, "speed": s}`` fixes either. The
simulator's own seed (start offsets, pushes, sensor noise) is drawn from the environment's
generator, so everything is deterministic under ``reset(seed=...)``. The robot settles on
``stand`` before the take starts (not part of the episode).

**Action.** ``Box(-1, 1, (2,))``: the residual CoM offset (x, y) in the support frame, times
the balance filter's ``residual_bound_m`` (2 cm). It is added to the retargeted CoM reference
before the balance filter keeps the ZMP inside the support polygon. A zero action gives exactly
the analytic controller.

**Observation.** ``Box(-OBS_BOUND, OBS_BOUND, (75,), float32)`` (values clipped to 100), see
:mod:`nao_imitation_env.envs.observation`: joint angles and velocities, gravity direction and
gyro from the IMU, the CoM and the measured CoP relative to the support polygon, the support
phase, the balance references, a 0.3 s preview of the human CoM, and the speed. Only what the
real robot measures or the controller plans; no simulator ground truth.

**Reward** per step (simulator ground truth is used here, as training runs in simulation)::

    r = w_alive
        + w_track * exp(-(e_hand / 0.05 m)^2)        e_hand: mean hand error, m
        + w_balance * clip(d_cop / 0.03 m, -1, 1)    d_cop: measured CoP to support edge, m
        - w_action * ||a||^2
        - w_fall * [fell]

with ``(w_alive, w_track, w_balance, w_action, w_fall) = (1.0, 0.5, 0.5, 0.1, 10.0)``
(``reward_weights``). Falling early forfeits the alive terms of the rest of the take.

**Termination** on a fall (DESIGN.md: torso origin below 0.20 m, tilt over 50 deg, or a body
other than the feet on the floor); **truncation** at the end of the take.

**info** per step: ``hand_error_mm``, ``com_error_mm``, ``zmp_margin_mm`` (this tick; None when
not available), ``fell``, ``fall_time_s``, ``take``, ``speed``, ``sim_seed``, ``reward_terms``;
at the last step also ``episode``: the full ``report.json`` record of the episode.

**Rendering.** ``render_mode="rgb_array"``: the robot beside a stick figure of the human
reference (MuJoCo offscreen, ``MUJOCO_GL=egl`` or ``osmesa``), 480 x 640 x 3 uint8.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from nao_imitation_env.envs.observation import (
    OBS_BOUND,
    OBS_SIZE,
    Observer,
    residual_bound_m,
    residual_from_action,
)
from nao_imitation_env.evaluation.episode import ClosedLoop, EpisodeConfig, _metric_targets
from nao_imitation_env.evaluation.metrics import fall_reason, measured_support_polygon
from nao_imitation_env.evaluation.takes import bundled_takes, resolve_takes
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.human.source import MAX_SPEED, MIN_SPEED
from nao_imitation_env.robot.model import NaoModel

DEFAULT_REWARD_WEIGHTS = {"alive": 1.0, "track": 0.5, "balance": 0.5, "action": 0.1, "fall": 10.0}


def default_takes() -> list[Path]:
    """The bundled synthetic takes plus those in ``NAO_IMITATION_TAKES`` (if set)."""
    takes = bundled_takes()
    folder = os.environ.get("NAO_IMITATION_TAKES")
    if folder and Path(folder).is_dir():
        takes += sorted(Path(folder).glob("*.mvnx"))
    return takes


class NaoImitationEnv(gym.Env):
    """See the module docstring for observation, action, reward, termination and options.

    Args:
        takes: MVNX files or folders (default :func:`default_takes`).
        speed_range: (min, max) playback speed drawn per episode, within 0.5..3.
        episode_config: simulation settings (perturbations, noise, control rate).
        reward_weights: overrides of DEFAULT_REWARD_WEIGHTS.
        render_mode: None or ``"rgb_array"``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        takes: Sequence[str | os.PathLike] | None = None,
        speed_range: tuple[float, float] = (1.0, 2.0),
        episode_config: EpisodeConfig | None = None,
        reward_weights: dict[str, float] | None = None,
        render_mode: str | None = None,
    ) -> None:
        lo, hi = (float(v) for v in speed_range)
        if not (MIN_SPEED <= lo <= hi <= MAX_SPEED):
            raise ValueError(f"speed_range must lie within [{MIN_SPEED}, {MAX_SPEED}]: {lo, hi}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.takes = resolve_takes(takes) if takes is not None else default_takes()
        if not self.takes:
            raise ValueError("no takes: bundled takes missing and none given")
        self.speed_range = (lo, hi)
        self.episode_config = episode_config or EpisodeConfig()
        self.reward_weights = DEFAULT_REWARD_WEIGHTS | (reward_weights or {})
        self.render_mode = render_mode
        self.observation_space = gym.spaces.Box(-OBS_BOUND, OBS_BOUND, (OBS_SIZE,), np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.metadata = {
            **self.metadata,
            "render_fps": round(self.episode_config.control_rate_hz),
        }
        self._nao = NaoModel.load()
        self._take_cache: dict[Path, Any] = {}
        self._observer = Observer()
        self.loop: ClosedLoop | None = None
        self._renderer = None
        self._figure = None
        self._take_path: Path | None = None
        self._sim_seed = 0

    @property
    def dt(self) -> float:
        """Simulated seconds per step: one control period (as MuJoCo environments' ``dt``)."""
        return 1.0 / self.episode_config.control_rate_hz

    # -- Gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        rng = self.np_random
        path = (
            Path(options["take"])
            if "take" in options
            else self.takes[int(rng.integers(len(self.takes)))]
        )
        if "speed" in options:
            speed = float(options["speed"])
        else:
            speed = float(rng.uniform(*self.speed_range))
        self._sim_seed = int(rng.integers(2**31 - 1))
        if self.loop is not None:
            self.loop.close()
        self._take_path = path
        self.loop = ClosedLoop(
            self._take(path), speed, self._sim_seed, nao=self._nao, config=self.episode_config
        )
        self.loop.reset()
        self._observer.reset()
        self._figure = None
        return self._observer(self.loop), self._info({})

    def step(self, action):
        loop = self.loop
        if loop is None:
            raise RuntimeError("reset() must be called before step()")
        a = np.clip(np.asarray(action, dtype=float).reshape(2), -1.0, 1.0)
        truth = loop.tick(residual_from_action(a, residual_bound_m(loop)))
        obs = self._observer(loop)
        terms = self._reward_terms(truth, a)
        reward = float(sum(terms.values()))
        terminated = bool(loop.metrics.fell)
        truncated = not terminated and loop.source.finished(loop.sim.time_s)
        info = self._info(terms)
        if terminated or truncated:
            info["episode"] = loop.result(self._take_path.stem, "env")
        return obs, reward, terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array" or self.loop is None:
            return None
        from nao_imitation_env.evaluation.video import (
            StickFigure,
            make_renderer,
            side_by_side_camera,
        )

        loop = self.loop
        if self._renderer is None:
            self._renderer = make_renderer(loop.sim.model, 640, 480)
        robot_xy = loop.truth.com_world_m[:2]
        if self._figure is None and loop.frame is not None:
            self._figure = StickFigure(loop.frame, robot_xy)
        figure_xy = self._figure.centre_xy_m() if self._figure else robot_xy + [0.0, -0.45]
        self._renderer.update_scene(loop.sim.data, camera=side_by_side_camera(robot_xy, figure_xy))
        if self._figure is not None and loop.frame is not None:
            self._figure.add_to_scene(self._renderer.scene, loop.frame)
        return self._renderer.render()

    def close(self) -> None:
        if self.loop is not None:
            self.loop.close()
            self.loop = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- internals -----------------------------------------------------------------------------
    def _take(self, path: Path):
        if path not in self._take_cache:
            self._take_cache[path] = read_mvnx(path)
        return self._take_cache[path]

    def _reward_terms(self, truth, action: np.ndarray) -> dict[str, float]:
        w = self.reward_weights
        targets = _metric_targets(self.loop.controller.last, self.loop.to_world)
        hands = targets.get("hand_targets_world_m")
        track = 0.0
        if hands is not None:
            err = float(np.mean(np.linalg.norm(truth.hand_world_m - hands, axis=1)))
            track = math.exp(-((err / 0.05) ** 2)) if math.isfinite(err) else 0.0
        balance = 0.0
        margin = self._cop_margin_m(truth)
        if margin is not None:
            balance = max(-1.0, min(1.0, margin / 0.03))
        fell = fall_reason(truth) is not None
        return {
            "alive": w["alive"],
            "track": w["track"] * track,
            "balance": w["balance"] * balance,
            "action": -w["action"] * float(action @ action),
            "fall": -w["fall"] if fell else 0.0,
        }

    @staticmethod
    def _cop_margin_m(truth) -> float | None:
        polygon = measured_support_polygon(truth)
        if polygon is None or not np.all(np.isfinite(truth.cop_world_m)):
            return None
        return float(polygon.signed_distance(truth.cop_world_m))

    def _info(self, terms: dict[str, float]) -> dict[str, Any]:
        loop = self.loop
        truth = loop.truth
        targets = _metric_targets(loop.controller.last, loop.to_world)
        hands = targets.get("hand_targets_world_m")
        com_ref = targets.get("com_ref_world_m")
        margin = self._cop_margin_m(truth)
        return {
            "hand_error_mm": None
            if hands is None
            else 1000.0 * float(np.mean(np.linalg.norm(truth.hand_world_m - hands, axis=1))),
            "com_error_mm": None
            if com_ref is None
            else 1000.0 * float(np.linalg.norm(truth.com_world_m[:2] - com_ref)),
            "zmp_margin_mm": None if margin is None else 1000.0 * margin,
            "fell": loop.metrics.fell,
            "fall_time_s": loop.metrics.fall_time_s,
            "take": self._take_path.stem,
            "speed": loop.speed,
            "sim_seed": self._sim_seed,
            "reward_terms": terms,
        }
