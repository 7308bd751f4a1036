"""The NAO model (models/nao_v5.xml) and robot constants against the published numbers.

The reference is ``../shared/reference/nao_v5_h25.json`` relative to the project root.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot import constants as c
from nao_imitation_env.robot.standing import bodies_touching_floor

PROJECT_ROOT = Path(__file__).resolve().parents[1]
REFERENCE_JSON = PROJECT_ROOT.parent / "shared" / "reference" / "nao_v5_h25.json"
#: The URDF's sole frame is 0.04511 m below the ankle; the model uses FootHeight 0.04519 m.
URDF_SOLE_OFFSET_M = 0.04519 - 0.04511


@pytest.fixture(scope="module")
def ref() -> dict:
    if not REFERENCE_JSON.is_file():
        pytest.fail(f"reference numbers not found: {REFERENCE_JSON}")
    return json.loads(REFERENCE_JSON.read_text())


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def _obj(m: mujoco.MjModel, kind: mujoco.mjtObj, i: int) -> str:
    return mujoco.mj_id2name(m, kind, i)


def _forward(nao: NaoModel, qpos: np.ndarray) -> mujoco.MjData:
    d = mujoco.MjData(nao.mj_model)
    d.qpos[:] = qpos
    mujoco.mj_forward(nao.mj_model, d)
    return d


def _pose(nao: NaoModel, **joints_rad: float) -> np.ndarray:
    qpos = nao.mj_model.qpos0.copy()
    for name, value in joints_rad.items():
        qpos[nao.mj_qpos_idx[c.JOINT_NAMES.index(name)]] = value
    return qpos


def test_committed_xml_equals_a_fresh_generation(ref):
    spec = importlib.util.spec_from_file_location("build_nao_v5", c.MODELS_DIR / "build_nao_v5.py")
    builder = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(builder)
    fresh = builder.build_xml(ref, REFERENCE_JSON.name)
    assert fresh == c.MODEL_XML.read_text(), "run: python models/build_nao_v5.py"


def test_joint_names_order_axes_and_origins(ref, nao):
    m = nao.mj_model
    expected = [n for n in ref["joints"] if n not in ("LHand", "RHand")]
    assert list(c.JOINT_NAMES) == expected
    assert len(c.JOINT_NAMES) == 24
    assert [m.joint(i).name for i in range(m.njnt)] == ["root", *expected]
    assert m.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE and m.jnt_bodyid[0] == nao.mj_body_id(
        "torso"
    )
    for name in expected:
        j = ref["joints"][name]
        jid = m.joint(name).id
        body = m.jnt_bodyid[jid]
        assert m.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE
        assert m.body(body).name == j["child_link"]
        assert m.body(m.body_parentid[body]).name == j["parent_link"]
        axis = np.array(j["axis"]) / np.linalg.norm(j["axis"])
        np.testing.assert_allclose(m.jnt_axis[jid], axis, atol=1e-12, err_msg=name)
        np.testing.assert_allclose(m.body_pos[body], j["origin_xyz"], atol=1e-12, err_msg=name)
        np.testing.assert_allclose(m.body_quat[body], [1, 0, 0, 0], atol=1e-12)
        np.testing.assert_allclose(m.jnt_pos[jid], 0.0, atol=1e-12)
    # The hip axes as NAO_MODEL.md states them (45 deg between y and -z / +z).
    s = math.sqrt(0.5)
    np.testing.assert_allclose(m.joint("LHipYawPitch").axis, [0, s, -s], atol=1e-6)
    np.testing.assert_allclose(m.joint("RHipYawPitch").axis, [0, s, s], atol=1e-6)


def test_joint_position_and_velocity_limits(ref, nao):
    m = nao.mj_model
    for i, name in enumerate(c.JOINT_NAMES):
        j = ref["joints"][name]
        assert m.jnt_limited[m.joint(name).id]
        assert tuple(m.joint(name).range) == (j["lower"], j["upper"])
        assert (c.Q_MIN_RAD[i], c.Q_MAX_RAD[i]) == (j["lower"], j["upper"])
        assert c.V_MAX_RAD_S[i] == j["velocity_limit"]
    assert c.Q_MIN_RAD.shape == c.Q_MAX_RAD.shape == c.V_MAX_RAD_S.shape == (24,)
    assert (c.Q_MIN_RAD < c.Q_MAX_RAD).all()
    # NAO_MODEL.md: 4.16 rad/s on the 201.3-ratio legs joints, 6.40 on the 130.85 ones.
    assert c.V_MAX_RAD_S[c.JOINT_NAMES.index("LHipRoll")] == pytest.approx(4.16, abs=0.005)
    assert c.V_MAX_RAD_S[c.JOINT_NAMES.index("RKneePitch")] == pytest.approx(6.40, abs=0.005)


def test_links_masses_coms_and_inertias(ref, nao):
    m = nao.mj_model
    links = {n: v for n, v in ref["links"].items() if v["mass"] > 1e-4}
    assert len(links) == 25
    bodies = {m.body(i).name for i in range(1, m.nbody)}
    assert bodies == set(links), "bodies must be exactly the 25 physical links"
    for name, link in links.items():
        b = m.body(name)
        assert b.mass[0] == pytest.approx(link["mass"], rel=1e-12), name
        np.testing.assert_allclose(b.ipos, link["com"], atol=1e-12, err_msg=name)
        rot = np.empty(9)
        mujoco.mju_quat2Mat(rot, b.iquat)
        rot = rot.reshape(3, 3)
        inertia = rot @ np.diag(b.inertia) @ rot.T
        i = link["inertia_about_com"]
        expected = np.array(
            [
                [i["ixx"], i["ixy"], i["ixz"]],
                [i["ixy"], i["iyy"], i["iyz"]],
                [i["ixz"], i["iyz"], i["izz"]],
            ]
        )
        np.testing.assert_allclose(inertia, expected, atol=1e-12, rtol=0, err_msg=name)
    total = ref["total_mass"]["urdf_sum_physical_links"]
    assert total == 5.30535
    assert mujoco.mj_getTotalmass(m) == pytest.approx(total, abs=1e-9)
    assert c.TOTAL_MASS_KG == total
    pin_mass = sum(inertia.mass for inertia in nao.pin_model.inertias)
    assert pin_mass == pytest.approx(total, abs=1e-9)


def test_com_and_torso_heights_match_the_published_poses(ref, nao):
    """Zero pose CoM 297.5 mm above the sole (21 mm ahead of the ankle), arms down 276.6 mm,
    torso 333.0 mm; the JSON measures from the URDF sole, 0.08 mm above the model's sole."""
    poses = {
        "zero_pose": _pose(nao),
        "arms_down": _pose(nao, **ref["standing_com"]["arms_down"]["q"]),
    }
    torso, sole = nao.mj_body_id("torso"), nao.mj_site_id("l_sole")
    for key, qpos in poses.items():
        d = _forward(nao, qpos)
        published = ref["standing_com"][key]
        sole_z = d.site_xpos[sole][2]
        com_above = d.subtree_com[torso][2] - sole_z
        assert com_above == pytest.approx(
            published["com_height_above_sole"] + URDF_SOLE_OFFSET_M, abs=1e-5
        ), key
        com_torso = d.subtree_com[torso] - d.xpos[torso]
        np.testing.assert_allclose(com_torso, published["com_in_torso_frame"], atol=1e-5)
    d = _forward(nao, poses["zero_pose"])
    torso_above = d.xpos[torso][2] - d.site_xpos[sole][2]
    assert torso_above == pytest.approx(0.33301 + URDF_SOLE_OFFSET_M, abs=1e-6)
    assert 0.333 == pytest.approx(torso_above, abs=5e-4)  # the 333.0 mm
    # Compile pose = zero pose standing on the floor.
    assert d.site_xpos[sole][2] == pytest.approx(0.0, abs=1e-9)


