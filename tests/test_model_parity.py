"""MuJoCo and pinocchio load the same MJCF and agree on kinematics, CoM and Jacobians.

50 random configurations (seeded): base anywhere in any orientation, joints anywhere in their
ranges, random velocities. Positions agree within 1e-9 m, Jacobians within 1e-8.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot import constants as c

N_CONFIGS = 50
POS_TOL_M = 1e-9
JAC_TOL = 1e-8
EFFECTOR_SITES = (*c.HAND_SITES.values(), *c.SOLE_SITES.values())


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def random_state(nao: NaoModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo (qpos, qvel): random base pose and twist, joints uniform in their ranges."""
    qpos = np.zeros(nao.mj_model.nq)
    qpos[0:3] = rng.uniform(-1.0, 1.0, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    qpos[nao.mj_qpos_idx] = rng.uniform(c.Q_MIN_RAD, c.Q_MAX_RAD)
    qvel = rng.normal(size=nao.mj_model.nv)
    return qpos, qvel


def states(nao: NaoModel):
    rng = np.random.default_rng(20240607)
    return [random_state(nao, rng) for _ in range(N_CONFIGS)]


def test_joint_names_and_frames_match(nao):
    pm = nao.pin_model
    assert list(pm.names) == ["universe", "root", *c.JOINT_NAMES]
    assert pm.nq == nao.mj_model.nq == 31 and pm.nv == nao.mj_model.nv == 30
    assert isinstance(pm.joints[1].extract(), pin.JointModelFreeFlyer)
    m = nao.mj_model
    for b in range(1, m.nbody):
        frame = pm.frames[nao.pin_frame_id(m.body(b).name)]
        assert frame.type == pin.FrameType.BODY
    for s in range(m.nsite):
        frame = pm.frames[nao.pin_frame_id(m.site(s).name)]
        assert frame.type == pin.FrameType.OP_FRAME
        assert pm.names[frame.parentJoint] == m.joint(m.body(m.site_bodyid[s]).jntadr[0]).name
    # A body and a joint may share a name (LAnklePitch): the lookup picks the body frame.
    assert pm.frames[nao.pin_frame_id("LAnklePitch")].type == pin.FrameType.BODY
    with pytest.raises(KeyError):
        nao.pin_frame_id("no_such_frame")


def test_vector_maps_round_trip_and_index_the_same_joints(nao):
    rng = np.random.default_rng(1)
    for qpos, qvel in states(nao)[:10]:
        q = nao.q_from_qpos(qpos)
        v = nao.v_from_qvel(qpos, qvel)
        np.testing.assert_allclose(nao.qpos_from_q(q), qpos, atol=1e-15)
        np.testing.assert_allclose(nao.qvel_from_v(q, v), qvel, atol=1e-14)
        np.testing.assert_array_equal(q[nao.pin_q_idx], qpos[nao.mj_qpos_idx])
        np.testing.assert_allclose(nao.velocity_map(qpos) @ qvel, v, atol=1e-14)
        # pinocchio quaternion (x, y, z, w) vs MuJoCo (w, x, y, z).
        np.testing.assert_allclose(q[3:7], [*qpos[4:7], qpos[3]], atol=1e-15)
    # A non-unit MuJoCo quaternion (allowed in qpos) is normalised for pinocchio.
    qpos, _ = random_state(nao, rng)
    qpos[3:7] *= 3.0
    assert np.linalg.norm(nao.q_from_qpos(qpos)[3:7]) == pytest.approx(1.0, abs=1e-15)


def test_body_positions_orientations_and_com_agree(nao):
    m, pm = nao.mj_model, nao.pin_model
    d, pd = mujoco.MjData(m), pm.createData()
    body_frames = [nao.pin_frame_id(m.body(b).name) for b in range(m.nbody)[1:]]
    site_frames = [nao.pin_frame_id(m.site(s).name) for s in range(m.nsite)]
    for qpos, _ in states(nao):
        d.qpos[:] = qpos
        mujoco.mj_forward(m, d)
        q = nao.q_from_qpos(qpos)
        pin.framesForwardKinematics(pm, pd, q)
        for b, f in enumerate(body_frames, start=1):
            np.testing.assert_allclose(pd.oMf[f].translation, d.xpos[b], atol=POS_TOL_M)
            np.testing.assert_allclose(pd.oMf[f].rotation.ravel(), d.xmat[b], atol=JAC_TOL)
        for s, f in enumerate(site_frames):
            np.testing.assert_allclose(pd.oMf[f].translation, d.site_xpos[s], atol=POS_TOL_M)
        com = pin.centerOfMass(pm, pd, q)
        np.testing.assert_allclose(com, d.subtree_com[nao.mj_body_id("torso")], atol=POS_TOL_M)


def test_hand_and_foot_jacobians_agree(nao):
    """J_mj (w.r.t. qvel) = J_pin (w.r.t. v, LOCAL_WORLD_ALIGNED) @ T, v = T qvel."""
    m, pm = nao.mj_model, nao.pin_model
    d, pd = mujoco.MjData(m), pm.createData()
    jacp, jacr = np.zeros((3, m.nv)), np.zeros((3, m.nv))
    for qpos, qvel in states(nao):
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(m, d)
        q, v = nao.q_from_qpos(qpos), nao.v_from_qvel(qpos, qvel)
        pin.forwardKinematics(pm, pd, q, v)
        pin.computeJointJacobians(pm, pd, q)
        pin.updateFramePlacements(pm, pd)
        t = nao.velocity_map(qpos)
        for site in EFFECTOR_SITES:
            mujoco.mj_jacSite(m, d, jacp, jacr, nao.mj_site_id(site))
            frame = nao.pin_frame_id(site)
            j_pin = pin.getFrameJacobian(pm, pd, frame, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(j_pin[:3] @ t, jacp, atol=JAC_TOL, err_msg=site)
            np.testing.assert_allclose(j_pin[3:] @ t, jacr, atol=JAC_TOL, err_msg=site)
            # The mapped velocities give the same site velocity in both libraries.
            vel = pin.getFrameVelocity(pm, pd, frame, pin.LOCAL_WORLD_ALIGNED)
            np.testing.assert_allclose(vel.linear, jacp @ qvel, atol=JAC_TOL, err_msg=site)
            np.testing.assert_allclose(vel.angular, jacr @ qvel, atol=JAC_TOL, err_msg=site)
        # CoM Jacobian as well (the balance task uses it).
        jac_com = np.zeros((3, m.nv))
        mujoco.mj_jacSubtreeCom(m, d, jac_com, nao.mj_body_id("torso"))
        np.testing.assert_allclose(pin.jacobianCenterOfMass(pm, pd, q) @ t, jac_com, atol=JAC_TOL)


def test_velocity_maps_agree_with_integration(nao):
    """Integrating qvel in MuJoCo and the mapped v in pinocchio reaches the same configuration:
    checks the world-frame (MuJoCo) vs local-frame (pinocchio) base velocity independently."""
    m, pm = nao.mj_model, nao.pin_model
    dt = 1e-3
    for qpos, qvel in states(nao)[:20]:
        qpos_next = qpos.copy()
        mujoco.mj_integratePos(m, qpos_next, qvel, dt)
        q_next = pin.integrate(pm, nao.q_from_qpos(qpos), nao.v_from_qvel(qpos, qvel) * dt)
        # pinocchio integrates on SE(3) (screw motion), MuJoCo position and rotation apart:
        # they differ at second order in dt.
        np.testing.assert_allclose(nao.qpos_from_q(q_next), qpos_next, atol=5 * dt**2)
        # A pure translation of the base in the world x direction, seen by both.
        qvel_x = np.zeros(m.nv)
        qvel_x[0] = 1.0
        q_next = pin.integrate(pm, nao.q_from_qpos(qpos), nao.v_from_qvel(qpos, qvel_x) * dt)
        np.testing.assert_allclose(q_next[:3] - qpos[:3], [dt, 0, 0], atol=1e-15)
