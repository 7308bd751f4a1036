"""The simulated NAO: a :class:`~nao_imitation_env.transport.base.Transport` over MuJoCo.

One control tick of period ``T = 1 / control_rate_hz`` runs ``n = T / dt`` physics steps of the
model's timestep ``dt`` (2 ms: 10 substeps at 50 Hz, 5 at 100 Hz) with the last command held on
the position servos (``ctrl``), as NAO's motor boards hold the last DCM/ALMotion target.

What the controller gets (:meth:`MujocoTransport.read_state`) is shaped like NAO's sensors and
nothing more: the 24 joint encoders (``jointpos`` sensors), the torso IMU (orientation quaternion,
gyro, accelerometer at the ``imu`` site) and the 8 FSRs (``touch`` sensors, N). With
:class:`SensorNoise` each reading gets zero-mean Gaussian noise drawn from the transport's
seeded generator. What the controller must not see (torso height, the true CoM, the contact
forces, which bodies touch the floor) is in :meth:`MujocoTransport.ground_truth`, for metrics
only; it is not part of the Transport protocol.

Seeds (``seed`` and ``reset(seed=...)``) randomise, per :class:`Perturbations`, the start pose
(base position and heading, small joint offsets) and horizontal pushes on the torso, so runs
with the same seed are identical and runs with different seeds differ.

``world`` (a :class:`~nao_imitation_env.transport.robot_world.RobotWorldRanges`, None for the
nominal world) makes the simulated NAO robot-like: every reset draws a
:class:`~nao_imitation_env.transport.robot_world.RobotWorld` from its own stream of the seed
(the start offsets and push times stay those of the nominal world) and applies it: servo gains,
damping, the motors' torque-speed lines and torque limits, link masses and CoMs, floor friction
and softness, the rubber soles' contact boxes edited in this transport's MuJoCo model; the
motors heating tick by tick and the hot ones derated; commands reaching the servos
``latency_s`` later (to the physics step) through the backlash play; IMU and FSR readings with
their errors, noise and dropouts; pushes of the drawn force.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from nao_imitation_env.control.state import JointCommand, RobotState
from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.robot.constants import (
    FOOT_BODIES,
    HAND_SITES,
    JOINT_NAMES,
    N_JOINTS,
    SOLE_SITES,
    V_MAX_RAD_S,
)
from nao_imitation_env.robot.model import NaoModel
from nao_imitation_env.robot.sensors import SensorLayout, set_servo_stiffness
from nao_imitation_env.robot.sensors import mj_id as _id
from nao_imitation_env.robot.soles import SOLE_GEOMS, sole_corners_local
from nao_imitation_env.transport.robot_world import MotorHeat, RobotWorld, RobotWorldRanges, play

#: Name of the floor geom in ``models/scene.xml``.
FLOOR_GEOM = "floor"
#: Body the free joint moves (the NAOqi Torso frame).
TORSO_BODY = "torso"
#: A foot whose contacts carry less than this normal force (N) does not count for the CoP.
MIN_COP_FORCE_N = 1e-3
#: Actuator names of the leg servos end with one of these.
_LEG_JOINT_ENDINGS = ("HipYawPitch", "HipRoll", "HipPitch", "KneePitch", "AnklePitch", "AnkleRoll")
_SENSOR_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
#: Clearance (m) between the lowest sole corner and the floor after a randomised reset.
_RESET_CLEARANCE_M = 1e-4


class SimCommandError(NaoImitationError, ValueError):
    """A command the simulator refuses (wrong shape, NaN/Inf, stiffness outside 0..1).

    The refused command is not applied: the servos keep the previous targets."""


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of zero-mean Gaussian noise added to each reading (0 = exact).

    FSR readings stay non-negative (a load cell cannot pull); the quaternion is exact (the real
    IMU's attitude filter is smooth; its drift is in yaw, which the loop must not rely on).
    """

    encoder_rad: float = 0.0
    gyro_rad_s: float = 0.0
    accel_m_s2: float = 0.0
    fsr_n: float = 0.0

    def __post_init__(self) -> None:
        for name in ("encoder_rad", "gyro_rad_s", "accel_m_s2", "fsr_n"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"SensorNoise.{name} must be finite and >= 0, got {value}")

    @property
    def any(self) -> bool:
        return any((self.encoder_rad, self.gyro_rad_s, self.accel_m_s2, self.fsr_n))

    @classmethod
    def small(cls) -> SensorNoise:
        """Noise of the order of NAO's sensors: 12-bit encoders (~0.1 deg), a few mrad/s of gyro
        noise, 0.05 m/s^2 accelerometer noise, 0.2 N FSR noise."""
        return cls(encoder_rad=0.0015, gyro_rad_s=0.005, accel_m_s2=0.05, fsr_n=0.2)