def test_link_length_constants(ref):
    mm = ref["kinematic_lengths_mm"]
    pairs = {
        "NeckOffsetZ": c.NECK_OFFSET_Z_M,
        "ShoulderOffsetY": c.SHOULDER_OFFSET_Y_M,
        "ShoulderOffsetZ": c.SHOULDER_OFFSET_Z_M,
        "UpperArmLength": c.UPPER_ARM_LENGTH_M,
        "ElbowOffsetY": c.ELBOW_OFFSET_Y_M,
        "LowerArmLength": c.LOWER_ARM_LENGTH_M,
        "HandOffsetX": c.HAND_OFFSET_X_M,
        "HandOffsetZ": c.HAND_OFFSET_Z_M,
        "HipOffsetY": c.HIP_OFFSET_Y_M,
        "HipOffsetZ": c.HIP_OFFSET_Z_M,
        "ThighLength": c.THIGH_LENGTH_M,
        "TibiaLength": c.TIBIA_LENGTH_M,
        "FootHeight": c.FOOT_HEIGHT_M,
    }
    for key, value in pairs.items():
        assert value == pytest.approx(mm[key] / 1000.0, abs=1e-12), key


def test_sole_boxes_on_the_bhuman_rectangle(ref, nao):
    m = nao.mj_model
    rect = next(x for x in ref["foot_sole"]["candidates"] if x["source"].startswith("bhuman/"))
    assert tuple(rect["left_foot_rect"]["x"]) == c.SOLE_X_M
    assert tuple(rect["left_foot_rect"]["y"]) == c.SOLE_Y_LEFT_M
    assert tuple(rect["right_foot_rect"]["y"]) == c.SOLE_Y_RIGHT_M
    for side, y_range in (("left", c.SOLE_Y_LEFT_M), ("right", c.SOLE_Y_RIGHT_M)):
        body = nao.mj_body_id(c.FOOT_BODIES[side])
        geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body]
        assert len(geoms) == 1 and m.geom_type[geoms[0]] == mujoco.mjtGeom.mjGEOM_BOX
        g = geoms[0]
        np.testing.assert_allclose(m.geom_quat[g], [1, 0, 0, 0])
        lo, hi = m.geom_pos[g] - m.geom_size[g], m.geom_pos[g] + m.geom_size[g]
        np.testing.assert_allclose([lo[0], hi[0]], c.SOLE_X_M, atol=1e-12)
        np.testing.assert_allclose([lo[1], hi[1]], y_range, atol=1e-12)
        assert lo[2] == pytest.approx(-c.FOOT_HEIGHT_M, abs=1e-12)
        sole = m.site(c.SOLE_SITES[side])
        np.testing.assert_allclose(sole.pos, [0, 0, -c.FOOT_HEIGHT_M], atol=1e-12)
        centre = m.site(c.SOLE_CENTER_SITES[side])
        expected = [sum(c.SOLE_X_M) / 2, sum(y_range) / 2, -c.FOOT_HEIGHT_M]
        np.testing.assert_allclose(centre.pos, expected, atol=1e-12)
        assert sole.bodyid[0] == centre.bodyid[0] == body


