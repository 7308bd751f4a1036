"""One episode of closed-loop imitation in simulation, and the loop the Gymnasium env steps.

Per control tick (period T, 20 ms at 50 Hz), top to bottom::

    frame   = source.latest(t)                       # TakeSource: the take at speed s
    command = controller.step(frame, state, residual_com_m,   # ends in its SafetyLayer
                              lift_ahead,            # the take's next lift (LiftPreview)
                              swing_ahead)           # its swing foot a little ahead
    sim.send(command); sim.wait_next_tick()          # physics: T / dt steps
    state   = sim.read_state()                       # encoders, IMU, FSRs (no ground truth)
    metrics.add(sim.ground_truth(), what the controller aimed at, the command sent)

The take starts after ``stand_s`` of holding ``stand`` (through a safety layer), so the seeded
start offsets have died out when imitation begins, and ``preroll_s`` of engagement: the
controller is fed the take's first frame, restamped each tick as a person standing still in the
start pose would stream it, so its engagement ramp (``ControllerConfig.engage_s``) brings the
robot from ``stand`` to that pose before the take plays. The metrics start with the take. After
the take the controller is fed its last frame, restamped likewise, for ``settle_s``: a fall in
that time counts (a robot falling as the take ends has fallen), the tracking errors are
averaged over the take alone. The episode ends after the settle time or at the first fall.
Nothing in the loop but the metrics reads the ground truth.

Frames: the controller plans in its own floor frame (the soles' mid frame at
:meth:`Controller.reset`); the simulator's world differs by the seeded start offset. The
metrics compare in the simulator's world, so the loop maps the controller's targets through
the planar pose of that mid frame, measured once at reset from the ground truth.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.control.safety import SafetyConfig, SafetyLayer
from nao_imitation_env.control.weight_shift import LiftPreview
from nao_imitation_env.evaluation.metrics import EpisodeMetrics
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.mvnx import read_mvnx, take_name
from nao_imitation_env.human.source import TakeSource, holding_end_pose, holding_start_pose
from nao_imitation_env.human.take import Take
from nao_imitation_env.robot.model import NaoModel
from nao_imitation_env.transport.mujoco_sim import (
    GroundTruth,
    MujocoTransport,
    Perturbations,
    SensorNoise,
)
from nao_imitation_env.transport.robot_world import RobotWorldRanges, check_world

#: Entries of :meth:`EpisodeMetrics.result` that follow the report's fields as diagnostics.
_DIAGNOSTICS = ("ticks", "fall_reason", "stance_slip_mm")

#: A residual policy: given the running loop (its last state, controller info, frame), the
#: residual CoM offset (2,) m for the next step, or None for none.
ResidualPolicy = Callable[["ClosedLoop"], "np.ndarray | None"]


@dataclass(frozen=True)
class EpisodeConfig:
    """How an episode is simulated.

    Attributes:
        control_rate_hz: control ticks per second (50 as ALMotion; 100 as the DCM).
        stand_s: seconds of holding ``stand`` before the engagement.
        preroll_s: seconds of engagement on the take's first frame before the take starts (not
            in the metrics; 0: the take starts right after ``stand_s``).
        settle_s: seconds of holding the take's last frame after it; a fall then counts, the
            errors do not include it (0: the episode ends with the take).
        perturbations: what the seed randomises (start offsets, pushes); default
            :meth:`Perturbations.evaluation`.
        noise: sensor noise; default :meth:`SensorNoise.small`.
        safety: the safety layer's margins and watchdog.
        world: ``"nominal"`` (the model exactly) or ``"robot"`` (the robot-like world of
            :mod:`nao_imitation_env.transport.robot_world`, drawn per seed).
    """

    control_rate_hz: float = 50.0
    stand_s: float = 0.5
    preroll_s: float = 1.5
    settle_s: float = 1.5
    perturbations: Perturbations = field(default_factory=Perturbations.evaluation)
    noise: SensorNoise = field(default_factory=SensorNoise.small)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    world: str = "nominal"

    def __post_init__(self) -> None:
        check_world(self.world)


def controller_frame_in_world(truth: GroundTruth) -> np.ndarray:
    """Planar pose (x_m, y_m, yaw_rad) of the controller's floor frame in the simulator's world:
    the midpoint of the two sole sites, heading the mean of the feet's headings."""
    mid = 0.5 * (truth.sole_world_m[0, :2] + truth.sole_world_m[1, :2])
    yaw_l, yaw_r = truth.foot_pose_world[:, 2]
    yaw = yaw_l + 0.5 * math.remainder(yaw_r - yaw_l, 2.0 * math.pi)
    return np.array([mid[0], mid[1], yaw])


