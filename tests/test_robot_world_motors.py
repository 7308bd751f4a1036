"""The robot-like world's motors, soles and floor: torque-speed lines, the battery, heating and
the hot derating, the sole outline and its rounded rims, the carpet; each there, deterministic
under the seed, and absent from the nominal world."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nao_imitation_env.control.state import JointCommand
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot.constants import JOINT_NAMES, V_MAX_RAD_S
from nao_imitation_env.transport.mujoco_sim import MujocoTransport
from nao_imitation_env.transport.robot_world import MotorHeat, RobotWorldRanges

#: Every drawn deviation at the model's value but the ones a test names.
NEUTRAL = RobotWorldRanges(
    latency_s=(0.02, 0.02),
    stiffness_scale=(1.0, 1.0),
    leg_stiffness_scale=(1.0, 1.0),
    lag_scale=(1.0, 1.0),
    motor_start_c=(25.0, 25.0),
    mass_scale=(1.0, 1.0),
    com_offset_m=0.0,
    friction=(1.0, 1.0),
    floor_timeconst_s=(0.02, 0.02),
    backlash_rad=(0.0, 0.0),
    push_force_n=(0.0, 0.0),
    battery_scale=(1.0, 1.0),
    sole_front_m=(0.114, 0.114),  # B-Human's outline, the model's
    sole_back_m=(0.048, 0.048),
    sole_inner_m=(0.038, 0.038),
    sole_outer_m=(0.048, 0.048),
    sole_edge_radius_m=(0.0, 0.0),
)


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


def hold(sim, q, ticks):
    for _ in range(ticks):
        sim.send(JointCommand(sim.time_s, q))
        sim.wait_next_tick()


def peak_speed(nao, world, joint, step_rad, ticks=25):
    """Largest |dq| of ``joint`` after a step of its target on the standing robot, rad/s."""
    sim = MujocoTransport(nao, seed=0, world=world, joint_velocities=True)
    q = nao.stand_joints_rad()
    q[JOINT_NAMES.index(joint)] += step_rad
    j = JOINT_NAMES.index(joint)
    peak = 0.0
    for _ in range(ticks):
        hold(sim, q, 1)
        peak = max(peak, abs(float(sim.read_state().dq_rad_s[j])))
    return peak


@pytest.mark.parametrize("joint, step_rad", [("LHipRoll", 0.4), ("RAnkleRoll", -0.3)])
def test_a_saturated_leg_servo_turns_no_faster_than_its_no_load_speed(nao, joint, step_rad):
    v_max = float(V_MAX_RAD_S[JOINT_NAMES.index(joint)])
    nominal = peak_speed(nao, None, joint, step_rad)
    robot = peak_speed(nao, NEUTRAL, joint, step_rad)
    assert nominal > 1.15 * v_max  # the model's servo overshoots the published limit
    assert robot <= 1.02 * v_max
    assert robot > 0.6 * v_max  # saturated, not stalled
    # A flat battery lowers the no-load speed with the voltage.
    flat = peak_speed(nao, replace(NEUTRAL, battery_scale=(0.86, 0.86)), joint, step_rad)
    assert flat <= 1.02 * 0.86 * v_max and flat < robot


def test_below_saturation_the_servo_damping_is_the_models(nao):
    """The torque-speed line moves damping from the servo to the joint, the sum unchanged."""
    nominal = nao.mj_model
    sim = MujocoTransport(nao, seed=4, world=replace(NEUTRAL, lag_scale=(0.7, 1.3)))
    m, w = sim.model, sim.world
    dofs = m.jnt_dofadr[m.actuator_trnid[:, 0]]
    total = m.dof_damping[dofs] - m.actuator_biasprm[:, 2]
    expected = (nominal.dof_damping[dofs] - nominal.actuator_biasprm[:, 2]) * w.lag_scale
    np.testing.assert_allclose(total, expected, rtol=1e-12)
    # ... and the joint carries at least the motor's back-EMF damping, stall torque / no-load speed.
    names = [n for n in JOINT_NAMES if n != "RHipYawPitch"]
    v_max = np.array([V_MAX_RAD_S[JOINT_NAMES.index(n)] for n in names])
    assert np.all(m.dof_damping[dofs] >= nominal.actuator_forcerange[:, 1] / v_max - 1e-12)


def test_motor_heat_rises_with_torque_squared_and_derates_hot_joints():
    heat = MotorHeat(np.array([25.0, 25.0, 80.0]), np.array([10.0, 10.0, 10.0]))
    nominal_nm = MotorHeat.NOMINAL_OVER_STALL * 10.0
    for _ in range(60 * 50 * 5):  # 5 time constants at 50 Hz
        heat.step(np.array([nominal_nm, 0.5 * nominal_nm, 0.0]), 0.02)
    t = heat.temperature_c
    assert t[0] == pytest.approx(25.0 + 60.0, abs=0.5)  # the winding's limit at nominal torque
    assert t[1] == pytest.approx(25.0 + 15.0, abs=0.2)  # a quarter of the loss
    assert t[2] == pytest.approx(25.0, abs=0.5)  # unloaded, it cools to the room
    heat.temperature_c[:] = (55.0, 67.5, 90.0)
    np.testing.assert_allclose(heat.derating(), [1.0, 0.85, 0.7])


def test_knee_motors_heat_in_a_crouch_and_lose_stiffness_past_hot(nao):
    world = replace(NEUTRAL, motor_start_c=(59.5, 59.5))
    crouch = nao.stand_joints_rad()
    for side in "LR":
        crouch[JOINT_NAMES.index(side + "KneePitch")] += 1.0
        crouch[JOINT_NAMES.index(side + "HipPitch")] -= 0.5
        crouch[JOINT_NAMES.index(side + "AnklePitch")] -= 0.5
    runs = []
    for _ in range(2):
        sim = MujocoTransport(nao, seed=2, world=world)
        kp_start = sim.model.actuator_gainprm[:, 0].copy()
        hold(sim, crouch, 150)
        runs.append((sim._heat.temperature_c.copy(), sim.model.actuator_gainprm[:, 0].copy()))
    temps, kp = runs[0]
    np.testing.assert_array_equal(temps, runs[1][0])  # deterministic
    legs = sim._leg_servos
    knees = [i for i, n in enumerate(JOINT_NAMES) if n.endswith("KneePitch")]
    knees = [k - (k > JOINT_NAMES.index("RHipYawPitch")) for k in knees]  # actuator order
    assert np.all(temps[knees] > 60.0)  # the knees carry the body: they heat past hot
    assert np.all(temps[~legs] < 59.5)  # the arms, idle, cool
    hotter = temps > 60.0
    np.testing.assert_array_less(kp[hotter], kp_start[hotter])
    np.testing.assert_array_equal(kp[~hotter], kp_start[~hotter])
    # The nominal world has no heat: its gains never change.
    nominal = MujocoTransport(nao, seed=2)
    hold(nominal, nao.stand_joints_rad(), 20)
    np.testing.assert_array_equal(nominal.model.actuator_gainprm, nao.mj_model.actuator_gainprm)


def test_rounded_sole_rims_move_the_contact_and_the_support_polygon_inward(nao):
    radius = 0.006
    world = replace(NEUTRAL, sole_edge_radius_m=(radius, radius))
    robot = MujocoTransport(nao, seed=1, world=world)
    nominal = MujocoTransport(nao, seed=1)
    for sim in (robot, nominal):
        hold(sim, nao.stand_joints_rad(), 10)
    geom = robot._sole_geoms[0]
    np.testing.assert_allclose(
        robot.model.geom_size[geom, 0:2], nao.mj_model.geom_size[geom, 0:2] - radius
    )
    # The ground truth's polygon is the flat part of the sole: radius inside the outline.
    outline = nominal.ground_truth().sole_corners_world_m
    flat = robot.ground_truth().sole_corners_world_m
    inward = np.linalg.norm(outline - flat, axis=2)  # each corner, r along both sole axes
    np.testing.assert_allclose(inward, radius * np.sqrt(2.0), atol=3e-4)

    # Leaned forward by a steady shove, the feet tip over the flat part's front edge: the CoP
    # goes as far as the rigid box's toe in the model, a radius less on rubber soles.
    def cop_lead(sim):
        sim.apply_force(np.array([12.0, 0.0, 0.0]))
        lead = []
        for _ in range(15):
            hold(sim, nao.stand_joints_rad(), 1)
            truth = sim.ground_truth()
            lead.append(truth.cop_world_m[0])
        return max(lead), float(outline[:, :, 0].max())

    robot_cop, toe = cop_lead(robot)
    nominal_cop, _ = cop_lead(nominal)
    assert nominal_cop > toe - 0.003
    assert robot_cop < nominal_cop - 0.6 * radius


def test_a_drawn_sole_outline_moves_the_contact_box_and_the_fsrs_still_weigh_the_robot(nao):
    exact = dict(fsr_gain=(1.0, 1.0), fsr_offset_n=0.0, fsr_noise_n=0.0, fsr_dropout=(0.0, 0.0))
    webots = replace(
        NEUTRAL,
        sole_front_m=(0.0935, 0.0935),
        sole_back_m=(0.0535, 0.0535),
        sole_inner_m=(0.0375, 0.0375),
        sole_outer_m=(0.0515, 0.0515),
        **exact,
    )
    sim = MujocoTransport(nao, seed=0, world=webots)
    hold(sim, nao.stand_joints_rad(), 25)
    left, right = sim._sole_geoms
    np.testing.assert_allclose(sim.model.geom_size[left, 0:2], [0.0735, 0.0445])
    np.testing.assert_allclose(sim.model.geom_pos[left, 0:2], [0.02, 0.007])
    np.testing.assert_allclose(sim.model.geom_pos[right, 0:2], [0.02, -0.007])
    truth = sim.ground_truth()
    # The toe is 20.5 mm shorter than B-Human's: the support polygon is too.
    length = np.linalg.norm(truth.sole_corners_world_m[0, 1] - truth.sole_corners_world_m[0, 0])
    assert length == pytest.approx(0.147, abs=1e-4)
    state = sim.read_state()
    measured = np.array([state.fsr_left_n.sum(), state.fsr_right_n.sum()])
    np.testing.assert_allclose(measured, truth.foot_force_n, rtol=1e-6)
    assert truth.foot_force_n.sum() > 45.0


def test_on_a_carpet_the_standing_robot_sinks_deeper(nao):
    def sink_mm(timeconst_s):
        sim = MujocoTransport(
            nao, seed=0, world=replace(NEUTRAL, floor_timeconst_s=(timeconst_s,) * 2)
        )
        hold(sim, nao.stand_joints_rad(), 40)
        sim.ground_truth()  # contacts of this tick
        floor = sim._floor_geom
        assert sim.model.geom_solref[floor, 0] == timeconst_s
        return -1000.0 * float(np.min(sim.data.contact.dist))

    hard, carpet = sink_mm(0.02), sink_mm(0.06)
    assert hard < 0.5 and carpet > 3.0 * hard, (hard, carpet)
    nominal = MujocoTransport(nao, seed=0)
    np.testing.assert_array_equal(nominal.model.geom_solref, nao.mj_model.geom_solref)
    np.testing.assert_array_equal(nominal.model.geom_priority, nao.mj_model.geom_priority)


def test_new_effects_are_drawn_per_seed_and_recorded(nao):
    a = MujocoTransport(nao, seed=9, world=RobotWorldRanges()).world
    b = MujocoTransport(nao, seed=9, world=RobotWorldRanges()).world
    c = MujocoTransport(nao, seed=10, world=RobotWorldRanges()).world
    assert a.battery_scale == b.battery_scale and a.sole_edge_radius_m == b.sole_edge_radius_m
    np.testing.assert_array_equal(a.motor_start_c, b.motor_start_c)
    assert a.battery_scale != c.battery_scale
    assert 0.002 <= a.sole_edge_radius_m <= 0.006
    assert 0.0935 <= a.sole_edges_m[0] <= 0.114 and 0.048 <= a.sole_edges_m[1] <= 0.054
    assert np.all((25.0 <= a.motor_start_c) & (a.motor_start_c <= 70.0))
    summary = a.summary()
    assert 0.02 <= a.floor_timeconst_s <= 0.06 and a.floor_timeconst_s != c.floor_timeconst_s
    keys = {"battery_scale", "sole_edges_mm", "sole_edge_radius_mm", "floor_timeconst_ms"}
    assert keys | {"hot_joints"} <= set(summary)
