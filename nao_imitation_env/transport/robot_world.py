"""The robot-like world: what a real NAO does that the exact model does not, drawn per seed.

A :class:`RobotWorld` holds one draw of the deviations of a real robot from the model
(:meth:`RobotWorld.draw` from a :class:`RobotWorldRanges` and a generator);
:class:`~nao_imitation_env.transport.mujoco_sim.MujocoTransport` applies it to its own copy of
the MuJoCo model and to its command and sensor paths. The controller keeps the nominal model
(it estimates only its legs' servo gain, from its own commands and encoders): the gap between
the two is what a robot is.

Ranges and where they come from (``reference/NAO_MODEL.md`` for the published figures):

===========================  ==================  ==================================================
effect                       range (uniform)     source
===========================  ==================  ==================================================
command latency              20 to 40 ms         ALMotion's 20 ms cycle plus one or two 10 ms DCM
                             (1 to 2 ticks at    cycles (commands must reach the DCM more than one
                             50 Hz)              cycle ahead); a measured figure was not found
servo stiffness (kp)         x0.7 to x1.3        assumed (the issue's range): gains not published
leg servo stiffness          x0.35 to x1.0 of    the model's leg kp 60 is assumed; the one gain
                             the model's 60      identified publicly (HULKs, NAO V6) is 21.1 =
                             N m/rad, one draw   x0.35: the range spans the two. One draw for all
                             for both legs, then leg servos: the gain is the robot's (its motor
                             the x0.7-1.3 above  boards and gears), the spread between joints
                             per joint           is the x0.7-1.3. Arms and head use 21.1 already
servo lag (kv, damping)      x0.7 to x1.3        assumed, as stiffness
motor torque-speed line      stall torque to 0   DC motor physics with published figures: the
                             at the no-load      joint velocity limits are the motors' no-load
                             speed               speed through the gear (8000 rpm / 201.3 =
                                                 4.16 rad/s, Aldebaran's V3.3 motor page); the
                                                 stall torque is the model's force limit. Every
                                                 servo gets at least that back-EMF damping
battery voltage              x0.857 to x1.0 on   NAO's pack: six Li-ion cells in series (a pack
                             stall torque and    opened for repair: six 18650 cells), 25.2 V full
                             no-load speed       (4.2 V a cell) to 21.6 V nominal (3.6 V); a DC
                                                 motor's stall torque and no-load speed scale
                                                 with it
motor temperature at the     25 to 70 C per      assumed: from a cold robot to one that has
start                        motor               worked for a while in the session
motor heating                first order, 60 s,  the winding's copper loss goes with the torque
                             to 60 K over 25 C   squared; its steady rise at the nominal torque
                             at the nominal      (0.21 of stall: 12.3 of 59.5 mN m for the leg
                             torque              motor, 3.4 of 15.1 for the arm motor, Aldebaran's
                                                 V3.3 motor page) is the winding's limit (assumed
                                                 85 C); the time constant is assumed
hot derating                 kp and torque limit Aldebaran: HOT starts reducing stiffness,
                             x1 at 60 C to x0.7  VERY_HOT by over 30 %; the 60 and 75 C
                             at 75 C and above   thresholds are assumed (unpublished)
sole outline (ankle frame)   front 93.5 to 114,  the published outlines disagree (reference/
                             back 48 to 54,      nao_v5_h25.json foot_sole: B-Human 114/48/38/48,
                             inner 37.5 to 44,   Nao Devils 104/54/44/44, Webots 93.5/53.5/37.5/
                             outer 44 to 51.5 mm 51.5); each edge is drawn between them, the
                                                 controller keeps B-Human's
rubber sole edge radius      2 to 6 mm           assumed (not published; the sole's rubber is
                                                 rounded at its rim): the contact box is the
                                                 outline less the radius on each side
link mass (and inertia)      x0.95 to x1.05      assumed ("a few per cent"): B-Human calibrate
                                                 their V5s' masses because they differ
link CoM offset              +-3 mm per axis     assumed ("a few mm")
floor friction               0.4 to 1.0          not published; 0.7 to 1.0 suggested for carpet,
                                                 assumed down to 0.4 for a hard, smooth floor
floor softness (contact      0.02 to 0.06 s      assumed: a hard floor (MuJoCo's default contact:
time constant)                                   the standing soles' corners sink 0.1 to 0.4 mm)
                                                 to a carpet (about four times deeper); no
                                                 measured pile compression under a NAO was found
IMU attitude bias            +-1 deg roll/pitch  the attitude integrates the gyro and drifts;
                                                 size assumed
gyro scale, bias, noise      +-5 %, +-0.5 deg/s, V3/V4 spec: gyro about 5 %; bias and noise
                             0.003 rad/s         assumed
accelerometer scale, noise   +-1 %, 0.02 m/s^2   V3/V4 spec: about 1 %; noise assumed
FSR gain per sensor          x0.7 to x1.3        Aldebaran: the total weight is not accurate enough
FSR offset per sensor        +-1 N               to be meaningful; published comparisons find the
FSR noise                    0.5 N               factory FSRs' CoP much less precise than force
FSR dropout                  p = 0 to 0.02 per   shoes; sizes assumed. A dropped-out sensor
                             sensor and tick     reads 0 N for that tick
encoder backlash             0 to 0.5 deg per    not published (assumed): the joint target passes
                             joint               through a play of that width (the motor turns
                                                 through the gear's dead band before the joint
                                                 moves)
pushes                       2 to 6 N on the     assumed (cables, a hand, a bump): 4 to 12 % of
                             torso, 0.1 s, every the robot's weight
                             2 to 4 s
===========================  ==================  ==================================================

Not modelled: the rubber's compression (a sole a few mm thick of a few MPa tilts well under a
milliradian under NAO's weight; MuJoCo's default contact is already softer), and elastic gears
as a spring between rotor and joint (a joint per gear; with the rotor's inertia moved off the
joint, the foot's own inertia is too small for an explicit spring at the 2 ms step). Their
static effect, a softer joint, is in the leg stiffness range, whose low end is the gain HULKs
identified on a real robot.

The motors heat with the torque of each tick's last physics step (:class:`MotorHeat`).

Everything is deterministic under the seed: the drawn parameters come from one generator, the
per-tick noise and dropouts from another, both derived from the transport's seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nao_imitation_env.errors import NaoImitationError

#: The worlds ``--world`` names.
WORLDS: tuple[str, ...] = ("nominal", "robot")


class UnknownWorldError(NaoImitationError, ValueError):
    """A world name other than those in WORLDS."""


def check_world(name: str) -> str:
    """``name`` if it is one of WORLDS, else :class:`UnknownWorldError`."""
    if name not in WORLDS:
        raise UnknownWorldError(f"world {name!r}: expected one of {', '.join(WORLDS)}")
    return name


@dataclass(frozen=True)
class RobotWorldRanges:
    """The ranges a :class:`RobotWorld` is drawn from (see the module docstring's table).

    ``(lo, hi)`` pairs are uniform ranges; probabilities are per sensor and tick (FSR dropout);
    noise figures are standard deviations.
    """

    latency_s: tuple[float, float] = (0.020, 0.040)
    stiffness_scale: tuple[float, float] = (0.7, 1.3)
    leg_stiffness_scale: tuple[float, float] = (21.1 / 60.0, 1.0)
    lag_scale: tuple[float, float] = (0.7, 1.3)
    motor_start_c: tuple[float, float] = (25.0, 70.0)
    mass_scale: tuple[float, float] = (0.95, 1.05)
    com_offset_m: float = 0.003
    friction: tuple[float, float] = (0.4, 1.0)
    floor_timeconst_s: tuple[float, float] = (0.02, 0.06)
    imu_tilt_bias_rad: float = math.radians(1.0)
    gyro_scale: float = 0.05
    gyro_bias_rad_s: float = math.radians(0.5)
    gyro_noise_rad_s: float = 0.003
    accel_scale: float = 0.01
    accel_noise_m_s2: float = 0.02
    fsr_gain: tuple[float, float] = (0.7, 1.3)
    fsr_offset_n: float = 1.0
    fsr_noise_n: float = 0.5
    fsr_dropout: tuple[float, float] = (0.0, 0.02)
    backlash_rad: tuple[float, float] = (0.0, math.radians(0.5))
    push_force_n: tuple[float, float] = (2.0, 6.0)
    battery_scale: tuple[float, float] = (21.6 / 25.2, 1.0)
    sole_front_m: tuple[float, float] = (0.0935, 0.114)
    sole_back_m: tuple[float, float] = (0.048, 0.054)
    sole_inner_m: tuple[float, float] = (0.0375, 0.044)
    sole_outer_m: tuple[float, float] = (0.044, 0.0515)
    sole_edge_radius_m: tuple[float, float] = (0.002, 0.006)


@dataclass(frozen=True)
class RobotWorld:
    """One draw of a robot's deviations from the model.

    Attributes:
        latency_s: delay from :meth:`send` to the servos taking the command, s.
        stiffness_scale: (nu,) factor on each actuator's kp (before the hot derating).
        lag_scale: (nu,) factor on each actuator's kv and its joint's damping.
        motor_start_c: (nu,) each servo motor's temperature at the start, deg C.
        mass_scale: (nbody,) factor on each body's mass and inertia (world body 1).
        com_offset_m: (nbody, 3) offset of each body's CoM in its frame, m (world body 0).
        friction: sliding friction coefficient of the floor against the soles.
        imu_tilt_bias_rad: (2,) roll, pitch error of the IMU attitude, rad.
        gyro_scale, gyro_bias_rad_s: (3,) factor and offset of the gyro.
        accel_scale: (3,) factor of the accelerometer.
        fsr_gain, fsr_offset_n: (8,) per FSR (left four, then right four).
        fsr_dropout: probability that an FSR reads 0 at a tick.
        backlash_rad: (nu,) play width in each actuator's target, rad.
        push_force_n: magnitude of the pushes on the torso, N.
        gyro_noise_rad_s, accel_noise_m_s2, fsr_noise_n: per-tick noise (standard deviations).
        battery_scale: supply voltage over the full pack's (scales stall torques and no-load
            speeds: every servo's force range, before the hot derating).
        sole_edges_m: (4,) the soles' outline from the ankle: front, back, inner, outer, m.
        sole_edge_radius_m: the rubber soles' edge radius (contact box inset on each side), m.
        floor_timeconst_s: the floor's contact time constant (MuJoCo solref), s.
    """

    latency_s: float
    stiffness_scale: np.ndarray
    lag_scale: np.ndarray
    motor_start_c: np.ndarray
    mass_scale: np.ndarray
    com_offset_m: np.ndarray
    friction: float
    imu_tilt_bias_rad: np.ndarray
    gyro_scale: np.ndarray
    gyro_bias_rad_s: np.ndarray
    accel_scale: np.ndarray
    fsr_gain: np.ndarray
    fsr_offset_n: np.ndarray
    fsr_dropout: float
    backlash_rad: np.ndarray
    push_force_n: float
    gyro_noise_rad_s: float
    accel_noise_m_s2: float
    fsr_noise_n: float
    battery_scale: float
    sole_edges_m: np.ndarray
    sole_edge_radius_m: float
    floor_timeconst_s: float

    @classmethod
    def draw(
        cls,
        rng: np.random.Generator,
        n_actuators: int,
        n_bodies: int,
        ranges: RobotWorldRanges,
        leg: np.ndarray | None = None,
    ) -> RobotWorld:
        """Draw every parameter from ``ranges`` with ``rng`` (always in the same order);
        ``leg`` (n_actuators,) bool marks the leg servos (``leg_stiffness_scale``)."""
        r = ranges

        def uni(bounds: tuple[float, float], size=None):
            return rng.uniform(bounds[0], bounds[1], size)

        def sym(half: float, size=None):
            return rng.uniform(-half, half, size)

        latency = float(uni(r.latency_s))
        stiffness = uni(r.stiffness_scale, n_actuators)
        legs = uni(r.leg_stiffness_scale)  # one gain for the robot's legs, not per joint
        if leg is not None:
            stiffness = np.where(leg, stiffness * legs, stiffness)
        lag = uni(r.lag_scale, n_actuators)
        motor_start = uni(r.motor_start_c, n_actuators)
        mass = uni(r.mass_scale, n_bodies)
        mass[0] = 1.0
        com = sym(r.com_offset_m, (n_bodies, 3))
        com[0] = 0.0
        return cls(
            latency_s=latency,
            stiffness_scale=stiffness,
            lag_scale=lag,
            motor_start_c=motor_start,
            mass_scale=mass,
            com_offset_m=com,
            friction=float(uni(r.friction)),
            imu_tilt_bias_rad=sym(r.imu_tilt_bias_rad, 2),
            gyro_scale=1.0 + sym(r.gyro_scale, 3),
            gyro_bias_rad_s=sym(r.gyro_bias_rad_s, 3),
            accel_scale=1.0 + sym(r.accel_scale, 3),
            fsr_gain=uni(r.fsr_gain, 8),
            fsr_offset_n=sym(r.fsr_offset_n, 8),
            fsr_dropout=float(uni(r.fsr_dropout)),
            backlash_rad=uni(r.backlash_rad, n_actuators),
            push_force_n=float(uni(r.push_force_n)),
            gyro_noise_rad_s=r.gyro_noise_rad_s,
            accel_noise_m_s2=r.accel_noise_m_s2,
            fsr_noise_n=r.fsr_noise_n,
            battery_scale=float(uni(r.battery_scale)),
            sole_edges_m=np.array(
                [uni(b) for b in (r.sole_front_m, r.sole_back_m, r.sole_inner_m, r.sole_outer_m)]
            ),
            sole_edge_radius_m=float(uni(r.sole_edge_radius_m)),
            floor_timeconst_s=float(uni(r.floor_timeconst_s)),
        )

    def tilt_quat_wxyz(self) -> np.ndarray:
        """The attitude error as a rotation (roll about x, then pitch about y), wxyz."""
        roll, pitch = (float(v) for v in self.imu_tilt_bias_rad)
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        # q_pitch * q_roll
        return np.array([cp * cr, cp * sr, sp * cr, -sp * sr])

    def summary(self) -> dict:
        """The drawn scalars, for a report or a log line."""
        return {
            "latency_ms": round(1000.0 * self.latency_s, 2),
            "stiffness_scale_range": [
                round(float(self.stiffness_scale.min()), 3),
                round(float(self.stiffness_scale.max()), 3),
            ],
            "hot_joints": int((self.motor_start_c > MotorHeat.HOT_C).sum()),
            "friction": round(self.friction, 3),
            "fsr_dropout": round(self.fsr_dropout, 4),
            "push_force_n": round(self.push_force_n, 2),
            "battery_scale": round(self.battery_scale, 3),
            "sole_edges_mm": [round(1000.0 * float(v), 1) for v in self.sole_edges_m],
            "sole_edge_radius_mm": round(1000.0 * self.sole_edge_radius_m, 2),
            "floor_timeconst_ms": round(1000.0 * self.floor_timeconst_s, 1),
        }


def play(previous_rad: np.ndarray, target_rad: np.ndarray, width_rad: np.ndarray) -> np.ndarray:
    """The play (backlash) operator: the output moves only when the input leaves the band of
    ``width`` centred on it, then trails the input by half the width."""
    half = 0.5 * width_rad
    return np.clip(previous_rad, target_rad - half, target_rad + half)


class MotorHeat:
    """The servo motors' winding temperatures and the firmware's derating of hot joints.

    Each motor heats with its copper loss, which goes with the torque squared, and cools to the
    ambient air (first order)::

        dT/dt = (RISE_K * (tau / tau_nominal)^2 - (T - AMBIENT_C)) / TIME_CONSTANT_S

    ``tau_nominal`` is NOMINAL_OVER_STALL of the stall torque. A joint above HOT_C loses
    stiffness and torque linearly down to VERY_HOT_SCALE at VERY_HOT_C and above.

    Args:
        start_c: (nu,) temperatures at the start, deg C (copied).
        stall_torque_nm: (nu,) each servo's stall torque (force limit), N m.
    """

    AMBIENT_C = 25.0
    RISE_K = 60.0
    TIME_CONSTANT_S = 60.0
    NOMINAL_OVER_STALL = 0.21
    HOT_C = 60.0
    VERY_HOT_C = 75.0
    VERY_HOT_SCALE = 0.7

    def __init__(self, start_c: np.ndarray, stall_torque_nm: np.ndarray) -> None:
        self.temperature_c = np.array(start_c, dtype=float)
        self._inv_nominal_nm = 1.0 / (self.NOMINAL_OVER_STALL * np.asarray(stall_torque_nm))

    def step(self, torque_nm: np.ndarray, dt_s: float) -> None:
        """Advance the temperatures by ``dt_s`` under the motors' torques (nu,), N m (explicit
        Euler: the time constant is thousands of control periods)."""
        load = np.square(torque_nm * self._inv_nominal_nm)
        rise = self.RISE_K * load - (self.temperature_c - self.AMBIENT_C)
        self.temperature_c += (dt_s / self.TIME_CONSTANT_S) * rise

    def derating(self) -> np.ndarray:
        """(nu,) factor on each servo's stiffness and torque limit at its temperature."""
        hot = (self.temperature_c - self.HOT_C) / (self.VERY_HOT_C - self.HOT_C)
        return 1.0 - (1.0 - self.VERY_HOT_SCALE) * np.clip(hot, 0.0, 1.0)