@dataclass(frozen=True)
class Perturbations:
    """What a seed randomises (all uniform; 0 disables).

    Attributes:
        base_xy_m: start position of the torso, each of x and y in [-base_xy_m, base_xy_m].
        base_yaw_rad: start heading in [-base_yaw_rad, base_yaw_rad].
        joint_offset_rad: each joint's start angle offset from the keyframe, within +-this
            (the coupled HipYawPitch pair gets one offset); the robot is then lowered or raised
            so its lowest sole corner rests on the floor.
        push_force_n: magnitude of horizontal pushes on the torso (random direction), N.
        push_duration_s: how long each push lasts, s (rounded up to whole control ticks).
        push_interval_s: (min, max) time between the end of one push and the next, s.
    """

    base_xy_m: float = 0.0
    base_yaw_rad: float = 0.0
    joint_offset_rad: float = 0.0
    push_force_n: float = 0.0
    push_duration_s: float = 0.1
    push_interval_s: tuple[float, float] = (2.0, 4.0)

    def __post_init__(self) -> None:
        for name in ("base_xy_m", "base_yaw_rad", "joint_offset_rad", "push_force_n"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"Perturbations.{name} must be finite and >= 0, got {value}")
        lo, hi = self.push_interval_s
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 < lo <= hi):
            raise ValueError(f"Perturbations.push_interval_s must be 0 < min <= max, got {lo, hi}")
        if not (math.isfinite(self.push_duration_s) and self.push_duration_s > 0.0):
            raise ValueError(f"Perturbations.push_duration_s must be > 0: {self.push_duration_s}")

    @classmethod
    def evaluation(cls) -> Perturbations:
        """The evaluation defaults: a few mm and degrees of start offset, gentle 3 N pushes
        (~6% of the robot's weight) for 0.1 s every 2 to 4 s."""
        return cls(
            base_xy_m=0.01,
            base_yaw_rad=math.radians(10.0),
            joint_offset_rad=math.radians(1.0),
            push_force_n=3.0,
        )


@dataclass(frozen=True)
class GroundTruth:
    """What the simulator knows and the robot would not: for metrics, never for the controller.

    Attributes:
        time_s: simulation time, s.
        torso_pos_world_m: (3,) torso origin, world.
        torso_tilt_rad: angle between the torso z axis and the world vertical.
        com_world_m: (3,) centre of mass of the whole robot, world.
        q_rad: (24,) true joint angles (no encoder noise), JOINT_NAMES order.
        hand_world_m: (2, 3) ``l_hand``, ``r_hand`` sites, world.
        sole_world_m: (2, 3) ``l_sole``, ``r_sole`` sites (ankle moved to the sole plane), world.
        foot_pose_world: (2, 3) planar poses (x_m, y_m, yaw_rad) of the left and right ankle
            frames, world: what :meth:`SupportPolygon.from_feet` takes.
        sole_corners_world_m: (2, 4, 2) the four bottom corners of each sole box (left, right)
            projected on the floor, world: the support polygon of the loaded feet is their hull.
        foot_force_n: (2,) total normal force from the floor on the left and right sole, N.
        cop_world_m: (2,) centre of pressure of the floor's normal forces on the soles, world,
            ``sum_k f_k p_k / sum_k f_k`` over sole contacts; NaN when no sole carries any load.
        floor_contact_bodies: names of bodies other than the feet that touch the floor.
    """

    time_s: float
    torso_pos_world_m: np.ndarray
    torso_tilt_rad: float
    com_world_m: np.ndarray
    q_rad: np.ndarray
    hand_world_m: np.ndarray
    sole_world_m: np.ndarray
    foot_pose_world: np.ndarray
    sole_corners_world_m: np.ndarray
    foot_force_n: np.ndarray
    cop_world_m: np.ndarray
    floor_contact_bodies: tuple[str, ...] = field(default=())

    @property
    def torso_height_m(self) -> float:
        """Height of the torso origin above the floor, m (0.333 standing)."""
        return float(self.torso_pos_world_m[2])

    @property
    def non_foot_contact(self) -> bool:
        """True when any body other than the two feet touches the floor."""
        return bool(self.floor_contact_bodies)

    @property
    def feet_loaded(self) -> tuple[bool, bool]:
        """(left, right): whether each sole carries at least MIN_COP_FORCE_N."""
        return bool(self.foot_force_n[0] >= MIN_COP_FORCE_N), bool(
            self.foot_force_n[1] >= MIN_COP_FORCE_N
        )