class _ToWorld:
    """Maps controller-frame points to the simulator's world: ``p_w = R(yaw) p_c + (x, y, 0)``."""

    def __init__(self, pose: np.ndarray) -> None:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        self.rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        self.origin = np.array([pose[0], pose[1], 0.0])

    def points(self, p: np.ndarray | None) -> np.ndarray | None:
        """(..., 3) or (..., 2) points (xy only for 2-D)."""
        if p is None:
            return None
        p = np.asarray(p, dtype=float)
        if p.shape[-1] == 2:
            return p @ self.rot[:2, :2].T + self.origin[:2]
        return p @ self.rot.T + self.origin


def _metric_targets(info: Any, to_world: _ToWorld) -> dict[str, Any]:
    """What :meth:`EpisodeMetrics.add` needs from the controller's ``last`` step info, in the
    simulator's world."""
    if info is None:
        return {}
    swing = info.swing_foot_target_world_m
    # In single support on the left the right foot swings, and vice versa.
    swing_side = {SupportPhase.LEFT: "right", SupportPhase.RIGHT: "left"}.get(
        SupportPhase(info.support_phase)
    )
    human_driven = info.targets is not None
    return {
        "hand_targets_world_m": to_world.points(info.hands_target_world_m)
        if human_driven
        else None,
        "swing_foot_target_world_m": to_world.points(swing) if swing_side else None,
        "swing_side": swing_side,
        "q_human_rad": info.q_human_rad if human_driven else None,
        "com_ref_world_m": to_world.points(info.com_ref_world_m),
        "zmp_ref_world_m": to_world.points(info.zmp_ref_world_m),
        "step_ms": info.step_ms,
    }


