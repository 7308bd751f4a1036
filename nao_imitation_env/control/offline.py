"""Offline kinematic retargeting: a whole take through the controller, no physics.

The take is replayed at ``speed`` and sampled at the control rate (positions interpolated
linearly, orientations by slerp); every tick the same :class:`~.controller.Controller` that drives
MuJoCo and the real robot computes the command, and the robot is taken to be exactly where the
plan says (:class:`~.kinematic.KinematicRobot`). The result holds the whole motion at the control
rate, floating base included, so it replays kinematically in MuJoCo. As in a closed-loop episode,
the robot first engages from ``stand`` onto the take's start pose (not recorded): the result
starts in that pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.control.controller import Controller, ControllerConfig
from nao_imitation_env.control.kinematic import KinematicRobot
from nao_imitation_env.control.safety import command_within_limits
from nao_imitation_env.files import write_npz_atomically
from nao_imitation_env.human.source import TakeSource, holding_start_pose
from nao_imitation_env.human.take import Take
from nao_imitation_env.retarget import Retargeter
from nao_imitation_env.robot import constants as nao
from nao_imitation_env.robot.model import NaoModel


@dataclass(frozen=True)
class OfflineResult:
    """A take retargeted at the control rate. T ticks; "world" is the controller's floor frame.

    Attributes:
        time: (T,) control time, s (take time = time * speed).
        qpos: (T, 31) MuJoCo qpos of models/nao_v5.xml (free joint first).
        q_joints: (T, 24) joint angles sent, JOINT_NAMES order, rad.
        com: (T, 3) robot CoM, world, m.
        com_ref: (T, 2) the balance filter's CoM reference, world, m.
        zmp_ref: (T, 2) its ZMP, world, m.
        support: (T,) robot support phase: 0 double, 1 left, 2 right.
        polygon_vertices: T arrays (n, 2) of the support polygon, world, m.
        hand_targets: (T, 2, 3) hand targets (left, right), world, m.
        hands: (T, 2, 3) the robot's hands, world, m.
        swing_foot_target: (T, 3) swing sole target, world, m (NaN in double support).
        swing_foot: (T, 3) the swing sole, world, m (NaN in double support).
        soles: (T, 2, 3) both soles, world, m.
        q_human: (T, 24) human-mapped joint angles, rad.
        base_height_target: (T,) torso height target, m.
        step_ms: (T,) controller compute time per tick, ms.
        limit_violations: commands outside position or velocity limits (must be 0).
        degraded_ticks: ticks on which a hierarchy level had to be relaxed.
    """

    time: np.ndarray
    qpos: np.ndarray
    q_joints: np.ndarray
    com: np.ndarray
    com_ref: np.ndarray
    zmp_ref: np.ndarray
    support: np.ndarray
    polygon_vertices: list[np.ndarray]
    hand_targets: np.ndarray
    hands: np.ndarray
    swing_foot_target: np.ndarray
    swing_foot: np.ndarray
    soles: np.ndarray
    q_human: np.ndarray
    base_height_target: np.ndarray
    step_ms: np.ndarray
    limit_violations: int
    degraded_ticks: int

    def com_margin_m(self) -> np.ndarray:
        """(T,) signed distance of the CoM to the support polygon edge (positive inside), m."""
        from nao_imitation_env.balance.support_polygon import SupportPolygon

        return np.array(
            [
                SupportPolygon(v).signed_distance(c[:2])
                for v, c in zip(self.polygon_vertices, self.com, strict=True)
            ]
        )

    def summary(self) -> dict:
        """The JSON summary of ``nao-imitate retarget --json`` (DESIGN.md metric names)."""
        hand_err = np.linalg.norm(self.hands - self.hand_targets, axis=2)
        swing = np.isfinite(self.swing_foot_target[:, 0])
        foot_err = np.linalg.norm(self.swing_foot[swing] - self.swing_foot_target[swing], axis=1)
        dt = float(self.time[1] - self.time[0]) if len(self.time) > 1 else 0.0
        return {
            "frames": int(len(self.time)),
            "duration_s": float(self.time[-1] + dt) if len(self.time) else 0.0,
            "limit_violations": int(self.limit_violations),
            "hand_error_mm": float(1e3 * hand_err.mean()),
            "foot_error_mm": float(1e3 * foot_err.mean()) if foot_err.size else None,
            "com_margin_min_mm": float(1e3 * self.com_margin_m().min()),
            "step_ms_median": float(np.median(self.step_ms)),
            "step_ms_p99": float(np.percentile(self.step_ms, 99)),
            "degraded_ticks": int(self.degraded_ticks),
            "single_support_ticks": int(np.count_nonzero(self.support != 0)),
        }

    def save_npz(self, path) -> None:
        """Write the arrays to ``path`` (numpy .npz, whole or not at all; see ``nao-imitate
        retarget``)."""
        n = max((len(v) for v in self.polygon_vertices), default=0)
        poly = np.full((len(self.time), n, 2), np.nan)
        for i, v in enumerate(self.polygon_vertices):
            poly[i, : len(v)] = v
        arrays = dict(
            time=self.time,
            qpos=self.qpos,
            joint_names=np.array(nao.JOINT_NAMES),
            q_joints=self.q_joints,
            com=self.com,
            com_ref=self.com_ref,
            zmp_ref=self.zmp_ref,
            support=self.support,
            support_polygon=poly,
            hand_targets=self.hand_targets,
            hands=self.hands,
            swing_foot_target=self.swing_foot_target,
            swing_foot=self.swing_foot,
            soles=self.soles,
            q_human=self.q_human,
            base_height_target=self.base_height_target,
            step_ms=self.step_ms,
        )
        write_npz_atomically(path, arrays, compressed=True)


def retarget_offline(
    take: Take,
    *,
    speed: float = 1.0,
    rate_hz: float = 50.0,
    nao_model: NaoModel | None = None,
    config: ControllerConfig | None = None,
    preview_s: float = 0.0,
    preroll_s: float = 1.5,
) -> OfflineResult:
    """Retarget ``take`` played at ``speed`` with the controller at ``rate_hz`` (no physics).

    The robot starts in ``stand``; for ``preroll_s`` before the take (not in the result) the
    controller sees the take's start pose held still, so its engagement ramp has reached that
    pose when the take starts, as in a closed-loop episode: row 0 of the result imitates the
    take's first frame.

    ``preview_s`` > 0 lets the balance filter look that far ahead: a first pass of the
    retargeter over the take gives the targets of every tick, and each tick sees the next
    ``round(preview_s / dt)`` of them (a recording knows its future; a live stream does not).
    """
    nao_model = nao_model or NaoModel.load()
    # A kinematic robot is where it is commanded: no servo to give way or lag.
    config = config or ControllerConfig(
        control_rate_hz=rate_hz, servo_stiffness_nm_per_rad=None, servo_lead_s=0.0
    )
    controller = Controller(nao_model, config)
    robot = KinematicRobot(nao_model)
    dt = controller.dt_s
    controller.reset(robot.state(nao_model.stand_q(), 0.0))
    q = controller.q_plan
    n_pre = round(preroll_s / dt)
    for k, frame in enumerate(holding_start_pose(take, n_pre, dt * speed)):
        controller.step(frame, robot.state(q, k * dt))
        q = controller.last.q_plan
    t0 = n_pre * dt  # the robot's clock when the take starts
    source = TakeSource(take, speed=speed, start_s=t0)
    n_ticks = int(math.floor(source.duration_s / dt)) + 1
    ahead: list = []
    horizon = round(preview_s / dt)
    if horizon > 0:
        look_ahead = Retargeter(config=config.retarget)
        ahead = [look_ahead.step(source.latest(t0 + k * dt)) for k in range(n_ticks)]
    rows: dict[str, list] = {k: [] for k in OfflineResult.__dataclass_fields__}
    state = controller.solver.state
    sole_ids = [nao_model.pin_frame_id(s) for s in nao.SOLE_SITES.values()]
    violations = degraded = 0
    previous = controller.safety.last_command_rad
    for k in range(n_ticks):
        t = k * dt
        window = [a for a in ahead[k + 1 : k + 1 + horizon] if a is not None] or None
        command = controller.step(source.latest(t0 + t), robot.state(q, t0 + t), preview=window)
        info = controller.last
        q = info.q_plan
        violations += not command_within_limits(command.q_cmd_rad, previous, dt)
        previous = command.q_cmd_rad
        degraded += bool(info.hqp is not None and info.hqp.degraded)
        state.update(q)
        soles = np.array([state.frame_placement(i).translation for i in sole_ids])
        swing_side = {1: 1, 2: 0}.get(int(info.support_phase))
        nan3 = np.full(3, np.nan)
        rows["time"].append(t)
        rows["qpos"].append(nao_model.qpos_from_q(q))
        rows["q_joints"].append(command.q_cmd_rad)
        rows["com"].append(info.com_plan_world_m)
        rows["com_ref"].append(info.com_ref_world_m)
        rows["zmp_ref"].append(info.zmp_ref_world_m)
        rows["support"].append(int(info.support_phase))
        rows["polygon_vertices"].append(np.array(info.polygon_world.vertices_m))
        rows["hand_targets"].append(info.hands_target_world_m)
        rows["hands"].append(info.hands_plan_world_m)
        rows["swing_foot_target"].append(
            info.swing_foot_target_world_m if info.swing_foot_target_world_m is not None else nan3
        )
        rows["swing_foot"].append(soles[swing_side] if swing_side is not None else nan3)
        rows["soles"].append(soles)
        rows["q_human"].append(info.q_human_rad)
        rows["base_height_target"].append(
            info.targets.base_height_m if info.targets is not None else np.nan
        )
        rows["step_ms"].append(info.step_ms)
    arrays = {
        k: (v if k == "polygon_vertices" else np.array(v))
        for k, v in rows.items()
        if k not in ("limit_violations", "degraded_ticks")
    }
    return OfflineResult(**arrays, limit_violations=violations, degraded_ticks=degraded)
