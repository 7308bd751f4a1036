"""The one NAO model, loaded into MuJoCo and pinocchio, and the maps between their vectors.

Both libraries read the same MJCF (``models/nao_v5.xml``; MuJoCo loads ``models/scene.xml``,
which includes it and adds only a floor, a light and cameras, so no degree of freedom). They
order their configuration and velocity vectors differently:

=============  ==============================================  ===============================
               MuJoCo ``qpos`` (31,) / ``qvel`` (30,)          pinocchio ``q`` (31,) / ``v`` (30,)
=============  ==============================================  ===============================
base position  ``p_world`` (3)                                  ``p_world`` (3)
base rotation  quaternion ``(w, x, y, z)``                       quaternion ``(x, y, z, w)``
base linear    ``pdot_world``: torso origin velocity, world      ``R^T pdot_world``: torso frame
base angular   ``omega_torso``: torso frame                      ``omega_torso``: torso frame
joints         by MuJoCo joint address                           by pinocchio joint index
=============  ==============================================  ===============================

with ``R`` the torso orientation (torso -> world). Joints are matched by name, never by position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin

from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.robot.constants import (
    ACTUATOR_NAMES,
    JOINT_NAMES,
    MODEL_XML,
    SCENE_XML,
    STAND_KEYFRAME,
)

#: Name of the free joint of the torso in the MJCF (pinocchio keeps the name).
ROOT_JOINT = "root"


class ModelLoadError(NaoImitationError):
    """The MJCF file is missing, does not parse, or is not the NAO model this code expects."""


def _load_mujoco(path: Path) -> mujoco.MjModel:
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except (ValueError, OSError) as exc:
        raise ModelLoadError(f"MuJoCo cannot load {path}: {exc}") from exc


def _load_pinocchio(path: Path) -> pin.Model:
    if not path.is_file():
        raise ModelLoadError(f"pinocchio cannot load {path}: no such file")
    try:
        return pin.buildModelFromMJCF(str(path))
    except (ValueError, RuntimeError) as exc:
        raise ModelLoadError(f"pinocchio cannot load {path}: {exc}") from exc


@dataclass(frozen=True)
class NaoModel:
    """NAO V5 in both libraries, with index maps between their vectors.

    Build it with :meth:`load`. Index arrays (all ``int`` numpy arrays, read-only) list the 24
    joints in :data:`~nao_imitation_env.robot.constants.JOINT_NAMES` order:

    - ``mj_qpos_idx`` (24,), ``mj_qvel_idx`` (24,): addresses in MuJoCo ``qpos`` / ``qvel``;
    - ``pin_q_idx`` (24,), ``pin_v_idx`` (24,): addresses in pinocchio ``q`` / ``v``;
    - ``ctrl_joint_idx`` (23,): for each MuJoCo actuator (``ctrl`` order), the index of its joint
      in JOINT_NAMES.
    """

    mj_model: mujoco.MjModel
    pin_model: pin.Model
    mj_qpos_idx: np.ndarray
    mj_qvel_idx: np.ndarray
    pin_q_idx: np.ndarray
    pin_v_idx: np.ndarray
    ctrl_joint_idx: np.ndarray
    _stand_qpos: np.ndarray = field(repr=False)

    @classmethod
    def load(cls, scene_xml: Path = SCENE_XML, model_xml: Path = MODEL_XML) -> NaoModel:
        """Load ``scene_xml`` into MuJoCo and ``model_xml`` (the robot it includes) into pinocchio.

        Raises :class:`ModelLoadError` if a file is missing or is not the 24-joint NAO model.
        """
        mj_model = _load_mujoco(Path(scene_xml))
        pin_model = _load_pinocchio(Path(model_xml))
        where = f"{scene_xml} / {model_xml}"
        mj_qpos, mj_qvel, pin_q, pin_v = [], [], [], []
        for name in JOINT_NAMES:
            jid = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0 or not pin_model.existJointName(name):
                raise ModelLoadError(f"{where}: joint {name!r} missing")
            mj_qpos.append(mj_model.jnt_qposadr[jid])
            mj_qvel.append(mj_model.jnt_dofadr[jid])
            joint = pin_model.joints[pin_model.getJointId(name)]
            pin_q.append(joint.idx_q)
            pin_v.append(joint.idx_v)
        root = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT)
        if root != 0 or mj_model.jnt_type[0] != mujoco.mjtJoint.mjJNT_FREE:
            raise ModelLoadError(f"{where}: the first joint must be the free joint {ROOT_JOINT!r}")
        if not pin_model.existJointName(ROOT_JOINT) or pin_model.getJointId(ROOT_JOINT) != 1:
            raise ModelLoadError(f"{where}: pinocchio did not make {ROOT_JOINT!r} the root joint")
        if mj_model.nq != pin_model.nq or mj_model.nv != pin_model.nv:
            raise ModelLoadError(f"{where}: MuJoCo and pinocchio sizes differ")
        ctrl = []
        for i in range(mj_model.nu):
            trn_joint = mj_model.actuator_trnid[i, 0]
            name = mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, trn_joint)
            ctrl.append(JOINT_NAMES.index(name))
        if tuple(JOINT_NAMES[i] for i in ctrl) != ACTUATOR_NAMES:
            raise ModelLoadError(f"{where}: actuators are not {ACTUATOR_NAMES}")
        key = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_KEY, STAND_KEYFRAME)
        if key < 0:
            raise ModelLoadError(f"{where}: no keyframe {STAND_KEYFRAME!r}")
        arrays = [np.array(a, dtype=int) for a in (mj_qpos, mj_qvel, pin_q, pin_v, ctrl)]
        stand = mj_model.key_qpos[key].copy()
        for a in (*arrays, stand):
            a.setflags(write=False)
        return cls(mj_model, pin_model, *arrays, stand)

    # --- configurations -----------------------------------------------------------------------

    def stand_qpos(self) -> np.ndarray:
        """MuJoCo ``qpos`` (31,) of the ``stand`` keyframe (a fresh copy)."""
        return self._stand_qpos.copy()

    def stand_q(self) -> np.ndarray:
        """pinocchio ``q`` (31,) of the ``stand`` keyframe."""
        return self.q_from_qpos(self._stand_qpos)

    def stand_joints_rad(self) -> np.ndarray:
        """Joint angles (24,) rad of ``stand``, JOINT_NAMES order."""
        return self._stand_qpos[self.mj_qpos_idx].copy()

    def ctrl_from_joints(self, q_rad: np.ndarray) -> np.ndarray:
        """MuJoCo ``ctrl`` (23,) that commands the joint angles ``q_rad`` (24,).

        The right HipYawPitch has no servo; it follows the left one.
        """
        return np.asarray(q_rad, dtype=float)[self.ctrl_joint_idx]

    # --- MuJoCo <-> pinocchio -----------------------------------------------------------------

    def q_from_qpos(self, qpos: np.ndarray) -> np.ndarray:
        """pinocchio ``q`` (31,) from MuJoCo ``qpos`` (31,); the quaternion is normalised."""
        qpos = np.asarray(qpos, dtype=float)
        q = np.empty(self.pin_model.nq)
        quat_wxyz = qpos[3:7] / np.linalg.norm(qpos[3:7])
        q[0:3] = qpos[0:3]
        q[3:6] = quat_wxyz[1:4]
        q[6] = quat_wxyz[0]
        q[self.pin_q_idx] = qpos[self.mj_qpos_idx]
        return q

    def qpos_from_q(self, q: np.ndarray) -> np.ndarray:
        """MuJoCo ``qpos`` (31,) from pinocchio ``q`` (31,)."""
        q = np.asarray(q, dtype=float)
        qpos = np.empty(self.mj_model.nq)
        qpos[0:3] = q[0:3]
        qpos[3] = q[6]
        qpos[4:7] = q[3:6]
        qpos[self.mj_qpos_idx] = q[self.pin_q_idx]
        return qpos

    def v_from_qvel(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """pinocchio ``v`` (30,) from MuJoCo ``qvel`` (30,) at configuration ``qpos`` (31,).

        ``v_lin = R^T qvel_lin``: MuJoCo's free-joint linear velocity is in the world frame,
        pinocchio's in the torso frame; angular velocities are in the torso frame in both.
        """
        qvel = np.asarray(qvel, dtype=float)
        v = np.empty(self.pin_model.nv)
        rot = _rotation_wxyz(qpos[3:7])
        v[0:3] = rot.T @ qvel[0:3]
        v[3:6] = qvel[3:6]
        v[self.pin_v_idx] = qvel[self.mj_qvel_idx]
        return v

    def qvel_from_v(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """MuJoCo ``qvel`` (30,) from pinocchio ``v`` (30,) at configuration ``q`` (31,)."""
        v = np.asarray(v, dtype=float)
        qvel = np.empty(self.mj_model.nv)
        rot = _rotation_wxyz(np.array([q[6], q[3], q[4], q[5]]))
        qvel[0:3] = rot @ v[0:3]
        qvel[3:6] = v[3:6]
        qvel[self.mj_qvel_idx] = v[self.pin_v_idx]
        return qvel

    def velocity_map(self, qpos: np.ndarray) -> np.ndarray:
        """Matrix ``T`` (30, 30) with ``v = T @ qvel`` at ``qpos``.

        A pinocchio Jacobian ``J_pin`` (w.r.t. ``v``) is the MuJoCo one (w.r.t. ``qvel``) as
        ``J_mj = J_pin @ T``.
        """
        nv = self.mj_model.nv
        t = np.zeros((nv, nv))
        t[0:3, 0:3] = _rotation_wxyz(qpos[3:7]).T
        t[3:6, 3:6] = np.eye(3)
        t[self.pin_v_idx, self.mj_qvel_idx] = 1.0
        return t

    # --- names -> ids -------------------------------------------------------------------------

    def pin_frame_id(self, name: str) -> int:
        """pinocchio frame id of an MJCF site (an OP_FRAME) or, failing that, of a body (BODY).

        pinocchio 3+/4 names each MJCF body's frame after the body (type BODY, which may share
        its name with a joint's JOINT frame, e.g. ``LAnklePitch``) and each site after the site.
        """
        for frame_type in (pin.FrameType.OP_FRAME, pin.FrameType.BODY):
            if self.pin_model.existFrame(name, frame_type):
                return self.pin_model.getFrameId(name, frame_type)
        raise KeyError(f"no site or body {name!r} in the pinocchio model")

    def mj_site_id(self, name: str) -> int:
        """MuJoCo site id of ``name``; KeyError if there is none."""
        sid = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_SITE, name)
        if sid < 0:
            raise KeyError(f"no site {name!r} in the MuJoCo model")
        return sid

    def mj_body_id(self, name: str) -> int:
        """MuJoCo body id of ``name``; KeyError if there is none."""
        bid = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise KeyError(f"no body {name!r} in the MuJoCo model")
        return bid


def _rotation_wxyz(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of a (not necessarily unit) quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(quat_wxyz, dtype=float) / np.linalg.norm(quat_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
