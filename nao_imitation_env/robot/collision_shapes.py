"""NAO's self-collision geometry for the HQP, read from the MuJoCo model's capsule geoms.

Arms are covered by spheres (the end points of their capsule geoms, plus the wrist capsule's
middle, each with that capsule's radius); the legs, the torso and the other arm's forearm and
wrist are capsules. The geometry is the simulator's own, so what the plan keeps apart is what
MuJoCo would report as a contact. Pinocchio's body frames carry the MJCF body names and the
same placement as MuJoCo's bodies, so a geom's ``pos``/``quat`` (body frame) serve both.
"""

from __future__ import annotations

import mujoco
import numpy as np

from nao_imitation_env.hqp.self_collision import Capsule, CollisionPoint, SelfCollisionConstraint
from nao_imitation_env.robot.model import NaoModel

#: Arm geoms per side (shoulder to hand), whose end points become collision spheres.
ARM_GEOMS: dict[str, tuple[str, ...]] = {
    "left": ("LBicep_shape", "LForeArm_shape", "l_wrist_shape"),
    "right": ("RBicep_shape", "RForeArm_shape", "r_wrist_shape"),
}
#: Capsules the arms must stay out of.
BODY_GEOMS: tuple[str, ...] = (
    "LThigh_shape",
    "LTibia_shape",
    "RThigh_shape",
    "RTibia_shape",
    "torso_shape",
)
#: The other arm's capsules the wrist spheres must stay out of (hands vs each other).
HAND_GEOMS: dict[str, tuple[str, ...]] = {
    "left": ("LForeArm_shape", "l_wrist_shape"),
    "right": ("RForeArm_shape", "r_wrist_shape"),
}


def capsule_from_geom(mj_model: mujoco.MjModel, geom_name: str) -> Capsule:
    """The capsule geom ``geom_name`` as a :class:`Capsule` in its body's frame.

    MuJoCo stores a capsule as ``pos``, ``quat`` (in the body frame), radius ``size[0]`` and
    half-length ``size[1]`` along the geom's z axis: its end points are ``pos -+ R e_z size[1]``.

    Raises:
        KeyError: no geom of that name, or it is not a capsule.
    """
    gid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_GEOM, geom_name)
    if gid < 0:
        raise KeyError(f"no geom {geom_name!r} in the MuJoCo model")
    if mj_model.geom_type[gid] != mujoco.mjtGeom.mjGEOM_CAPSULE:
        raise KeyError(f"geom {geom_name!r} is not a capsule")
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, mj_model.geom_quat[gid])
    half = rot.reshape(3, 3)[:, 2] * mj_model.geom_size[gid, 1]
    pos = mj_model.geom_pos[gid]
    body = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_BODY, mj_model.geom_bodyid[gid])
    return Capsule(
        frame=body,
        start_m=tuple(float(x) for x in pos - half),
        end_m=tuple(float(x) for x in pos + half),
        radius_m=float(mj_model.geom_size[gid, 0]),
    )


def _arm_points(mj_model: mujoco.MjModel, side: str) -> list[CollisionPoint]:
    """Spheres along one arm: the bicep's elbow end, both forearm ends, the wrist's ends and
    middle (the hand). The bicep's shoulder end is left out: it sits inside the torso."""
    bicep, forearm, wrist = (capsule_from_geom(mj_model, g) for g in ARM_GEOMS[side])
    w_start, w_end = np.array(wrist.start_m), np.array(wrist.end_m)
    spheres = [
        (bicep, bicep.end_m),
        (forearm, forearm.start_m),
        (forearm, forearm.end_m),
        (wrist, wrist.start_m),
        (wrist, tuple(float(x) for x in (w_start + w_end) / 2)),
        (wrist, wrist.end_m),
    ]
    return [CollisionPoint(cap.frame, offset, cap.radius_m) for cap, offset in spheres]


def nao_self_collision(
    nao: NaoModel,
    *,
    margin_m: float = 0.01,
    activation_m: float = 0.05,
    gain: float = 0.5,
    slack_weight: float = 1e4,
) -> SelfCollisionConstraint:
    """Arms vs legs, arms vs torso, and each wrist vs the other forearm and wrist.

    The bicep sphere at the elbow is not checked against the torso (the upper arm hangs next
    to it and MuJoCo excludes that pair); every other arm sphere is checked against every
    leg capsule and the torso. Keyword arguments are those of :class:`SelfCollisionConstraint`.
    """
    mj = nao.mj_model
    body = [capsule_from_geom(mj, g) for g in BODY_GEOMS]
    torso = BODY_GEOMS.index("torso_shape")
    points: list[CollisionPoint] = []
    capsules: list[Capsule] = list(body)
    pairs: list[tuple[int, int]] = []
    hand_capsules: dict[str, list[int]] = {}
    for side in ("left", "right"):
        hand_capsules[side] = []
        for g in HAND_GEOMS[side]:
            hand_capsules[side].append(len(capsules))
            capsules.append(capsule_from_geom(mj, g))
    for side, other in (("left", "right"), ("right", "left")):
        arm = _arm_points(mj, side)
        for k, pt in enumerate(arm):
            i = len(points)
            points.append(pt)
            pairs += [(i, j) for j in range(len(body)) if not (k == 0 and j == torso)]
            if pt.frame == arm[-1].frame:  # wrist spheres: vs the other arm's hand
                pairs += [(i, j) for j in hand_capsules[other]]
    return SelfCollisionConstraint(
        nao.pin_model,
        points,
        capsules,
        pairs,
        margin_m=margin_m,
        activation_m=activation_m,
        gain=gain,
        slack_weight=slack_weight,
    )