class ClosedLoop:
    """The simulated imitation loop of one take (see the module docstring).

    Build it, call :meth:`reset`, then :meth:`tick` until :attr:`done`. ``residual_com_m`` is
    the policy's (2,) correction to the CoM reference, support frame, m (None: the analytic
    controller alone).
    """

    def __init__(
        self,
        take: Take,
        speed: float = 1.0,
        seed: int = 0,
        nao: NaoModel | None = None,
        config: EpisodeConfig | None = None,
        record_trace: bool = False,
    ) -> None:
        from nao_imitation_env.control.controller import Controller, ControllerConfig

        self.config = config or EpisodeConfig()
        self.nao = nao or NaoModel.load()
        self.take = take
        self.speed = float(speed)
        self.seed = int(seed)
        self.record_trace = record_trace
        self.sim = MujocoTransport(
            self.nao,
            control_rate_hz=self.config.control_rate_hz,
            seed=self.seed,
            perturbations=self.config.perturbations,
            noise=self.config.noise,
            world=RobotWorldRanges() if self.config.world == "robot" else None,
        )
        self.controller = Controller(
            self.nao,
            config=ControllerConfig(
                control_rate_hz=self.config.control_rate_hz, safety=self.config.safety
            ),
        )
        self.source: TakeSource | None = None
        self.metrics: EpisodeMetrics | None = None
        self.state = None
        self.frame: HumanFrame | None = None
        self.truth: GroundTruth | None = None
        self.to_world: _ToWorld | None = None
        self._held_ticks = 0
        #: The take's upcoming lifts (a recording knows its future; computed at the first reset
        #: unless set before it), which the controller shifts its weight for.
        self.lifts: LiftPreview | None = None

    # -- the loop ------------------------------------------------------------------------------
    def reset(self, seed: int | None = None) -> None:
        """Start pose (seeded offsets), hold ``stand``, engage, then start the take."""
        for _ in self.resetting(seed):
            pass

    def resetting(self, seed: int | None = None) -> Iterator[None]:
        """:meth:`reset` one simulated tick at a time: yields after each tick of the stand and
        the preroll, and is done when the take is ready to start. A caller can spread a reset
        over idle moments (a vectorised environment's worker between two commands); the ticks
        are the same whatever happens between them."""
        if seed is not None:
            self.seed = int(seed)
        sim = self.sim
        state = sim.reset(seed=self.seed)
        standing = SafetyLayer(
            sim.control_period_s, self.nao.stand_joints_rad(), self.config.safety
        )
        standing.reset(state.q_rad, state.time_s)
        stand = self.nao.stand_joints_rad()
        for _ in range(round(self.config.stand_s / sim.control_period_s)):
            sim.send(standing.filter(stand, sim.time_s, new_reference=True))
            sim.wait_next_tick()
            yield
        self.state = sim.read_state()
        self.truth = sim.ground_truth()
        self.controller.reset(self.state, last_command_rad=standing.last_command_rad)
        self.to_world = _ToWorld(controller_frame_in_world(self.truth))
        yield from self._preroll()
        self.source = TakeSource(self.take, self.speed, start_s=sim.time_s)
        if self.lifts is None:
            self.lifts = LiftPreview.of_take(self.take, self.controller.config.retarget)
        self.metrics = EpisodeMetrics(
            sim.control_period_s,
            start_time_s=sim.time_s,
            q_start_cmd_rad=self.controller.safety.last_command_rad,
            record_trace=self.record_trace,
        )
        self.frame = None
        self._held_ticks = 0

    def _preroll(self) -> Iterator[None]:
        """Feed ``preroll_s`` of the take's start pose held still (one new frame a tick)."""
        sim = self.sim
        n = round(self.config.preroll_s / sim.control_period_s)
        for frame in holding_start_pose(self.take, n, sim.control_period_s * self.speed):
            sim.send(self.controller.step(frame, self.state))
            sim.wait_next_tick()
            self.state = sim.read_state()
            yield
        self.truth = sim.ground_truth()

    def tick(self, residual_com_m: np.ndarray | None = None) -> GroundTruth:
        """One control tick; returns the ground truth after it (for metrics and rewards)."""
        sim, source = self.sim, self.source
        if source is None or self.metrics is None:
            raise RuntimeError("ClosedLoop.reset() must come first")
        if source.finished(sim.time_s):  # the settle time: the last pose held, new frames
            self._held_ticks += 1
            period_take_s = sim.control_period_s * self.speed
            self.frame = holding_end_pose(self.take, self._held_ticks, period_take_s)
        else:
            self.frame = source.latest(sim.time_s)
        ahead = not self.settling
        take_time_s = source.take_time(sim.time_s)
        command = self.controller.step(
            self.frame,
            self.state,
            residual_com_m=residual_com_m,
            lift_ahead=self.lifts.upcoming(take_time_s, self.speed) if ahead else None,
            swing_ahead=self.lifts.swing_ahead(take_time_s, self.speed) if ahead else None,
        )
        sim.send(command)
        sim.wait_next_tick()
        self.state = sim.read_state()
        self.truth = sim.ground_truth()
        self.metrics.add(
            self.truth,
            q_cmd_rad=command.q_cmd_rad,
            settling=self._held_ticks > 0,
            **_metric_targets(self.controller.last, self.to_world),
        )
        return self.truth

    @property
    def settling(self) -> bool:
        """The take has ended; the robot holds its last frame (``settle_s``)."""
        return self._held_ticks > 0

    @property
    def done(self) -> bool:
        """The robot has fallen, or the take and the settle time after it have ended."""
        if self.source is None or self.metrics is None:
            return True
        if self.metrics.fell:
            return True
        settle_ticks = round(self.config.settle_s / self.sim.control_period_s)
        return self.source.finished(self.sim.time_s) and self._held_ticks >= settle_ticks

    def result(self, take_name: str, policy_name: str) -> dict[str, Any]:
        """The episode record of ``report.json`` (EPISODE_FIELDS, then diagnostics)."""
        metrics = self.metrics.result()
        safety = self.controller.safety
        return {
            "take": take_name,
            "speed": self.speed,
            "seed": self.seed,
            "policy": policy_name,
            **{k: metrics[k] for k in metrics if k not in _DIAGNOSTICS},
            "fall_reason": metrics["fall_reason"],
            "stance_slip_mm": metrics["stance_slip_mm"],
            "world": self.config.world,
            **({"robot_world": self.sim.world.summary()} if self.sim.world is not None else {}),
            "control_rate_hz": self.config.control_rate_hz,
            "settle_s": self.config.settle_s,
            **self.controller.guard_report(),
            "ticks": metrics["ticks"],
            "clamped_count": safety.clamped_count,
            "rejected_count": safety.rejected_count,
            "stale_ticks": safety.stale_ticks,
            "safety_limit_violations": safety.limit_violations,
        }

    def close(self) -> None:
        self.sim.close()


