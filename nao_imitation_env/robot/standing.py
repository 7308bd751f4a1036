"""Simulate NAO holding the ``stand`` keyframe with its own servos, and measure how still it is.

The physics check behind ``nao-imitate stand`` and ``tests/test_standing.py``: reset MuJoCo to
``stand``, command the ``stand`` joint angles, step for a while and record the torso height and
tilt, the CoM, the FSR forces and whether the robot fell (the project's ``fell`` metric: torso
origin below 0.20 m, tilt over 50 deg, or a body other than the feet touching the floor).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from nao_imitation_env.robot.constants import FOOT_BODIES, FSR_NAMES
from nao_imitation_env.robot.model import NaoModel

#: `fell` thresholds (DESIGN.md metrics).
FALL_TORSO_HEIGHT_M = 0.20
FALL_TILT_DEG = 50.0
#: "Stands still": torso height within this of its start, tilt below this, over the whole run.
STILL_HEIGHT_TOL_M = 0.01
STILL_TILT_DEG = 2.0


@dataclass(frozen=True)
class StandReport:
    """What a standing run measured. World frame, z up, floor at z = 0; units in the names."""

    seconds: float
    timestep_s: float
    torso_height_start_m: float
    torso_height_end_m: float
    #: Largest |torso height - start| during the run.
    torso_height_change_max_m: float
    #: Largest angle between the torso z axis and the world vertical during the run.
    tilt_max_deg: float
    com_start_world_m: tuple[float, float, float]
    com_end_world_m: tuple[float, float, float]
    #: Horizontal travel of the torso origin / of the CoM, start to end.
    torso_drift_xy_m: float
    com_drift_xy_m: float
    #: Normal force per FSR zone at the end (N), by sensor name (LFsrFL ... RFsrRR).
    fsr_force_end_n: dict[str, float]
    foot_force_end_n: dict[str, float]
    #: Total weight m g (N), to compare with the foot forces.
    weight_n: float
    fell: bool
    fall_time_s: float | None
    #: Why it fell ("torso below 0.2 m", "tilt > 50 deg", "<body> touched the floor") or None.
    fall_reason: str | None

    @property
    def stood_still(self) -> bool:
        """Did not fall, torso height within 1 cm of the start and tilt under 2 deg throughout."""
        return (
            not self.fell
            and self.torso_height_change_max_m <= STILL_HEIGHT_TOL_M
            and self.tilt_max_deg < STILL_TILT_DEG
        )

    def to_dict(self) -> dict:
        out = asdict(self)
        out["stood_still"] = self.stood_still
        return out


def torso_tilt_deg(data: mujoco.MjData, torso_body_id: int) -> float:
    """Angle (deg) between the torso z axis and the world z axis."""
    r22 = float(data.xmat[torso_body_id][8])
    return math.degrees(math.acos(max(-1.0, min(1.0, r22))))


def bodies_touching_floor(model: mujoco.MjModel, data: mujoco.MjData) -> set[int]:
    """Ids of robot bodies in contact with a world (floor) geom."""
    touching = set()
    for contact in data.contact[: data.ncon]:
        b1 = model.geom_bodyid[contact.geom1]
        b2 = model.geom_bodyid[contact.geom2]
        if b1 == 0 and b2 != 0:
            touching.add(int(b2))
        elif b2 == 0 and b1 != 0:
            touching.add(int(b1))
    return touching


def simulate_stand(
    nao: NaoModel, seconds: float = 10.0, push_world_m_s: tuple[float, float] = (0.0, 0.0)
) -> StandReport:
    """Hold ``stand`` for ``seconds`` of simulated time and measure; stops early on a fall.

    ``push_world_m_s`` (vx, vy) is an initial horizontal velocity of the whole robot (world
    frame, m/s): a shove at t = 0, to see it recover or fall.
    """
    if not seconds > 0.0 or not math.isfinite(seconds):
        raise ValueError(f"seconds must be a positive number, got {seconds!r}")
    if len(push_world_m_s) != 2 or not all(math.isfinite(v) for v in push_world_m_s):
        raise ValueError(f"push_world_m_s must be two finite numbers, got {push_world_m_s!r}")
    m = nao.mj_model
    d = mujoco.MjData(m)
    key = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "stand")
    mujoco.mj_resetDataKeyframe(m, d, key)
    d.ctrl[:] = nao.ctrl_from_joints(nao.stand_joints_rad())
    d.qvel[0:2] = push_world_m_s  # free-joint linear velocity is in the world frame
    mujoco.mj_forward(m, d)
    torso = nao.mj_body_id("torso")
    feet = {nao.mj_body_id(name) for name in FOOT_BODIES.values()}
    z0 = float(d.xpos[torso][2])
    xy0 = d.xpos[torso][:2].copy()
    com0 = d.subtree_com[torso].copy()
    height_change = 0.0
    tilt_max = 0.0
    fall_time, fall_reason = None, None
    n_steps = int(round(seconds / m.opt.timestep))
    for _ in range(n_steps):
        mujoco.mj_step(m, d)
        z = float(d.xpos[torso][2])
        tilt = torso_tilt_deg(d, torso)
        height_change = max(height_change, abs(z - z0))
        tilt_max = max(tilt_max, tilt)
        others = bodies_touching_floor(m, d) - feet
        if not np.isfinite(d.qpos).all():
            fall_reason = "simulation diverged (non-finite state)"
        elif z < FALL_TORSO_HEIGHT_M:
            fall_reason = f"torso below {FALL_TORSO_HEIGHT_M} m"
        elif tilt > FALL_TILT_DEG:
            fall_reason = f"tilt over {FALL_TILT_DEG:g} deg"
        elif others:
            names = sorted(m.body(b).name for b in others)
            fall_reason = f"{', '.join(names)} touched the floor"
        if fall_reason is not None:
            fall_time = float(d.time)
            break
    fsr = {name: float(d.sensor(name).data[0]) for names in FSR_NAMES.values() for name in names}
    feet_n = {side: sum(fsr[n] for n in names) for side, names in FSR_NAMES.items()}
    com1 = d.subtree_com[torso].copy()
    return StandReport(
        seconds=round(float(d.time), 9),
        timestep_s=float(m.opt.timestep),
        torso_height_start_m=z0,
        torso_height_end_m=float(d.xpos[torso][2]),
        torso_height_change_max_m=height_change,
        tilt_max_deg=tilt_max,
        com_start_world_m=tuple(float(c) for c in com0),
        com_end_world_m=tuple(float(c) for c in com1),
        torso_drift_xy_m=float(np.linalg.norm(d.xpos[torso][:2] - xy0)),
        com_drift_xy_m=float(np.linalg.norm(com1[:2] - com0[:2])),
        fsr_force_end_n=fsr,
        foot_force_end_n=feet_n,
        weight_n=float(mujoco.mj_getTotalmass(m) * -m.opt.gravity[2]),
        fell=fall_reason is not None,
        fall_time_s=fall_time,
        fall_reason=fall_reason,
    )
