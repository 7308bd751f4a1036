"""``NaoImitation-v0``: learn residual balance corrections on top of the imitation controller.

## Description
NAO imitates a recorded human take through the same closed loop as ``nao-imitate evaluate``
(:class:`~nao_imitation_env.evaluation.episode.ClosedLoop`: TakeSource -> Controller -> its
safety layer -> MujocoTransport). The agent does not command joints: it adds a small, bounded
offset to the CoM reference of the analytic balance filter, so that fast playback stops
falling. One environment step is one control tick (``dt`` = 20 ms at 50 Hz; physics runs at a
finer step inside it).

## Episodes
``reset(seed=..., options=...)`` draws, from the environment's generator, a take from
``takes`` (default: the bundled synthetic takes in ``mocap/demo`` plus the ``*.mvnx`` in
``NAO_IMITATION_TAKES`` when set), uniformly or in proportion to ``take_weights``, a speed
uniformly from ``speed_range`` (default 1.0 to 2.0, within 0.5 to 3) and the simulator's seed
(start offsets, pushes, sensor noise).
``options={"take": path, "speed": s}`` fixes the take or the speed (the other draws are made
all the same, so they do not shift); ``options={"settle_s": s}`` sets the settle time of this
episode. The robot holds ``stand`` for ``stand_s`` (0.5 s), then engages on the take's first
frame for ``preroll_s`` (1.5 s: the controller blends from the held pose to the retargeted one)
before the take starts; neither is part of the episode. After the take it holds the take's last
frame for ``settle_s`` (``EpisodeConfig.settle_s``, 1.5 s): those steps are part of the episode
(a fall then terminates it), the episode's errors are averaged over the take alone.
Everything is deterministic under ``reset(seed=...)``.

A reset simulates the stand and the preroll (some hundred control ticks). ``prepare_next_episode()``
builds the next episode ahead, one simulated tick per call: it makes the draws the next
``reset()`` would make, in the same order, and the ``reset()`` that follows (without a seed or
options) finishes and starts that episode, the same bit for bit as one built there. A reset with
a seed or options discards it and undoes its draws. A vectorised environment's worker calls it
while it waits for its next command (:mod:`nao_imitation_env.envs.subproc`), so that one
environment's reset does not hold the others up.

## Action space
``Box(-1, 1, (2,), float32)``; values outside are clipped.

===  ==========================================  =======================================
idx  action                                      unit after scaling
===  ==========================================  =======================================
0    residual CoM offset along x (forward)       ``a[0] * residual_bound_m`` m, support
1    residual CoM offset along y (left)          ``a[1] * residual_bound_m`` m, support
===  ==========================================  =======================================

``residual_bound_m`` is the balance filter's bound, 0.02 m by default, so the range is
+-20 mm per axis in the support frame (x forward, y left, origin midway between the soles in
double support, on the stance sole otherwise). The offset is added to the retargeted CoM
reference before the balance filter keeps the ZMP inside the support polygon, so no action can
push the reference out of it. **A zero action is exactly the analytic controller.**

## Observation space
``Box(-100, 100, (75,), float32)`` (entries clipped to +-100, NaN replaced by 0), from what the
real robot measures and what the controller plans, never the simulator's ground truth, so a
trained policy can run on the robot. Positions are in the support frame of the current tick, m.
The table is in :mod:`nao_imitation_env.policy.observation`; in short:

=====  ====  =====================================================================
slice  size  content
=====  ====  =====================================================================
0:24   24    measured joint angles, rad
24:48  24    joint velocities from the encoders, rad/s
48:51  3     gravity direction in the torso frame (IMU orientation)
51:54  3     gyro, rad/s
54:57  3     planned CoM relative to the support polygon centroid; signed edge distance
57:61  4     measured CoP (foot force sensors) likewise; 1 if the feet carry load
61:64  3     support phase one-hot (double, left, right)
64:68  4     the balance filter's CoM and ZMP references relative to the centroid
68:74  6     preview of the human CoM 0.1, 0.2, 0.3 s of take time ahead, scaled to NAO
74     1     playback speed
=====  ====  =====================================================================

## Rewards
Per step, with the simulator's ground truth (training runs in simulation)::

    r = w_alive                                          alive
        + w_track   * exp(-(e_hand / 50 mm)^2)           tracking
        + w_balance * clip(d_cop / 30 mm, -1, 1)         balance margin
        - w_action  * ||a||^2                            action
        - w_fall    * [fell]                             fall (the terminating step)

``e_hand``: mean distance of the robot's hands to their targets (``hand_error_mm`` of this
tick; the term is 0 when the controller has no hand target); ``d_cop``: signed distance of the
measured CoP to the edge of the loaded feet's polygon (``zmp_margin_mm``, positive inside; 0
when no foot is loaded). Default weights ``(w_alive, w_track, w_balance, w_action, w_fall) =
(1.0, 0.5, 0.5, 0.1, 10.0)`` (``reward_weights`` overrides them). A fall forfeits the alive and
tracking reward of the rest of the take; ``info["reward_terms"]`` has each weighted term.

## Episode end
- **terminated** when the robot falls (DESIGN.md ``fell``: torso origin below 0.20 m, torso tilt
  over 50 deg, or a body other than the feet touching the floor);
- **truncated** when the take has been played to its end and the settle time after it has
  passed (``(duration / speed + settle_s) / dt`` steps).

## info
Every step (and ``reset``) with this tick's values under DESIGN.md's metric names (None when
not available): ``hand_error_mm``, ``foot_error_mm`` (swing foot, single support only),
``joint_rmse_deg``, ``com_error_mm``, ``zmp_margin_mm`` (the episode reports its minimum as
``zmp_margin_min_mm``); the episode so far:
``fell``, ``fall_time_s``, ``limit_violations``; and ``take`` (its name), ``speed``,
``sim_seed``, ``world``, ``reward_terms``, ``settling`` (the take has ended), and the feasibility
guard's ``swing_limited_s`` and ``guard_events`` so far. At the last step also
``episode_metrics``: the episode's full ``report.json`` record (``policy`` = ``"env"``), the
same as ``run_episode`` gives; its ``step_ms_median`` and ``step_ms_p99`` are compute times,
the only values that are not deterministic. (Not ``episode``: Gymnasium's and SB3's
episode-statistics wrappers own that key.)

## Rendering
``render_mode="rgb_array"``: the robot beside a stick figure of the human reference (MuJoCo
offscreen; set ``MUJOCO_GL=egl`` or ``osmesa`` without a display), 480 x 640 x 3 uint8.

## Worlds
``world="nominal"`` (default) simulates the model exactly; ``world="robot"`` the robot-like
world of :mod:`nao_imitation_env.transport.robot_world` (command latency, servo gains and lag,
the motors' torque-speed lines, battery and heating, sole outlines and rims, masses and CoMs,
floor friction, IMU and FSR errors, backlash, pushes), drawn from the episode's simulator seed.
``info["world"]`` names it.

## Arguments
``gymnasium.make("NaoImitation-v0", takes=None, speed_range=(1.0, 2.0), episode_config=None,
reward_weights=None, render_mode=None, world=None, take_weights=None)``, see
:class:`NaoImitationEnv`.

## Version history
- v0: first version.
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from nao_imitation_env.control.weight_shift import LiftPreview
from nao_imitation_env.evaluation.episode import ClosedLoop, EpisodeConfig
from nao_imitation_env.evaluation.metrics import TICK_METRIC_NAMES
from nao_imitation_env.evaluation.policy import observe_loop, residual_bound_m
from nao_imitation_env.evaluation.takes import TakeNotFoundError, bundled_takes, resolve_takes
from nao_imitation_env.human.mvnx import read_mvnx, take_name
from nao_imitation_env.human.source import MAX_SPEED, MIN_SPEED
from nao_imitation_env.policy.observation import (
    OBS_BOUND,
    OBS_SIZE,
    ComPreview,
    Observer,
    residual_from_action,
)
from nao_imitation_env.robot.model import NaoModel

DEFAULT_REWARD_WEIGHTS = {"alive": 1.0, "track": 0.5, "balance": 0.5, "action": 0.1, "fall": 10.0}
#: Hand error (mm) at which the tracking term has fallen to 1/e.
TRACK_SCALE_MM = 50.0
#: CoP margin (mm) at which the balance term saturates at +-1.
MARGIN_SCALE_MM = 30.0


def default_takes() -> list[Path]:
    """The bundled synthetic takes plus the ``*.mvnx`` in ``NAO_IMITATION_TAKES`` (if set).

    Raises :class:`TakeNotFoundError` if ``NAO_IMITATION_TAKES`` names no folder of takes.
    """
    takes = bundled_takes()
    folder = os.environ.get("NAO_IMITATION_TAKES")
    if folder:
        try:
            extra = resolve_takes([folder])
        except TakeNotFoundError as exc:
            raise TakeNotFoundError(f"NAO_IMITATION_TAKES: {exc}") from None
        takes += [p for p in extra if p not in takes]
    return takes


def _take_probabilities(weights: Sequence[float] | None, n_takes: int) -> np.ndarray | None:
    """(n_takes,) draw probabilities from ``take_weights`` (None: uniform draws)."""
    if weights is None:
        return None
    w = np.asarray(weights, dtype=float)
    if w.shape != (n_takes,):
        raise ValueError(f"take_weights: expected {n_takes} weights (one per take), got {w.shape}")
    if not (np.all(np.isfinite(w)) and np.all(w >= 0.0) and w.sum() > 0.0):
        raise ValueError(f"take_weights must be finite, >= 0 and not all 0: {w.tolist()}")
    return w / w.sum()


@dataclass
class _NextEpisode:
    """An episode drawn ahead of its reset: its draws, and its loop being reset tick by tick."""

    rng_state: dict[str, Any]  # the generator's state before the draws, to undo them
    path: Path
    sim_seed: int
    loop: ClosedLoop
    ticks: Iterator[None]  # ClosedLoop.resetting(); exhausted when the episode is ready
    ready: bool = False


class NaoImitationEnv(gym.Env):
    """See the module docstring for observation, action, reward, termination and options.

    Args:
        takes: MVNX files or folders (default :func:`default_takes`).
        speed_range: (min, max) playback speed drawn per episode, within 0.5..3.
        episode_config: simulation settings (perturbations, noise, control rate).
        reward_weights: overrides of DEFAULT_REWARD_WEIGHTS.
        render_mode: None or ``"rgb_array"``.
        world: ``"nominal"`` or ``"robot"``; None keeps ``episode_config``'s (nominal by default).
        take_weights: one weight >= 0 per take of ``takes`` (after folders are expanded), not
            all 0: a take is drawn with probability ``w_i / sum(w)``. None draws uniformly
            (and the same episodes as before the option existed).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(
        self,
        takes: Sequence[str | os.PathLike] | None = None,
        speed_range: tuple[float, float] = (1.0, 2.0),
        episode_config: EpisodeConfig | None = None,
        reward_weights: dict[str, float] | None = None,
        render_mode: str | None = None,
        world: str | None = None,
        take_weights: Sequence[float] | None = None,
    ) -> None:
        lo, hi = (float(v) for v in speed_range)
        if not (MIN_SPEED <= lo <= hi <= MAX_SPEED):
            raise ValueError(f"speed_range must lie within [{MIN_SPEED}, {MAX_SPEED}]: {lo, hi}")
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.takes = resolve_takes(takes) if takes is not None else default_takes()
        if not self.takes:
            raise ValueError("no takes: bundled takes missing and none given")
        self.take_probabilities = _take_probabilities(take_weights, len(self.takes))
        self.speed_range = (lo, hi)
        self.episode_config = episode_config or EpisodeConfig()
        if world is not None:
            self.episode_config = dataclasses.replace(self.episode_config, world=world)
        unknown = set(reward_weights or {}) - set(DEFAULT_REWARD_WEIGHTS)
        if unknown:
            raise ValueError(
                f"reward_weights: unknown terms {sorted(unknown)}; known: "
                f"{sorted(DEFAULT_REWARD_WEIGHTS)}"
            )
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
        self._observer = Observer(1.0 / self.episode_config.control_rate_hz)
        self._preview: ComPreview | None = None
        self.loop: ClosedLoop | None = None
        self._lift_cache: dict[Path, LiftPreview] = {}
        self._renderer = None
        self._figure = None
        self._take_path: Path | None = None
        self._take_name = ""
        self._sim_seed = 0
        self._next: _NextEpisode | None = None

    @property
    def dt(self) -> float:
        """Simulated seconds per step: one control period (as MuJoCo environments' ``dt``)."""
        return 1.0 / self.episode_config.control_rate_hz

    # -- Gymnasium API -------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Start an episode: a take and a speed from ``options`` or drawn from the generator
        (the episode :meth:`prepare_next_episode` built, when there is one and neither a seed
        nor options are given)."""
        ahead, self._next = self._next, None
        if ahead is not None and (seed is not None or options):
            ahead.loop.close()  # not the episode asked for: as if it had never been drawn
            self.np_random.bit_generator.state = ahead.rng_state
            ahead = None
        super().reset(seed=seed)
        episode = ahead or self._begin_episode(options or {})  # raises on bad options
        if self.loop is not None:
            self.loop.close()
        self.loop = episode.loop
        for _ in episode.ticks:  # all of its reset, or what the idle moments left of it
            pass
        self._sim_seed, self._take_path = episode.sim_seed, episode.path
        self._take_name = take_name(episode.path)
        self._observer.control_period_s = self.loop.sim.control_period_s
        self._observer.reset()
        self._preview = ComPreview(self.loop.take)
        self._figure = None
        obs = observe_loop(self._observer, self.loop, self._preview)
        return obs, self._info(dict.fromkeys(TICK_METRIC_NAMES), {})

    def prepare_next_episode(self) -> bool:
        """Build the next episode ahead of its :meth:`reset`, one simulated tick per call.

        The first call after a reset draws the next episode's take, speed and simulator seed
        (as :meth:`reset` would) and builds its loop; each further call simulates one tick of
        its stand or preroll. Returns True while there is more to do, False once the episode is
        ready (or before the first reset). Should building it fail, it is dropped and its draws
        undone, so that the next :meth:`reset` builds it again and raises there.
        """
        if self.loop is None:
            return False
        ahead = self._next
        if ahead is None:
            try:
                self._next = self._begin_episode({})
            except Exception:  # noqa: BLE001  (the reset that needs the episode raises it)
                return False
            return True
        if ahead.ready:
            return False
        try:
            next(ahead.ticks)
        except StopIteration:
            ahead.ready = True
            return False
        except Exception:  # noqa: BLE001  (as above)
            self._next = None
            ahead.loop.close()
            self.np_random.bit_generator.state = ahead.rng_state
            return False
        return True

    def step(self, action):
        """One control tick with ``action`` (2,) in [-1, 1] (clipped) as the CoM residual."""
        loop = self.loop
        if loop is None:
            raise RuntimeError("reset() must be called before step()")
        a = np.asarray(action, dtype=float).reshape(2)
        a = np.minimum(np.maximum(a, -1.0), 1.0)  # np.clip, without its call overhead
        loop.tick(residual_from_action(a, residual_bound_m(loop)))
        obs = observe_loop(self._observer, loop, self._preview)
        tick = dict(loop.metrics.tick)
        terminated = bool(loop.metrics.fell)
        truncated = not terminated and loop.done
        terms = self._reward_terms(tick, terminated, a)
        reward = float(sum(terms.values()))
        info = self._info(tick, terms)
        if terminated or truncated:
            info["episode_metrics"] = loop.result(self._take_name, "env")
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
        if self._next is not None:
            self._next.loop.close()
            self._next = None
        if self.loop is not None:
            self.loop.close()
            self.loop = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- internals -----------------------------------------------------------------------------
    def _draw(self, options: dict[str, Any]) -> tuple[Path, float, int, EpisodeConfig]:
        """The next episode's take, speed, simulator seed and settings, from the generator and
        ``options``."""
        rng = self.np_random
        # Draw all three numbers every time so a fixed take or speed leaves the others unchanged.
        if self.take_probabilities is None:
            take_index = int(rng.integers(len(self.takes)))
        else:
            take_index = int(rng.choice(len(self.takes), p=self.take_probabilities))
        speed = float(rng.uniform(*self.speed_range))
        sim_seed = int(rng.integers(2**31 - 1))
        path = self.takes[take_index]
        if options.get("take") is not None:
            path = Path(options["take"])
            if not path.is_file():
                raise TakeNotFoundError(f"reset(options={{'take': ...}}): no such take {path}")
        if options.get("speed") is not None:
            speed = float(options["speed"])
            if not MIN_SPEED <= speed <= MAX_SPEED:
                raise ValueError(f"reset: speed {speed} outside [{MIN_SPEED}, {MAX_SPEED}]")
        config = self.episode_config
        if options.get("settle_s") is not None:
            settle_s = float(options["settle_s"])
            if not (math.isfinite(settle_s) and settle_s >= 0.0):
                raise ValueError(f"reset: settle_s {settle_s} must be a number of seconds >= 0")
            config = dataclasses.replace(config, settle_s=settle_s)
        return path, speed, sim_seed, config

    def _begin_episode(self, options: dict[str, Any]) -> _NextEpisode:
        """The next episode drawn (:meth:`_draw`) and its loop built, not yet reset. Raising,
        it leaves the generator as it was."""
        rng_state = copy.deepcopy(self.np_random.bit_generator.state)
        try:
            path, speed, sim_seed, config = self._draw(options)
            loop = ClosedLoop(self._take(path), speed, sim_seed, nao=self._nao, config=config)
            loop.lifts = self._lifts(path, loop)
        except BaseException:
            self.np_random.bit_generator.state = rng_state
            raise
        return _NextEpisode(rng_state, path, sim_seed, loop, loop.resetting())

    def _take(self, path: Path):
        if path not in self._take_cache:
            self._take_cache[path] = read_mvnx(path)
        return self._take_cache[path]

    def _lifts(self, path: Path, loop: ClosedLoop) -> LiftPreview:
        """The take's upcoming lifts, retargeted once per take (any speed reads them)."""
        if path not in self._lift_cache:
            retarget = loop.controller.config.retarget
            self._lift_cache[path] = LiftPreview.of_take(self._take(path), retarget)
        return self._lift_cache[path]

    def _reward_terms(self, tick: dict[str, Any], fell: bool, action: np.ndarray):
        """The weighted reward terms of the module docstring, from this tick's metrics."""
        w = self.reward_weights
        hand_mm = tick["hand_error_mm"]
        track = 0.0 if hand_mm is None else math.exp(-((hand_mm / TRACK_SCALE_MM) ** 2))
        margin_mm = tick["zmp_margin_mm"]
        balance = 0.0 if margin_mm is None else max(-1.0, min(1.0, margin_mm / MARGIN_SCALE_MM))
        return {
            "alive": w["alive"],
            "track": w["track"] * track,
            "balance": w["balance"] * balance,
            "action": -w["action"] * float(action @ action),
            "fall": -w["fall"] if fell else 0.0,
        }

    def _info(self, tick: dict[str, Any], terms: dict[str, float]) -> dict[str, Any]:
        metrics = self.loop.metrics
        return {
            **tick,
            "fell": metrics.fell,
            "fall_time_s": metrics.fall_time_s,
            "limit_violations": metrics.limit_violations,
            "take": self._take_name,
            "speed": self.loop.speed,
            "sim_seed": self._sim_seed,
            "world": self.episode_config.world,
            "reward_terms": terms,
            "settling": self.loop.settling,
            **self.loop.controller.guard_report(),
        }