def run_episode(
    take_path: str | os.PathLike,
    speed: float = 1.0,
    seed: int = 0,
    policy: ResidualPolicy | str | os.PathLike | None = None,
    *,
    nao: NaoModel | None = None,
    config: EpisodeConfig | None = None,
    plot_path: str | os.PathLike | BinaryIO | None = None,
    on_tick: Callable[[ClosedLoop], None] | None = None,
    take: Take | None = None,
) -> dict[str, Any]:
    """Imitate one take in closed loop and return its metrics record (see :meth:`ClosedLoop.
    result`).

    Args:
        take_path: an MVNX file (``.mvnx`` or ``.mvnx.gz``); its :func:`take_name` names the
            episode.
        speed: playback speed (0.5 to 3).
        seed: seed of the start offsets, pushes and sensor noise.
        policy: None (the analytic controller), a path to a trained SB3 policy, or a callable
            ``policy(loop) -> residual_com_m``.
        nao: a loaded model to reuse (loaded if None).
        config: simulation settings.
        plot_path: write the CoM/CoP-against-support-polygon plot of the episode here (PNG; a
            file name or a binary file object).
        on_tick: called after every tick with the loop (video frames, a viewer).
        take: the take already read from ``take_path`` (read here if None).
    """
    take_path = Path(take_path)
    if take is None:
        take = read_mvnx(take_path)
    policy_name = "none"
    if policy is not None and not callable(policy):
        from nao_imitation_env.evaluation.policy import load_policy

        policy_name = str(policy)
        policy = load_policy(policy)
    elif policy is not None:
        policy_name = getattr(policy, "name", type(policy).__name__)

    loop = ClosedLoop(take, speed, seed, nao=nao, config=config, record_trace=plot_path is not None)
    try:
        loop.reset()
        if on_tick is not None:
            on_tick(loop)
        while not loop.done:
            residual = policy(loop) if policy is not None else None
            loop.tick(residual)
            if on_tick is not None:
                on_tick(loop)
        record = loop.result(take_name(take_path), policy_name)
        if plot_path is not None:
            from nao_imitation_env.evaluation.plots import plot_episode

            plot_episode(
                loop.metrics.trace.arrays(),
                plot_path,
                title=f"{take_name(take_path)} at {speed:g}x, seed {seed}",
                fall_time_s=record["fall_time_s"],
            )
        return record
    finally:
        loop.close()
