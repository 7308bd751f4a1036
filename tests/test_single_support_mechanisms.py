"""Issue 11's mechanisms of fast single support, each in closed loop against the same episode
without it: re-anchoring a landed foot where it really is (when it touches and once it carries),
a foot landing once it no longer moves sideways, the gravity term's load split by where the
CoM stands, the weight shift started from a
recording's upcoming lift, the swing aimed at the recording's swing foot ahead, the swing held
while the measured centre of pressure is on the sole's edge, the swing leg's own velocity
fraction, and the bound of the centroidal angular momentum rate; and each mechanism's rule on
its own."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from conftest import PROJECT_ROOT

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.control.controller import Controller, ControllerConfig
from nao_imitation_env.control.feasibility import FeasibilityConfig
from nao_imitation_env.control.reanchor import ReanchorConfig, SupportAnchor
from nao_imitation_env.control.state import RobotState
from nao_imitation_env.control.weight_shift import LiftPreview, led_swing_position
from nao_imitation_env.evaluation.episode import ClosedLoop
from nao_imitation_env.evaluation.metrics import FOOT_LOADED_N
from nao_imitation_env.hqp.errors import HqpError
from nao_imitation_env.human.mvnx import read_mvnx
from nao_imitation_env.robot import NaoModel
from nao_imitation_env.robot import constants as nao_constants

DEMO = PROJECT_ROOT / "mocap" / "demo"


@pytest.fixture(scope="module")
def nao() -> NaoModel:
    return NaoModel.load()


class Episode:
    """One closed-loop episode of a bundled take, with what the tests look at.

    The controller keeps the model's leg gain (no on-line estimate, which these episodes'
    nominal robot does not need): each mechanism is compared with and without itself alone.
    """

    def __init__(self, nao, stem, *, config=None, live=False, lead=True, speed=1.0, seed=0):
        take = read_mvnx(DEMO / f"{stem}.mvnx")
        loop = ClosedLoop(take, speed, seed, nao=nao)
        config = dataclasses.replace(config or ControllerConfig(), leg_stiffness_estimate=None)
        loop.controller = Controller(nao, config)
        if live:  # no future: as a live stream
            loop.lifts = LiftPreview(np.zeros(1, dtype=int), loop.sim.control_period_s)
        elif not lead:  # the upcoming lifts, not the swing foot ahead
            loop.lifts = LiftPreview.of_take(take)
            loop.lifts.swing_support_m = None
        loop.reset()
        self.human_lift_s = self.robot_lift_s = None
        #: At each lift, the share of the robot's weight the lifting foot's FSRs read.
        self.lift_load_share = []
        #: At each touchdown, the true horizontal speed of the sole that meets the floor, m/s.
        self.touchdown_speed_m_s = []
        momentum, single = [], []
        q_plan, phases = [], []
        soles_before = loop.truth.sole_world_m.copy()
        airborne = [False, False]
        while not loop.done:
            forces = [loop.state.fsr_left_n.sum(), loop.state.fsr_right_n.sum()]
            before = loop.controller.contact.phase
            truth = loop.tick()
            for k in range(2):
                if truth.foot_force_n[k] < FOOT_LOADED_N:
                    airborne[k] = True
                elif airborne[k]:
                    airborne[k] = False
                    step_m = truth.sole_world_m[k, :2] - soles_before[k, :2]
                    self.touchdown_speed_m_s.append(
                        float(np.linalg.norm(step_m)) / loop.sim.control_period_s
                    )
            soles_before = truth.sole_world_m.copy()
            c = loop.controller
            if before == SupportPhase.DOUBLE and c.contact.phase != SupportPhase.DOUBLE:
                lifting = 1 if c.contact.phase == SupportPhase.LEFT else 0
                self.lift_load_share.append(forces[lifting] / sum(forces))
            q_plan.append(c.last.q_plan_rad.copy())
            phases.append(c.contact.phase)
            t = loop.sim.time_s - loop.source.start_s
            human_single = c.last.targets is not None and (
                c.last.targets.support_phase != SupportPhase.DOUBLE
            )
            if human_single and self.human_lift_s is None:
                self.human_lift_s = t
            if c.contact.phase != SupportPhase.DOUBLE and self.robot_lift_s is None:
                self.robot_lift_s = t
            if c.momentum_rate is not None and c.momentum_rate.momentum_prev is not None:
                momentum.append(c.momentum_rate.momentum_prev.copy())
                single.append(c.contact.phase != SupportPhase.DOUBLE)
        self.record = loop.result(stem, "none")
        dt = loop.sim.control_period_s
        self.momentum_rate_nm = np.abs(np.diff(np.array(momentum), axis=0)) / dt
        self.single = np.array(single[1:], dtype=bool)
        #: (T - 1, 24) the plan's joint speeds and the contact phase of each step.
        self.plan_speed_rad_s = np.abs(np.diff(np.array(q_plan), axis=0)) / dt
        self.phases = np.array(phases[1:])
        self.loop = loop


# -- re-anchoring ------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("stem", "speed", "seed", "gain_mm"), [("kick_fast", 2.0, 1, 2.0), ("stamp", 1.0, 3, 2.0)]
)
def test_a_landed_foot_is_reanchored_where_it_is_and_the_stance_foot_stays_put(
    nao, stem, speed, seed, gain_mm
):
    # The swing is short and the foot lands off its plan (these seeds the furthest).
    with_it = Episode(nao, stem, speed=speed, seed=seed)
    without = Episode(nao, stem, config=ControllerConfig(reanchor=None), speed=speed, seed=seed)
    for episode in (with_it, without):
        assert not episode.record["fell"], episode.record["fall_reason"]
        assert episode.record["limit_violations"] == 0
    # The swing leg lands a few millimetres off its plan; a plan that insists on its own sole
    # drives the legs against the floor and the lighter foot slides (the stance foot, just
    # unloaded by the landing).
    assert with_it.loop.controller.anchor.count >= 1
    assert with_it.record["stance_slip_mm"] <= 3.0
    assert without.record["stance_slip_mm"] > with_it.record["stance_slip_mm"] + gain_mm


def test_a_landed_foot_is_reanchored_when_it_touches_and_is_not_dragged(nao):
    # A stamp comes down while the robot still stands on the other foot: the landed foot
    # touches with a few newtons for a quarter of a second (seed 3: it lands furthest off).
    touched = Episode(nao, "stamp", seed=3)
    loaded_only = Episode(
        nao, "stamp", config=ControllerConfig(reanchor=ReanchorConfig(touch_fraction=None)), seed=3
    )
    for episode in (touched, loaded_only):
        assert not episode.record["fell"], episode.record["fall_reason"]
        assert episode.record["limit_violations"] == 0
    # Held where the swing aimed it until it carries, the foot is dragged along the floor.
    assert touched.record["stance_slip_mm"] <= 2.0
    assert loaded_only.record["stance_slip_mm"] > touched.record["stance_slip_mm"] + 2.0
    assert touched.loop.controller.anchor.count > loaded_only.loop.controller.anchor.count


def test_a_foot_lands_once_it_no_longer_moves_sideways(nao):
    # The robot sways on its stance leg during a fast swing; a stamp brought the foot down at
    # 0.2 to 0.3 m/s sideways, and it slid as its load came on.
    waiting = Episode(nao, "stamp")
    at_once = Episode(
        nao, "stamp", config=ControllerConfig(feasibility=FeasibilityConfig(land_wait_s=0.0))
    )
    for episode in (waiting, at_once):
        assert not episode.record["fell"], episode.record["fall_reason"]
        assert episode.record["limit_violations"] == 0
    assert waiting.touchdown_speed_m_s[0] < 0.15
    assert at_once.touchdown_speed_m_s[0] > 0.2
    assert waiting.record["stance_slip_mm"] <= 3.0
    # The wait is time the swing gave up.
    assert waiting.record["swing_limited_s"] > at_once.record["swing_limited_s"] + 0.1


def test_a_landed_foot_is_reanchored_once_when_it_touches_and_once_when_it_carries(nao):
    sole_ids = [nao.pin_frame_id(s) for s in nao_constants.SOLE_SITES.values()]
    anchor = SupportAnchor(nao, sole_ids, 0.02)

    def state(right_share: float) -> RobotState:
        return RobotState(
            time_s=0.0,
            q_rad=nao.stand_joints_rad(),
            torso_quat_wxyz=np.array([1.0, 0, 0, 0]),
            gyro_torso_rad_s=np.zeros(3),
            accel_torso_m_s2=np.array([0, 0, 9.81]),
            fsr_left_n=np.full(4, 13.0 * (1.0 - right_share)),
            fsr_right_n=np.full(4, 13.0 * right_share),
        )

    anchor.landed(1)
    shares = [0.0, 0.02, 0.06, 0.08, 0.06, 0.2, 0.35, 0.4]
    picked = [anchor.observe(state(share), double_support=True) for share in shares]
    assert picked == [None, None, 1, None, None, None, 1, None]
    # Without the touch rule only the loaded foot is re-anchored.
    anchor = SupportAnchor(nao, sole_ids, 0.02, ReanchorConfig(touch_fraction=None))
    anchor.landed(1)
    picked = [anchor.observe(state(share), double_support=True) for share in shares]
    assert picked == [None, None, None, None, None, None, 1, None]


def test_the_reanchored_sole_is_the_other_sole_moved_by_the_measured_relative_pose(nao):
    sole_ids = [nao.pin_frame_id(s) for s in nao_constants.SOLE_SITES.values()]
    anchor = SupportAnchor(nao, sole_ids, 0.02)
    q = nao.stand_joints_rad().copy()
    q[nao_constants.JOINT_NAMES.index("RHipRoll")] -= 0.05  # the right leg spread a little
    state = RobotState(
        time_s=0.0,
        q_rad=q,
        torso_quat_wxyz=np.array([1.0, 0, 0, 0]),
        gyro_torso_rad_s=np.zeros(3),
        accel_torso_m_s2=np.array([0, 0, 9.81]),
        fsr_left_n=np.full(4, 6.0),
        fsr_right_n=np.full(4, 6.0),
    )
    anchor.observe(state, double_support=True)
    left = pin.SE3(pin.utils.rpyToMatrix(0, 0, 0.3), np.array([0.1, 0.2, 0.0]))
    right_plan = pin.SE3(pin.utils.rpyToMatrix(0, 0, 0.3), left.act(np.array([0, -0.1, 0])))
    new = anchor.placement(1, [left, right_plan])
    assert new is not None
    full = nao.stand_q()
    full[nao.pin_q_idx] = q
    data = nao.pin_model.createData()
    pin.framesForwardKinematics(nao.pin_model, data, full)
    relative = data.oMf[sole_ids[0]].actInv(data.oMf[sole_ids[1]])
    np.testing.assert_allclose(
        left.actInv(new).translation[:2], relative.translation[:2], atol=1e-12
    )
    assert new.translation[2] == 0.0 and abs(new.rotation[2, 2] - 1.0) < 1e-12
    assert np.linalg.norm(new.translation - right_plan.translation) > 0.005
    # A foot already where the encoders say is left alone; an impossible one is refused.
    assert anchor.placement(1, [left, new]) is None
    far = pin.SE3(left.rotation, left.act(np.array([0.0, -0.3, 0.0])))
    assert anchor.placement(1, [left, far]) is None


# -- the weight shift from the recording's future ---------------------------------------------
def test_the_robot_lifts_a_foot_once_its_weight_is_off_it(nao):
    # The gravity term splits the load as the CoM stands between the feet; split evenly (the
    # plain minimum norm), the leg about to lift was commanded to carry half the robot.
    split = Episode(nao, "stamp")
    even = Episode(nao, "stamp", config=ControllerConfig(servo_moment_length_m=1.0))
    for episode in (split, even):
        assert not episode.record["fell"], episode.record["fall_reason"]
        assert len(episode.lift_load_share) == 1
    assert split.lift_load_share[0] <= 0.25
    assert even.lift_load_share[0] >= 0.3
    assert split.record["stance_slip_mm"] <= 5.0


def test_a_recorded_lift_is_prepared_so_the_robot_lifts_with_the_human(nao):
    recorded = Episode(nao, "knee_raise_fast")
    live = Episode(nao, "knee_raise_fast", live=True)
    for episode in (recorded, live):
        assert not episode.record["fell"], episode.record["fall_reason"]
    # Live, the weight shift starts when the human lifts, and the lift waits for it.
    assert live.robot_lift_s - live.human_lift_s >= 0.15
    # From the recording the CoM is over the stance foot when the human lifts.
    assert recorded.robot_lift_s - recorded.human_lift_s <= 0.08
    assert recorded.record["foot_error_mm"] < live.record["foot_error_mm"] - 5.0


def test_the_lift_preview_announces_the_next_long_lift_within_its_lead():
    double, left, right = (int(p) for p in SupportPhase)
    phases = np.array([double] * 30 + [left] * 10 + [double] * 10 + [right] * 3 + [double] * 9)
    # Samples 0.02 s of take time apart; 0.2 s of lead (10 samples at 1x), 0.1 s the shortest.
    preview = LiftPreview(phases, sample_s=0.02, start_s=1.0, lead_s=0.2, min_single_s=0.1)

    def at(i: int, speed: float = 1.0) -> SupportPhase | None:
        return preview.upcoming(1.0 + 0.02 * i, speed)

    assert at(0) is None and at(19) is None
    assert at(20) == SupportPhase.LEFT and at(29) == SupportPhase.LEFT
    # Played twice as fast, the lead covers twice as much take time.
    assert at(10, speed=2.0) == SupportPhase.LEFT and at(9, speed=2.0) is None
    # A single support too short to prepare (3 samples: 0.06 s) is not announced.
    assert at(45) is None
    assert preview.upcoming(0.5, 1.0) is None and at(len(phases)) is None
    with pytest.raises(ValueError):
        LiftPreview(phases, 0.02, lead_s=-1.0)


# -- the swing foot ahead, the centre of pressure, the swing leg's speed ------------------------
def test_a_swing_aimed_at_the_recorded_foot_ahead_follows_the_human_closer(nao):
    led = Episode(nao, "kick_fast")
    unled = Episode(nao, "kick_fast", lead=False)
    for episode in (led, unled):
        assert not episode.record["fell"], episode.record["fall_reason"]
        assert episode.record["limit_violations"] == 0
    # The swing leg at its velocity limits trails its target by about a tenth of a second;
    # aimed that far ahead, its foot is nearer where the human's is.
    assert led.record["foot_error_mm"] < unled.record["foot_error_mm"] - 10.0
    assert led.record["stance_slip_mm"] <= 5.0
    assert led.record["guard_events"] >= 1 and led.record["swing_limited_s"] > 0.1


def test_the_swing_waits_while_the_stance_sole_carries_the_robot_on_its_edge(nao):
    watched = Episode(nao, "knee_raise_fast", speed=1.5)
    blind = FeasibilityConfig(cop_stop_margin_m=-1.0, cop_free_margin_m=-0.5)  # never binds
    unwatched = Episode(
        nao, "knee_raise_fast", config=ControllerConfig(feasibility=blind), speed=1.5
    )
    for episode in (watched, unwatched):
        assert not episode.record["fell"], episode.record["fall_reason"]
    # With the load on the toe or heel FSRs as the leg swings, the sole turns on its edge under
    # the leg's yaw moment.
    assert watched.record["stance_slip_mm"] <= 3.0
    assert unwatched.record["stance_slip_mm"] > watched.record["stance_slip_mm"] + 3.0
    assert watched.record["swing_limited_s"] > 0.1


def test_the_swing_leg_moves_faster_than_the_stance_leg_and_its_foot_follows_closer(nao):
    fast = Episode(nao, "kick_fast")
    slow = Episode(nao, "kick_fast", config=ControllerConfig(swing_leg_velocity_scale=0.7))
    assert not fast.record["fell"] and not slow.record["fell"]
    assert fast.record["limit_violations"] == 0
    assert fast.record["foot_error_mm"] <= slow.record["foot_error_mm"] + 1.0
    # On the left foot the right knee swings faster than the legs may otherwise move; the left
    # (stance) knee stays within the legs' fraction.
    left = fast.phases == SupportPhase.LEFT
    legs = 0.7 * nao_constants.V_MAX_RAD_S[nao_constants.JOINT_NAMES.index("RKneePitch")]
    speeds = fast.plan_speed_rad_s[left]
    names = nao_constants.JOINT_NAMES
    assert speeds[:, names.index("RKneePitch")].max() > 1.2 * legs
    assert speeds[:, names.index("LKneePitch")].max() <= legs * (1 + 1e-6)
    # The plan's bounds of each phase: the swing leg's (not its shared HipYawPitch) at
    # swing_leg_velocity_scale, the stance leg's and both in double support at the legs' scale.
    controller = Controller(nao, ControllerConfig())
    cfg = controller.config
    limit = controller.stack.velocity_limit
    v_max = dict(zip(nao_constants.JOINT_NAMES, nao_constants.V_MAX_RAD_S, strict=True))
    for phase, swinging in ((SupportPhase.LEFT, "R"), (SupportPhase.RIGHT, "L"), (0, "")):
        limit.scale_joints(controller._velocity_factors[SupportPhase(phase)])
        for joint, bound in zip(limit.joints, limit.v_max, strict=True):
            scale = cfg.safety.velocity_scale
            if "Hip" in joint or "Knee" in joint or "Ankle" in joint:
                own = joint[0] == swinging and "Yaw" not in joint
                scale *= cfg.swing_leg_velocity_scale if own else cfg.leg_velocity_scale
            assert bound == pytest.approx(scale * v_max[joint]), (phase, joint)
    with pytest.raises(HqpError):  # never above the limits built
        limit.scale_joints(np.full(len(limit.joints), 1.5))


def test_the_swing_ahead_stays_within_the_single_support_and_lifts_with_the_lead():
    double, left = int(SupportPhase.DOUBLE), int(SupportPhase.LEFT)
    phases = np.array([double] * 5 + [left] * 10 + [double] * 5)
    swing = np.full((20, 3), np.nan)
    swing[5:15] = np.column_stack([np.arange(10.0), np.zeros(10), np.arange(10.0)])
    rotation = np.tile(np.eye(3), (20, 1, 1))
    preview = LiftPreview(phases, 0.02, 1.0, min_single_s=0.1, swing_support_m=swing,
                          swing_rotation_support=rotation, swing_lead_s=0.04)  # fmt: skip

    def at(i: int, speed: float = 1.0):
        return preview.swing_ahead(1.0 + 0.02 * i, speed)

    assert at(2) is None and at(16) is None  # double support within the lead: nothing
    assert at(3).phase == SupportPhase.LEFT and at(3).position_support_m[0] == 0.0  # lifts
    assert at(6).phase == SupportPhase.LEFT and at(6).position_support_m[0] == 3.0  # 2 ahead
    assert at(6, speed=2.0).position_support_m[0] == 5.0  # twice the take time ahead
    assert at(13).position_support_m[0] == 9.0  # not past the end of the single support
    assert LiftPreview(phases, 0.02).swing_ahead(1.1, 1.0) is None  # no swing samples
    short = LiftPreview(phases, 0.02, 1.0, min_single_s=0.4, swing_support_m=swing,
                        swing_rotation_support=rotation, swing_lead_s=0.04)  # fmt: skip
    assert short.swing_ahead(1.06, 1.0) is None  # a lift too short to prepare is not led
    assert short.swing_ahead(1.12, 1.0) is not None  # once the human is up it is
    # Near the floor the led target is no lower than the human's own.
    now, ahead = np.array([0.0, 0.0, 0.02]), np.array([0.1, 0.0, 0.0])
    np.testing.assert_allclose(led_swing_position(now, ahead, 0.03), [0.1, 0.0, 0.02])
    high = np.array([0.0, 0.0, 0.2])
    np.testing.assert_allclose(led_swing_position(high, ahead, 0.03), [0.1, 0.0, 0.03])
    np.testing.assert_allclose(led_swing_position(high, high + 0.01, 0.03), high + 0.01)


# -- the rate of the centroidal angular momentum ---------------------------------------------
def test_the_momentum_rate_bound_holds_in_single_support_in_closed_loop(nao):
    bound = np.array([1.0, 1.0, 0.5])
    bounded = Episode(nao, "kick_fast", config=ControllerConfig(momentum_rate_max_nm=bound))
    free = Episode(nao, "kick_fast", config=ControllerConfig(momentum_rate_max_nm=(1e6,) * 3))
    assert not bounded.record["fell"], bounded.record["fall_reason"]
    assert bounded.record["limit_violations"] == 0
    rates = bounded.momentum_rate_nm[bounded.single]
    assert len(rates) > 10
    assert np.all(rates <= bound * 1.05)
    # The kick unbounded swings the plan's momentum several times faster.
    assert np.all(np.percentile(free.momentum_rate_nm[free.single], 95, axis=0) > 2.0 * bound)


def test_the_momentum_rate_rows_bound_the_change_from_the_last_step(nao):
    from nao_imitation_env.hqp.momentum_rate import MomentumRateBound
    from nao_imitation_env.hqp.state import KinematicState

    model = nao.pin_model
    bound = MomentumRateBound(model, (1.0, 2.0, 3.0))
    state = KinematicState(model)
    q0 = nao.stand_q()
    state.update(q0)
    _, lb, ub = bound.compute(state, 0.02)
    assert np.all(np.isinf(lb)) and np.all(np.isinf(ub))  # nothing to bound from yet
    bound.enabled = True
    v = np.zeros(model.nv)
    v[model.joints[model.getJointId("RHipPitch")].idx_v] = -3.0
    q1 = pin.integrate(model, q0, v * 0.02)
    state.update(q1)
    c, lb, ub = bound.compute(state, 0.02)
    previous = pin.computeCentroidalMap(model, model.createData(), q0)[3:] @ v
    np.testing.assert_allclose(bound.momentum_prev, previous, atol=1e-9)
    np.testing.assert_allclose(ub - lb, 2 * 0.02 * np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(c, pin.computeCentroidalMap(model, model.createData(), q1)[3:])
    assert float(np.abs(previous).max()) > 0.01  # the swinging leg has momentum
