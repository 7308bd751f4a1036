"""Physics stays sane at the model's timestep: perturbed starts settle, falls come to rest.

Energy bookkeeping: E = kinetic + gravity potential + servo spring energy 1/2 kp (q - q_ref)^2.
Joint damping, friction loss and contacts only remove energy, so E must never grow (beyond
round-off and the soft contacts' own small spring energy) while no servo saturates.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot import constants as c
from nao_imitation_env.robot.standing import bodies_touching_floor

#: MuJoCo warnings that mean the simulation misbehaved.
BAD_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_CONTACTFULL,
    mujoco.mjtWarning.mjWARN_CNSTRFULL,
)


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def start(nao: NaoModel, rng: np.random.Generator, joint_offset_rad: float, qvel_scale: float):
    m = mujoco.MjModel.from_xml_path(str(c.SCENE_XML))
    m.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_ENERGY
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("stand").id)
    q = nao.stand_joints_rad() + rng.uniform(-joint_offset_rad, joint_offset_rad, c.N_JOINTS)
    q[c.JOINT_NAMES.index("RHipYawPitch")] = q[c.JOINT_NAMES.index("LHipYawPitch")]
    d.qpos[nao.mj_qpos_idx] = np.clip(q, c.Q_MIN_RAD, c.Q_MAX_RAD)
    d.qpos[2] += 0.01  # dropped from 1 cm, so the feet land
    d.qvel[6:] = rng.normal(scale=qvel_scale, size=m.nv - 6)
    hips = [nao.mj_qvel_idx[c.JOINT_NAMES.index(n)] for n in c.HIP_YAW_PITCH_PAIR]
    d.qvel[hips[1]] = d.qvel[hips[0]]  # consistent with the coupling constraint
    d.ctrl[:] = nao.ctrl_from_joints(nao.stand_joints_rad())
    mujoco.mj_forward(m, d)
    return m, d


def energy_j(nao: NaoModel, m: mujoco.MjModel, d: mujoco.MjData) -> float:
    """E (J) of the state d.energy was computed for (after mj_forward or mj_step1)."""
    kp = m.actuator_gainprm[:, 0]
    q_act = d.qpos[nao.mj_qpos_idx][nao.ctrl_joint_idx]
    return float(d.energy.sum() + 0.5 * (kp * (q_act - d.ctrl) ** 2).sum())


def assert_no_warnings(d: mujoco.MjData) -> None:
    for w in BAD_WARNINGS:
        assert d.warning[w].number == 0, mujoco.mjtWarning(w).name


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_perturbed_start_settles_without_energy_gain(nao, seed):
    m, d = start(nao, np.random.default_rng(seed), joint_offset_rad=0.05, qvel_scale=0.5)
    e0 = energy_j(nao, m, d)
    e_max = e0
    for _ in range(int(3.0 / m.opt.timestep)):
        # mj_step1 computes d.energy for the current state; read it before mj_step2 integrates.
        mujoco.mj_step1(m, d)
        e_max = max(e_max, energy_j(nao, m, d))
        mujoco.mj_step2(m, d)
    assert np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()
    assert_no_warnings(d)
    # 1 mJ: soft contacts store a little spring energy that d.energy does not count.
    assert e_max <= e0 + 1e-3, f"energy grew by {e_max - e0:.4f} J"
    assert d.energy[1] < 1e-4, "still moving after 3 s"  # kinetic energy, J
    # It recovered: standing on its feet only.
    feet = {nao.mj_body_id(b) for b in c.FOOT_BODIES.values()}
    assert bodies_touching_floor(m, d) == feet
    assert d.xpos[nao.mj_body_id("torso")][2] > 0.30


def test_a_fall_comes_to_rest_without_blowing_up(nao):
    m, d = start(nao, np.random.default_rng(7), joint_offset_rad=0.0, qvel_scale=0.0)
    d.qvel[1] = 1.5  # sideways shove, m/s (world frame)
    peak_speed = 0.0
    for _ in range(int(4.0 / m.opt.timestep)):
        mujoco.mj_step(m, d)
        peak_speed = max(peak_speed, float(np.abs(d.qvel).max()))
    assert np.isfinite(d.qpos).all()
    assert_no_warnings(d)
    assert peak_speed < 50.0  # rad/s or m/s: nothing flies off
    assert d.energy[1] < 1e-3, "still moving 4 s after the fall"
    assert d.xpos[nao.mj_body_id("torso")][2] < 0.20
    others = bodies_touching_floor(m, d) - {nao.mj_body_id(b) for b in c.FOOT_BODIES.values()}
    assert others, "after a fall, bodies other than the feet lie on the floor"


def test_right_hip_yaw_pitch_follows_the_left_servo(nao):
    """One actuator drives both HipYawPitch joints through the equality constraint."""
    m, d = start(nao, np.random.default_rng(0), joint_offset_rad=0.0, qvel_scale=0.0)
    target = nao.stand_joints_rad()
    left, right = (c.JOINT_NAMES.index(n) for n in c.HIP_YAW_PITCH_PAIR)
    target[left] = target[right] = -0.15
    d.ctrl[:] = nao.ctrl_from_joints(target)
    for _ in range(int(1.5 / m.opt.timestep)):
        mujoco.mj_step(m, d)
    q = d.qpos[nao.mj_qpos_idx]
    assert q[left] == pytest.approx(-0.15, abs=0.02)
    assert q[right] == pytest.approx(q[left], abs=1e-3)