def test_sensor_sites_at_the_published_positions(ref, nao):
    m = nao.mj_model
    imu = m.site(c.IMU_SITE)
    assert m.body(imu.bodyid[0]).name == "torso"
    np.testing.assert_allclose(imu.pos, ref["sensors"]["imu"]["accelerometer"]["xyz"], atol=1e-12)
    words = {"FL": "FrontLeft", "FR": "FrontRight", "RL": "RearLeft", "RR": "RearRight"}
    for side, names in c.FSR_NAMES.items():
        foot = "LFoot" if side == "left" else "RFoot"
        for name in names:
            site = m.site(name)
            assert site.bodyid[0] == nao.mj_body_id(c.FOOT_BODIES[side])
            published = ref["sensors"]["fsr"]["positions"][f"{foot}/FSR/{words[name[-2:]]}"]
            np.testing.assert_allclose(site.pos, published, atol=1e-12)
            # Its touch sensor's zone (a box site) covers the FSR's quadrant of the sole.
            zone = m.site(m.sensor(name).objid[0])
            assert m.sensor(name).type[0] == mujoco.mjtSensor.mjSENS_TOUCH
            inside = np.abs(np.array(published[:2]) - zone.pos[:2]) <= zone.size[:2]
            assert inside.all(), name
    for side in ("left", "right"):
        hand = m.site(c.HAND_SITES[side])
        assert m.body(hand.bodyid[0]).name == ("l_wrist" if side == "left" else "r_wrist")
        np.testing.assert_allclose(hand.pos, [c.HAND_OFFSET_X_M, 0, -c.HAND_OFFSET_Z_M])


def test_sensors_cover_joints_imu_and_fsrs(nao):
    m = nao.mj_model
    by_type: dict[int, list[str]] = {}
    for i in range(m.nsensor):
        by_type.setdefault(int(m.sensor_type[i]), []).append(m.sensor(i).name)
    jointpos = [
        _obj(m, mujoco.mjtObj.mjOBJ_JOINT, m.sensor(n).objid[0])
        for n in by_type[mujoco.mjtSensor.mjSENS_JOINTPOS]
    ]
    assert jointpos == list(c.JOINT_NAMES)
    for kind in (mujoco.mjtSensor.mjSENS_GYRO, mujoco.mjtSensor.mjSENS_ACCELEROMETER):
        (name,) = by_type[kind]
        assert m.sensor(name).objid[0] == nao.mj_site_id(c.IMU_SITE)
    (quat,) = by_type[mujoco.mjtSensor.mjSENS_FRAMEQUAT]
    assert m.sensor(quat).objid[0] == nao.mj_site_id(c.IMU_SITE)
    fsr = [n for names in c.FSR_NAMES.values() for n in names]
    assert by_type[mujoco.mjtSensor.mjSENS_TOUCH] == fsr


