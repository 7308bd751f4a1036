"""The environment step's shortcuts give the same numbers, bit for bit, as the direct ways:
the CoM preview as interpolating whole frames, the per-tick metrics as recomputing them from
the ground truth and the controller's targets."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from conftest import PROJECT_ROOT

import nao_imitation_env.envs  # noqa: F401  (registers NaoImitation-v0)
from nao_imitation_env.evaluation.episode import _metric_targets
from nao_imitation_env.evaluation.metrics import TICK_METRIC_NAMES, measured_support_polygon
from nao_imitation_env.evaluation.takes import bundled_takes
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.policy.observation import (
    _NAO_HIP_HEIGHT_M,
    _PELVIS,
    PREVIEW_S,
    ComPreview,
)


def preview_from_frames(take, t_take: float) -> np.ndarray:
    """The preview from whole interpolated frames (``Take.frame_at``)."""
    floor = float(take.positions[0, :, 2].min())
    hip = float(take.positions[0, _PELVIS, 2]) - floor
    ratio = _NAO_HIP_HEIGHT_M / hip if hip > 0.05 else 0.0
    now = take.frame_at(t_take)
    w, x, y, z = now.orientations_wxyz[_PELVIS]
    yaw = math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))
    c, s = math.cos(-yaw), math.sin(-yaw)
    rot = np.array([[c, -s], [s, c]])
    out = np.zeros(6)
    for k, ahead in enumerate(PREVIEW_S):
        d = (take.frame_at(t_take + ahead).com_world_m[:2] - now.com_world_m[:2]) @ rot.T
        out[2 * k : 2 * k + 2] = ratio * d
    return out


def test_com_preview_equals_interpolating_whole_frames():
    for path in bundled_takes():
        take = read_mvnx(path)
        preview = ComPreview(take)
        times = np.concatenate(
            [np.linspace(-0.3, take.times[-1] + 0.4, 60), take.times[:10], take.times[-3:]]
        )
        for t in times:
            np.testing.assert_array_equal(preview.at(t), preview_from_frames(take, t))


def tick_metrics_from_truth(loop) -> dict:
    """This tick's metrics recomputed from the ground truth and the controller's targets."""
    truth = loop.truth
    targets = _metric_targets(loop.controller.last, loop.to_world)
    out = dict.fromkeys(TICK_METRIC_NAMES)
    hands = targets.get("hand_targets_world_m")
    if hands is not None:
        err = np.linalg.norm(truth.hand_world_m - hands, axis=1)
        err = err[np.isfinite(err)]
        if err.size:
            out["hand_error_mm"] = 1000.0 * float(err.mean())
    swing, side = targets.get("swing_foot_target_world_m"), targets.get("swing_side")
    if swing is not None and side in ("left", "right"):
        err = float(np.linalg.norm(truth.sole_world_m[0 if side == "left" else 1] - swing))
        out["foot_error_mm"] = 1000.0 * err if math.isfinite(err) else None
    q_human = targets.get("q_human_rad")
    if q_human is not None:
        diff = truth.q_rad - np.asarray(q_human, dtype=float)
        diff = diff[np.isfinite(diff)]
        if diff.size:
            out["joint_rmse_deg"] = math.degrees(math.sqrt(float(diff @ diff) / diff.size))
    com_ref = targets.get("com_ref_world_m")
    if com_ref is not None:
        err = float(np.linalg.norm(truth.com_world_m[:2] - np.asarray(com_ref)[:2]))
        out["com_error_mm"] = 1000.0 * err if math.isfinite(err) else None
    polygon = measured_support_polygon(truth)
    if polygon is not None and np.all(np.isfinite(truth.cop_world_m)):
        out["zmp_margin_mm"] = 1000.0 * float(polygon.signed_distance(truth.cop_world_m))
    return out


def test_tick_metrics_in_info_equal_recomputing_them_from_the_ground_truth():
    kick = PROJECT_ROOT / "mocap" / "demo" / "kick.mvnx"  # single support: swing foot too
    env = gym.make("NaoImitation-v0", takes=[kick], speed_range=(2.0, 2.0))
    rng = np.random.default_rng(0)
    try:
        env.reset(seed=4)
        loop = env.unwrapped.loop
        seen = set()
        for _ in range(150):
            _, _, terminated, truncated, info = env.step(rng.uniform(-1, 1, 2))
            expected = tick_metrics_from_truth(loop)
            assert {k: info[k] for k in TICK_METRIC_NAMES} == expected
            seen |= {k for k, v in expected.items() if v is not None}
            if terminated or truncated:
                break
        assert seen == set(TICK_METRIC_NAMES)  # every metric was exercised
    finally:
        env.close()


def test_physics_ticks_without_sensors_in_the_substeps_equal_plain_mujoco_steps():
    """MujocoTransport skips the sensors in its substeps; the trajectory and the readings after
    each tick are those of plain ``mj_step`` with every sensor computed."""
    import mujoco

    from nao_imitation_env.control.state import JointCommand
    from nao_imitation_env.robot.model import NaoModel
    from nao_imitation_env.transport.mujoco_sim import MujocoTransport, Perturbations

    nao = NaoModel.load()
    start = Perturbations(base_xy_m=0.01, base_yaw_rad=0.1, joint_offset_rad=0.02)
    sim = MujocoTransport(nao, seed=3, perturbations=start)
    model, data = sim.model, mujoco.MjData(sim.model)
    mujoco.mj_copyData(data, model, sim.data)
    rng = np.random.default_rng(3)
    stand = nao.stand_joints_rad()
    for _ in range(40):
        q_cmd = stand + rng.uniform(-0.05, 0.05, stand.shape)
        sim.send(JointCommand(time_s=sim.time_s, q_cmd_rad=q_cmd))
        data.ctrl[:] = sim.data.ctrl
        sim.wait_next_tick()
        mujoco.mj_step(model, data, nstep=sim.substeps)
        sim.read_state()
        mujoco.mj_forward(model, data)
        np.testing.assert_array_equal(sim.data.qpos, data.qpos)
        np.testing.assert_array_equal(sim.data.qvel, data.qvel)
        np.testing.assert_array_equal(sim.data.sensordata, data.sensordata)
    assert model.opt.disableflags == 0  # the model is left as it was


def test_best_angle_about_x_equals_the_general_axis_formula():
    from nao_imitation_env.retarget import geometry as geo

    rng = np.random.default_rng(5)
    x = np.array([1.0, 0.0, 0.0])
    mats = [rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-3, 1) for _ in range(20000)]
    mats += [geo.rot_x(a) @ geo.rot_y(b) for a, b in rng.uniform(-3.2, 3.2, (2000, 2))]
    mats += [np.eye(3), geo.rot_y(0.3), np.diag([0.0, 1.0, 1.0])]  # zero entries: fallback
    for m in mats:
        assert geo.best_angle_about_x(m) == geo.best_angle_about_unit_axis(m, x)


def test_signed_distance_of_one_point_equals_the_nearest_edge_search():
    """One point inside answers from the half-planes alone; the same number as taking the
    minimum over them and, outside, the distance to the nearest boundary point."""
    from nao_imitation_env.balance.phase import SupportPhase
    from nao_imitation_env.balance.support_polygon import SupportPolygon

    rng = np.random.default_rng(6)
    inside = outside = 0
    for k in range(60):
        left = [rng.uniform(-0.05, 0.05), rng.uniform(0.03, 0.07), rng.uniform(-0.3, 0.3)]
        right = [rng.uniform(-0.05, 0.05), rng.uniform(-0.07, -0.03), rng.uniform(-0.3, 0.3)]
        polygon = SupportPolygon.from_feet(SupportPhase(k % 3), np.array(left), np.array(right))
        for p in rng.uniform(-0.15, 0.15, (50, 2)):
            p2 = p.reshape(1, 2)
            d = float(np.min(polygon.offsets_m - p2 @ polygon.normals.T, axis=1)[0])
            if d < 0.0:
                d = -float(np.sqrt(polygon._nearest_on_boundary(p2)[1][0]))
                outside += 1
            else:
                inside += 1
            assert polygon.signed_distance(p) == d
    assert inside > 100 and outside > 100


def test_keypoints_expressed_in_a_frame_equal_moving_each_point_alone():
    from nao_imitation_env.retarget import geometry as geo
    from nao_imitation_env.retarget.calibration import HumanCalibration
    from nao_imitation_env.retarget.keypoints import human_keypoints

    take = read_mvnx(PROJECT_ROOT / "mocap" / "demo" / "kick.mvnx")
    calib = HumanCalibration.from_frames([take.frame(0)])
    rng = np.random.default_rng(7)
    names = ("hip", "knee", "ankle", "sole", "ball", "shoulder", "elbow", "wrist", "hand")
    names += ("hip_centre", "shoulder_centre", "head")
    for i in range(0, take.num_frames, 3):
        kp = human_keypoints(take.frame(i), calib)
        r = geo.rot_z(rng.uniform(-3, 3)) @ geo.rot_x(rng.uniform(-0.3, 0.3))
        o = rng.normal(size=3)
        moved = kp.expressed_in(r, o)
        for name in names:
            np.testing.assert_array_equal(getattr(moved, name), (getattr(kp, name) - o) @ r)


def test_noisy_readings_equal_one_normal_draw_per_reading():
    """read_state draws the noise of all readings at once; the numbers are those of
    ``rng.normal(0, sd, k)`` reading by reading."""
    import copy

    from nao_imitation_env.robot.model import NaoModel
    from nao_imitation_env.transport.mujoco_sim import MujocoTransport, SensorNoise

    nao = NaoModel.load()
    noise = SensorNoise.small()
    noisy = MujocoTransport(nao, seed=11, noise=noise)
    exact = MujocoTransport(nao, seed=11)
    for _ in range(5):
        for sim in (noisy, exact):
            sim.wait_next_tick()
        rng = copy.deepcopy(noisy._rng)
        got, true = noisy.read_state(), exact.read_state()
        np.testing.assert_array_equal(got.q_rad, true.q_rad + rng.normal(0, noise.encoder_rad, 24))
        np.testing.assert_array_equal(
            got.gyro_torso_rad_s, true.gyro_torso_rad_s + rng.normal(0, noise.gyro_rad_s, 3)
        )
        np.testing.assert_array_equal(
            got.accel_torso_m_s2, true.accel_torso_m_s2 + rng.normal(0, noise.accel_m_s2, 3)
        )
        for fsr_got, fsr_true in (
            (got.fsr_left_n, true.fsr_left_n),
            (got.fsr_right_n, true.fsr_right_n),
        ):
            expected = np.maximum(fsr_true + rng.normal(0, noise.fsr_n, 4), 0.0)
            np.testing.assert_array_equal(fsr_got, expected)