class MujocoTransport:
    """NAO in MuJoCo at a fixed control rate (see the module docstring).

    Args:
        nao: the loaded :class:`NaoModel`, a path to a scene MJCF, or None for ``models/scene.xml``.
            The transport simulates its own copy of the MuJoCo model (stiffness changes edit it).
        control_rate_hz: control ticks per second; the model's timestep must divide the period.
        seed: seed of the generator behind start offsets, pushes and sensor noise.
        perturbations: what the seed randomises (default: nothing).
        noise: sensor noise (default: none).
        joint_velocities: also report joint velocities in ``RobotState.dq_rad_s`` (NAO does not
            measure them; default False, like the robot).
        world: the ranges of the robot-like world, or None for the nominal world (the model
            exactly); see the module docstring.

    Loop::

        state = sim.reset()
        while ...:
            sim.send(command)            # targets held for one tick
            sim.wait_next_tick()         # n physics steps
            state = sim.read_state()
    """

    def __init__(
        self,
        nao: NaoModel | str | Path | None = None,
        control_rate_hz: float = 50.0,
        seed: int | None = None,
        perturbations: Perturbations | None = None,
        noise: SensorNoise | None = None,
        joint_velocities: bool = False,
        world: RobotWorldRanges | None = None,
    ) -> None:
        if nao is None:
            nao = NaoModel.load()
        elif isinstance(nao, (str, Path)):
            nao = NaoModel.load(scene_xml=Path(nao))
        self.nao = nao
        self.model: mujoco.MjModel = copy.copy(nao.mj_model)
        self.data = mujoco.MjData(self.model)
        if not (math.isfinite(control_rate_hz) and control_rate_hz > 0.0):
            raise ValueError(f"control_rate_hz must be > 0, got {control_rate_hz}")
        dt = float(self.model.opt.timestep)
        substeps = round(1.0 / (control_rate_hz * dt))
        if substeps < 1 or abs(substeps * dt * control_rate_hz - 1.0) > 1e-9:
            raise ValueError(
                f"the model timestep {dt} s does not divide the control period "
                f"1/{control_rate_hz} s"
            )
        self.substeps = substeps
        self.control_period_s = substeps * dt
        self.perturbations = perturbations or Perturbations()
        self.noise = noise or SensorNoise()
        self.joint_velocities = bool(joint_velocities)
        self._rng = np.random.default_rng(seed)
        self.world_ranges = world
        #: The world drawn at the last reset (None in the nominal world).
        self.world: RobotWorld | None = None
        self._world_rng = self._world_stream(seed)
        self._noise_rng: np.random.Generator | None = None
        # (k,) standard deviations of the noisy readings, for the SensorNoise _noise_for.
        self._noise_scale = np.zeros(0)
        self._noise_for: SensorNoise | None = None
        self._closed = False
        self._index_model()
        self._nominal = {
            name: getattr(self.model, name).copy()
            for name in (
                "actuator_gainprm",
                "actuator_biasprm",
                "actuator_forcerange",
                "dof_damping",
                "body_mass",
                "body_inertia",
                "body_ipos",
                "geom_friction",
                "geom_size",
                "geom_pos",
                "geom_solref",
                "geom_priority",
                "site_size",
                "site_pos",
            )
        }
        self._kp = self.model.actuator_gainprm[:, 0].copy()
        names = [
            mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_ACTUATOR, i)
            for i in range(self.model.nu)
        ]
        self._leg_servos = np.array([n.endswith(_LEG_JOINT_ENDINGS) for n in names])
        # Back-EMF damping of each servo's motor, N m s/rad: its torque-speed line runs from the
        # stall torque (the force limit) at rest to 0 at the no-load speed (the velocity limit).
        v_max = np.array([V_MAX_RAD_S[JOINT_NAMES.index(n)] for n in names])
        self._motor_damping = self._nominal["actuator_forcerange"][:, 1] / v_max
        self._pending: list[tuple[int, np.ndarray, float]] = []  # (due step, ctrl, stiffness)
        self._step = 0
        self._latency_steps = 0
        self._stiffness = 1.0
        self._push_end_s = -math.inf
        self._next_push_s = math.inf
        self._stale = True  # derived quantities (sensors, contacts) not computed for qpos
        self.reset()

    # -- set-up ------------------------------------------------------------------------------
    def _index_model(self) -> None:
        m = self.model
        obj = mujoco.mjtObj
        self._sensors = SensorLayout(m)
        self._torso_body = _id(m, obj.mjOBJ_BODY, TORSO_BODY)
        self._floor_geom = _id(m, obj.mjOBJ_GEOM, FLOOR_GEOM)
        self._hand_sites = np.array(
            [_id(m, obj.mjOBJ_SITE, HAND_SITES[s]) for s in ("left", "right")], dtype=int
        )
        self._sole_sites = np.array(
            [_id(m, obj.mjOBJ_SITE, SOLE_SITES[s]) for s in ("left", "right")], dtype=int
        )
        self._foot_bodies = np.array(
            [_id(m, obj.mjOBJ_BODY, FOOT_BODIES[s]) for s in ("left", "right")], dtype=int
        )
        self._sole_geoms = [_id(m, obj.mjOBJ_GEOM, SOLE_GEOMS[s]) for s in ("left", "right")]
        # The sole boxes' bottom corners in their geom frames (the robot-like world redraws them).
        self._sole_corners_local = [sole_corners_local(m, g) for g in self._sole_geoms]
        # The FSRs' zone sites per foot (left, right), each covering one quadrant of its sole.
        self._fsr_zones = [
            [_id(m, obj.mjOBJ_SITE, f"{side}Fsr{q}_zone") for q in ("FL", "FR", "RL", "RR")]
            for side in ("L", "R")
        ]
        self._qpos_idx = np.asarray(self.nao.mj_qpos_idx)
        self._qvel_idx = np.asarray(self.nao.mj_qvel_idx)
        self._ctrl_idx = np.asarray(self.nao.ctrl_joint_idx)
        self._hyp = (JOINT_NAMES.index("LHipYawPitch"), JOINT_NAMES.index("RHipYawPitch"))
        self._force6 = np.zeros(6)

    # -- Transport protocol --------------------------------------------------------------------
    def reset(self, qpos_keyframe: str = "stand", seed: int | None = None) -> RobotState:
        """Put the robot in a keyframe (``stand``) with the seeded start offsets, at rest, time 0.

        ``seed`` re-seeds the generator (as Gymnasium's ``reset(seed=...)``); None continues the
        current stream. The servos are set to hold the start pose. Returns the first state.
        """
        self._check_open()
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self._world_rng = self._world_stream(seed)
        m, d = self.model, self.data
        self._apply_world()
        key = _id(m, mujoco.mjtObj.mjOBJ_KEY, qpos_keyframe)
        mujoco.mj_resetDataKeyframe(m, d, key)
        self._apply_start_offsets()
        joints = d.qpos[self._qpos_idx]
        d.ctrl[:] = joints[self._ctrl_idx]
        self.set_stiffness(1.0)
        self._pending.clear()
        self._step = 0
        self._push_end_s = -math.inf
        self._next_push_s = self._draw_push_interval() if self._push_force_n > 0.0 else math.inf
        d.xfrc_applied[:] = 0.0
        self._stale = True
        return self.read_state()

    def read_state(self) -> RobotState:
        """Encoders (24,), IMU quaternion/gyro/accelerometer, 8 FSRs, at the current tick."""
        self._check_open()
        self._forward()
        d, sensors = self.data, self._sensors
        q = sensors.q_rad(d)
        gyro = sensors.gyro_rad_s(d)
        accel = sensors.accel_m_s2(d)
        fsr_l = sensors.fsr_n(d, "left")
        fsr_r = sensors.fsr_n(d, "right")
        n = self.noise
        if n.any:
            # One draw for every noisy reading: rng.normal(0, s, k) is 0 + s z of the next k
            # standard normals, so the readings get the same numbers as from one draw each.
            if self._noise_for is not n:
                self._noise_scale = np.concatenate(
                    [np.full(k, s) for k, s in self._noise_parts() if s]
                )
                self._noise_for = n
            scale = self._noise_scale
            noise = 0.0 + scale * self._rng.standard_normal(len(scale))
            at = 0
            if n.encoder_rad:
                q += noise[at : at + N_JOINTS]
                at += N_JOINTS
            if n.gyro_rad_s:
                gyro += noise[at : at + 3]
                at += 3
            if n.accel_m_s2:
                accel += noise[at : at + 3]
                at += 3
            if n.fsr_n:
                fsr_l = np.maximum(fsr_l + noise[at : at + 4], 0.0)
                fsr_r = np.maximum(fsr_r + noise[at + 4 : at + 8], 0.0)
        quat = sensors.torso_quat_wxyz(d)
        if self.world is not None:
            quat, gyro, accel, fsr_l, fsr_r = self._robot_readings(quat, gyro, accel, fsr_l, fsr_r)
        dq = self.data.qvel[self._qvel_idx] if self.joint_velocities else None
        return RobotState(
            time_s=float(self.data.time),
            q_rad=q,
            torso_quat_wxyz=quat,
            gyro_torso_rad_s=gyro,
            accel_torso_m_s2=accel,
            fsr_left_n=fsr_l,
            fsr_right_n=fsr_r,
            dq_rad_s=dq,
        )

    def send(self, command: JointCommand) -> None:
        """Hold ``command.q_cmd_rad`` on the servos until the next :meth:`send`.

        The right HipYawPitch has no servo (it follows the left one, as on NAO), so its entry is
        ignored. Raises :class:`SimCommandError` and applies nothing if the targets are not 24
        finite numbers or the stiffness is not in 0..1.
        """
        self._check_open()
        q = np.asarray(command.q_cmd_rad, dtype=float)
        if q.shape != (N_JOINTS,):
            raise SimCommandError(f"q_cmd_rad must have shape ({N_JOINTS},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            bad = [JOINT_NAMES[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise SimCommandError(f"q_cmd_rad is not finite for {', '.join(bad)}")
        stiffness = float(command.stiffness)
        if not (0.0 <= stiffness <= 1.0):
            raise SimCommandError(f"stiffness must be in [0, 1], got {command.stiffness}")
        ctrl = q[self._ctrl_idx]
        if self.world is None:
            if stiffness != self._stiffness:
                self.set_stiffness(stiffness)
            self.data.ctrl[:] = ctrl
        else:
            self._pending.append((self._step + self._latency_steps, ctrl, stiffness))

    def wait_next_tick(self) -> float:
        """Advance the physics by one control period (``substeps`` steps); return the new time.

        In the robot-like world, commands whose latency ends within the period reach the servos
        at their physics step."""
        self._check_open()
        m, d = self.model, self.data
        self._update_push()
        end = self._step + self.substeps
        pending = self._pending
        # Sensors feed nothing in the dynamics and are read only after the tick, when
        # _forward recomputes them: the substeps skip them (the same trajectory, bit for bit).
        m.opt.disableflags |= _SENSOR_OFF
        try:
            while pending and pending[0][0] < end:
                due, ctrl, stiffness = pending.pop(0)
                if due > self._step:
                    mujoco.mj_step(m, d, nstep=due - self._step)
                    self._step = due
                if stiffness != self._stiffness:
                    self.set_stiffness(stiffness)
                d.ctrl[:] = play(d.ctrl, ctrl, self.world.backlash_rad)
            if end > self._step:
                mujoco.mj_step(m, d, nstep=end - self._step)
        finally:
            m.opt.disableflags &= ~_SENSOR_OFF
        self._step = end
        if self.world is not None:
            # The motors heat with the torque of the last physics step (their time constant is
            # thousands of ticks).
            self._heat.step(d.actuator_force, self.control_period_s)
            self._derate()
        self._stale = True
        return float(d.time)

    def close(self) -> None:
        """End the simulation; further calls raise RuntimeError."""
        self._closed = True

    # -- simulator-only ------------------------------------------------------------------------
    @property
    def time_s(self) -> float:
        """Simulation time, s."""
        return float(self.data.time)

    def set_stiffness(self, stiffness: float) -> None:
        """Scale every servo's gain by ``stiffness`` (0..1), as NAOqi's joint stiffness does."""
        s = float(stiffness)
        set_servo_stiffness(self.model, self._kp, s)
        self._stiffness = s

    def apply_force(self, force_world_n: np.ndarray, body: str = TORSO_BODY) -> None:
        """Apply a constant external force (3,) N at a body's CoM until changed (zeros to clear).

        For tests and scripted pushes; the seeded pushes of :class:`Perturbations` use the same
        mechanism on the torso."""
        bid = _id(self.model, mujoco.mjtObj.mjOBJ_BODY, body)
        self.data.xfrc_applied[bid, :3] = np.asarray(force_world_n, dtype=float)

    def ground_truth(self) -> GroundTruth:
        """The true state at the current tick (see :class:`GroundTruth`): metrics only."""
        self._check_open()
        self._forward()
        m, d = self.model, self.data
        torso_rot = d.xmat[self._torso_body]
        tilt = math.acos(min(1.0, max(-1.0, float(torso_rot[8]))))
        foot_pose = np.empty((2, 3))
        corners = np.empty((2, 4, 2))
        for k, bid in enumerate(self._foot_bodies):
            rot = d.xmat[bid]
            foot_pose[k, 0:2] = d.xpos[bid, 0:2]
            foot_pose[k, 2] = math.atan2(float(rot[3]), float(rot[0]))
            geom = self._sole_geoms[k]
            rot = d.geom_xmat[geom].reshape(3, 3)  # sole_corners_xy, its box corners made once
            corners[k] = (d.geom_xpos[geom] + self._sole_corners_local[k] @ rot.T)[:, 0:2]
        # Per-foot sums in Python floats: the same operations, in the same order, as numpy's
        # elementwise ones (for a handful of contacts the numpy calls were most of the cost).
        force = [0.0, 0.0]
        moment_x, moment_y = [0.0, 0.0], [0.0, 0.0]
        others: list[str] = []
        floor = self._floor_geom
        sole_l, sole_r = self._sole_geoms
        contacts = d.contact  # field arrays over the ncon contacts (no per-contact structs)
        g1s, g2s = contacts.geom1.tolist(), contacts.geom2.tolist()
        on_floor = [i for i, g1 in enumerate(g1s) if g1 == floor or g2s[i] == floor]
        if on_floor:
            pos = contacts.pos.tolist()
        force6 = self._force6
        for i in on_floor:
            g1 = g1s[i]
            other = g2s[i] if g1 == floor else g1
            if other == sole_l or other == sole_r:
                mujoco.mj_contactForce(m, d, i, force6)
                # Normal force along the contact frame's first axis (the floor normal, +z).
                fn = max(0.0, float(force6[0]))
                k = 0 if other == sole_l else 1
                force[k] += fn
                moment_x[k] += fn * pos[i][0]
                moment_y[k] += fn * pos[i][1]
            else:
                body = int(m.geom_bodyid[other])
                if body not in self._foot_bodies:
                    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, body)
                    if name not in others:
                        others.append(name)
        total = force[0] + force[1]
        if total >= MIN_COP_FORCE_N:
            cop = np.array([moment_x[0] + moment_x[1], moment_y[0] + moment_y[1]]) / total
        else:
            cop = np.full(2, np.nan)
        return GroundTruth(
            time_s=float(d.time),
            torso_pos_world_m=d.xpos[self._torso_body].copy(),
            torso_tilt_rad=tilt,
            com_world_m=d.subtree_com[self._torso_body].copy(),
            q_rad=d.qpos[self._qpos_idx],
            hand_world_m=d.site_xpos[self._hand_sites],
            sole_world_m=d.site_xpos[self._sole_sites],
            foot_pose_world=foot_pose,
            sole_corners_world_m=corners,
            foot_force_n=np.array(force),
            cop_world_m=cop,
            floor_contact_bodies=tuple(others),
        )

    # -- internals -----------------------------------------------------------------------------
    def _noise_parts(self) -> tuple[tuple[int, float], ...]:
        """(count, standard deviation) of the readings' noise, in :meth:`read_state`'s order."""
        n = self.noise
        return ((N_JOINTS, n.encoder_rad), (3, n.gyro_rad_s), (3, n.accel_m_s2), (8, n.fsr_n))

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("MujocoTransport is closed")

    def _forward(self) -> None:
        # mj_step leaves sensors and contacts from before its last integration; recompute them
        # once per tick so readings, ground truth and qpos agree.
        if self._stale:
            mujoco.mj_forward(self.model, self.data)
            self._stale = False

    @staticmethod
    def _world_stream(seed: int | None) -> np.random.Generator:
        # Its own stream of the seed: the nominal world's draws (start offsets, push times,
        # sensor noise) stay the same in the robot-like world.
        return np.random.default_rng(None if seed is None else [int(seed), 0x0B07])

    @property
    def _push_force_n(self) -> float:
        if self.world is not None:
            return self.world.push_force_n
        return self.perturbations.push_force_n

    def _apply_world(self) -> None:
        """Restore the nominal model; in the robot-like world draw a RobotWorld and apply it."""
        if self.world_ranges is None:
            return  # the model as compiled (nothing else edits it but set_stiffness)
        m = self.model
        for name, value in self._nominal.items():
            getattr(m, name)[:] = value
        w = RobotWorld.draw(self._world_rng, m.nu, m.nbody, self.world_ranges, self._leg_servos)
        self.world = w
        self._noise_rng = np.random.default_rng(self._world_rng.integers(2**63))
        self._latency_steps = round(w.latency_s / float(m.opt.timestep))
        stall_nm = self._nominal["actuator_forcerange"][:, 1]
        self._heat = MotorHeat(w.motor_start_c, stall_nm)
        self._kp_world = self._nominal["actuator_gainprm"][:, 0] * w.stiffness_scale
        self._force_world = self._nominal["actuator_forcerange"] * w.battery_scale
        self._derate()
        dofs = m.jnt_dofadr[m.actuator_trnid[:, 0]]
        # The motor's torque-speed line: the joint carries at least the back-EMF damping b and
        # the servo gives back what b adds over the joint's own damping d, so that below the
        # force limit F the total damping is the lagged d + kv, and at F the joint turns at
        # most F / b (the no-load speed at the full battery and stall torque).
        passive = self._nominal["dof_damping"][dofs] * w.lag_scale
        joint = np.maximum(passive, self._motor_damping)
        m.dof_damping[dofs] = joint
        servo = self._nominal["actuator_biasprm"][:, 2] * w.lag_scale  # -kv
        m.actuator_biasprm[:, 2] = servo + (joint - passive)
        m.body_mass[:] = self._nominal["body_mass"] * w.mass_scale
        m.body_inertia[:] = self._nominal["body_inertia"] * w.mass_scale[:, None]
        m.body_ipos[:] = self._nominal["body_ipos"] + w.com_offset_m
        for geom in (self._floor_geom, *self._sole_geoms):
            m.geom_friction[geom, 0] = w.friction
        # The floor's softness; its priority makes its contact parameters every floor contact's.
        m.geom_solref[self._floor_geom] = (w.floor_timeconst_s, 1.0)
        m.geom_priority[self._floor_geom] = 1
        self._apply_soles(w)
        self._sole_corners_local = [sole_corners_local(m, g) for g in self._sole_geoms]
        mujoco.mj_setConst(m, self.data)

    def _apply_soles(self, w: RobotWorld) -> None:
        """The drawn sole outline, less the rubber rim's radius, as each foot's contact box (in
        its ankle frame), and the FSR zones resized to the box's quadrants."""
        m, nominal = self.model, self._nominal
        front, back, inner, outer = w.sole_edges_m
        half = np.array([0.5 * (front + back), 0.5 * (inner + outer)]) - w.sole_edge_radius_m
        for k, geom in enumerate(self._sole_geoms):
            left = k == 0
            centre = np.array([0.5 * (front - back), 0.5 * (outer - inner) * (1 if left else -1)])
            m.geom_size[geom, 0:2] = half
            m.geom_pos[geom, 0:2] = centre
            # Each zone reaches from the box centre to 2 mm past the box edge, on its quadrant's
            # side of the centre (as the model's zones do for the nominal box).
            zone_half = 0.5 * (half + 0.002)
            nominal_centre = nominal["geom_pos"][geom, 0:2]
            for site in self._fsr_zones[k]:
                side = np.sign(nominal["site_pos"][site, 0:2] - nominal_centre)
                m.site_size[site, 0:2] = zone_half
                m.site_pos[site, 0:2] = centre + side * zone_half

    def _derate(self) -> None:
        """Servo gains and torque limits of the robot-like world at the motors' temperatures."""
        factor = self._heat.derating()
        self._kp = self._kp_world * factor
        self.model.actuator_forcerange[:] = self._force_world * factor[:, None]
        set_servo_stiffness(self.model, self._kp, self._stiffness)

    def _robot_readings(self, quat, gyro, accel, fsr_l, fsr_r):
        """IMU and FSR readings with the drawn errors, noise and dropouts of the world."""
        w, rng = self.world, self._noise_rng
        biased = np.empty(4)
        mujoco.mju_mulQuat(biased, w.tilt_quat_wxyz(), quat)
        gyro = w.gyro_scale * gyro + w.gyro_bias_rad_s + rng.normal(0.0, w.gyro_noise_rad_s, 3)
        accel = w.accel_scale * accel + rng.normal(0.0, w.accel_noise_m_s2, 3)
        fsr = np.concatenate([fsr_l, fsr_r])
        fsr = w.fsr_gain * fsr + w.fsr_offset_n + rng.normal(0.0, w.fsr_noise_n, 8)
        fsr = np.maximum(fsr, 0.0)
        fsr[rng.random(8) < w.fsr_dropout] = 0.0
        return biased, gyro, accel, fsr[:4], fsr[4:]

    def _apply_start_offsets(self) -> None:
        p, m, d, rng = self.perturbations, self.model, self.data, self._rng
        if p.base_xy_m > 0.0:
            d.qpos[0:2] += rng.uniform(-p.base_xy_m, p.base_xy_m, 2)
        if p.base_yaw_rad > 0.0:
            yaw = rng.uniform(-p.base_yaw_rad, p.base_yaw_rad)
            turn = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
            quat = np.empty(4)
            mujoco.mju_mulQuat(quat, turn, d.qpos[3:7])
            d.qpos[3:7] = quat
        if p.joint_offset_rad > 0.0:
            offset = rng.uniform(-p.joint_offset_rad, p.joint_offset_rad, N_JOINTS)
            offset[self._hyp[1]] = offset[self._hyp[0]]
            lo = m.jnt_range[:, 0]
            hi = m.jnt_range[:, 1]
            jids = [_id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
            q = d.qpos[self._qpos_idx] + offset
            d.qpos[self._qpos_idx] = np.clip(q, lo[jids], hi[jids])
        if p.base_xy_m > 0.0 or p.base_yaw_rad > 0.0 or p.joint_offset_rad > 0.0:
            # Rest the lowest sole corner on the floor so the start neither drops nor penetrates.
            mujoco.mj_kinematics(m, d)
            lowest = min(self._lowest_corner_z(g) for g in self._sole_geoms)
            d.qpos[2] += _RESET_CLEARANCE_M - lowest

    def _lowest_corner_z(self, geom: int) -> float:
        d = self.data
        half = self.model.geom_size[geom]
        rot = d.geom_xmat[geom].reshape(3, 3)
        # z of the 8 corners: centre z + sum_j +-half_j * R[2, j]; the lowest takes every minus.
        return float(d.geom_xpos[geom, 2] - np.abs(rot[2]) @ half)

    def _draw_push_interval(self) -> float:
        lo, hi = self.perturbations.push_interval_s
        return float(self.data.time) + float(self._rng.uniform(lo, hi))

    def _update_push(self) -> None:
        p = self.perturbations
        force_n = self._push_force_n
        if force_n <= 0.0:
            return
        t = float(self.data.time) + 1e-9
        xfrc = self.data.xfrc_applied[self._torso_body]
        if self._push_end_s != -math.inf and t >= self._push_end_s:
            xfrc[:3] = 0.0
            self._push_end_s = -math.inf
            self._next_push_s = self._draw_push_interval()
        if t >= self._next_push_s:
            angle = self._rng.uniform(-math.pi, math.pi)
            xfrc[0] = force_n * math.cos(angle)
            xfrc[1] = force_n * math.sin(angle)
            xfrc[2] = 0.0
            self._push_end_s = float(self.data.time) + p.push_duration_s
            self._next_push_s = math.inf