def test_hip_coupling_and_actuators(nao):
    m = nao.mj_model
    assert m.neq == 1 and m.eq_type[0] == mujoco.mjtEq.mjEQ_JOINT
    assert _obj(m, mujoco.mjtObj.mjOBJ_JOINT, m.eq_obj1id[0]) == "RHipYawPitch"
    assert _obj(m, mujoco.mjtObj.mjOBJ_JOINT, m.eq_obj2id[0]) == "LHipYawPitch"
    np.testing.assert_array_equal(m.eq_data[0][:5], [0, 1, 0, 0, 0])  # q_R = 0 + 1 * q_L
    assert m.nu == 23
    assert [m.actuator(i).name for i in range(m.nu)] == list(c.ACTUATOR_NAMES)
    for i, name in enumerate(c.ACTUATOR_NAMES):
        act = m.actuator(i)
        assert _obj(m, mujoco.mjtObj.mjOBJ_JOINT, act.trnid[0]) == name
        np.testing.assert_array_equal(act.ctrlrange, m.joint(name).range)
        assert act.ctrllimited[0] and act.forcelimited[0]
        kp = act.gainprm[0]
        assert kp > 0 and act.biasprm[1] == -kp  # a position servo
        assert act.forcerange[0] == -act.forcerange[1] > -20.0
    # Legs carry the body: at least the Webots V5 torques (9.8 / 14.8 N m).
    assert m.actuator("LKneePitch").forcerange[1] == pytest.approx(9.8)
    assert m.actuator("LHipRoll").forcerange[1] == pytest.approx(14.8)
    for i in range(1, m.njnt):
        assert m.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE
        dof = m.jnt_dofadr[i]
        assert m.dof_damping[dof] > 0 and m.dof_armature[dof] > 0


def test_stand_keyframe_is_a_natural_standing_posture(nao):
    m = nao.mj_model
    key = m.key("stand")
    d = _forward(nao, nao.stand_qpos())
    q = nao.stand_joints_rad()
    assert (c.Q_MIN_RAD <= q).all() and (q <= c.Q_MAX_RAD).all()
    np.testing.assert_allclose(key.ctrl, nao.ctrl_from_joints(q))
    assert q[c.JOINT_NAMES.index("LHipYawPitch")] == q[c.JOINT_NAMES.index("RHipYawPitch")]
    knees = q[[c.JOINT_NAMES.index("LKneePitch"), c.JOINT_NAMES.index("RKneePitch")]]
    assert ((0.2 <= knees) & (knees <= 0.8)).all(), "knees slightly bent"
    torso = nao.mj_body_id("torso")
    assert d.xmat[torso][8] == pytest.approx(1.0, abs=1e-9), "torso upright"
    for side in ("left", "right"):
        foot = nao.mj_body_id(c.FOOT_BODIES[side])
        np.testing.assert_allclose(d.xmat[foot], np.eye(3).ravel(), atol=1e-9)  # flat
        assert d.site_xpos[nao.mj_site_id(c.SOLE_SITES[side])][2] == pytest.approx(0, abs=1e-6)
        hand_z = d.site_xpos[nao.mj_site_id(c.HAND_SITES[side])][2]
        shoulder_z = d.xpos[nao.mj_body_id("LShoulder" if side == "left" else "RShoulder")][2]
        assert hand_z < shoulder_z - 0.1, "arms down"
    # CoM over the feet: inside the soles' x range with margin, between the feet in y.
    com = d.subtree_com[torso]
    left = d.xpos[nao.mj_body_id("l_ankle")]
    assert left[0] + c.SOLE_X_M[0] + 0.03 < com[0] < left[0] + c.SOLE_X_M[1] - 0.03
    assert abs(com[1]) < 0.005
    # Only the sole boxes touch anything: the floor, 4 corners each.
    pairs = {
        (m.body(m.geom_bodyid[x.geom1]).name, m.body(m.geom_bodyid[x.geom2]).name)
        for x in d.contact[: d.ncon]
    }
    assert pairs <= {("world", "l_ankle"), ("world", "r_ankle")}


def test_no_self_contact_in_zero_and_stand_poses_but_every_body_can_touch_the_floor(nao):
    m = nao.mj_model
    for qpos in (m.qpos0.copy(), nao.stand_qpos()):
        qpos[2] += 0.01  # lifted: any contact is between robot geoms
        d = _forward(nao, qpos)
        assert d.ncon == 0, [(m.geom(x.geom1).name, m.geom(x.geom2).name) for x in d.contact]
    floor = m.geom("floor").id
    for g in range(m.ngeom):
        if g == floor:
            continue
        assert (m.geom_contype[g] & m.geom_conaffinity[floor]) or (
            m.geom_contype[floor] & m.geom_conaffinity[g]
        ), m.geom(g).name
    # Lying on its back just above the floor: torso, head and limbs, not only feet, touch it.
    qpos = nao.stand_qpos()
    qpos[3:7] = [math.cos(-math.pi / 4), 0, math.sin(-math.pi / 4), 0]  # pitched back 90 deg
    qpos[2] = 0.045
    d = _forward(nao, qpos)
    touching = {m.body(b).name for b in bodies_touching_floor(m, d)}
    assert {"torso", "Head"} <= touching
