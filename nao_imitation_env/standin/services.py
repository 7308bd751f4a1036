"""ALMotion and ALMemory of the stand-in NAO, served over libqi, plus ``StandIn`` (fault controls).

The methods keep NAOqi's names, argument order and semantics for the subset the robot client
uses. libqi does not enforce the advertised types of Python-hosted services, so every argument is
checked here as the robot would: a joint or chain name it does not know, a length mismatch, a
value that is not a finite number (bool, NaN, inf, nested lists), a ``fractionMaxSpeed`` outside
(0, 1] raise ``RuntimeError`` with a message naming the method and the argument; nothing of a
refused call is applied. The client sees the error as a ``RuntimeError`` from the call.

``StandIn`` is not a NAOqi service: it lets a test (or a rehearsal) in another process give the
robot the faults a real one has (a hot joint, a low battery, a push) and put it back on its feet.
"""

from __future__ import annotations

import math
import time

import qi

from nao_imitation_env.robot.almemory import CHAINS
from nao_imitation_env.robot.constants import JOINT_NAMES
from nao_imitation_env.standin.body import DEVICE_PERIOD_S, SimulatedNao

_JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
#: wakeUp: stiffness ramp and the move to ``stand``; rest: the move to the crouch (s).
WAKE_STIFFNESS_RAMP_S = 0.5
POSTURE_MOVE_S = 2.5


def _is_number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _number(method: str, what: str, value: object) -> float:
    if not _is_number(value):
        raise RuntimeError(f"ALMotion::{method}: {what} must be a number, got {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise RuntimeError(f"ALMotion::{method}: {what} is not finite: {value!r}")
    return x


def resolve_joints(method: str, names: object) -> list[int]:
    """Joint indices (JOINT_NAMES) of a joint name, a chain name or a list of joint names."""
    if isinstance(names, str):
        if names in CHAINS:
            return [_JOINT_INDEX[n] for n in CHAINS[names]]
        names = [names]
    if not isinstance(names, (list, tuple)) or not names:
        raise RuntimeError(f"ALMotion::{method}: names must be a name or a list of names")
    out = []
    for name in names:
        if not isinstance(name, str) or name not in _JOINT_INDEX:
            raise RuntimeError(f"ALMotion::{method}: unknown joint name {name!r}")
        out.append(_JOINT_INDEX[name])
    return out


def _values(method: str, what: str, values: object, n: int, allow_scalar: bool) -> list[float]:
    """``n`` finite numbers from a list (or one number repeated, if ``allow_scalar``)."""
    if _is_number(values) and (allow_scalar or n == 1):
        return [_number(method, what, values)] * n
    if not isinstance(values, (list, tuple)):
        raise RuntimeError(f"ALMotion::{method}: {what} must be a list of numbers")
    if len(values) != n:
        raise RuntimeError(
            f"ALMotion::{method}: {len(values)} {what} for {n} joints (lengths must match)"
        )
    return [_number(method, f"{what}[{i}]", v) for i, v in enumerate(values)]


def _by_motor(body: SimulatedNao, joints: list[int], values: list[float]) -> dict[int, float]:
    """Values per motor; LHipYawPitch wins over RHipYawPitch on their shared motor."""
    out: dict[int, float] = {}
    left = _JOINT_INDEX["LHipYawPitch"]
    for joint, value in zip(joints, values, strict=True):
        motor = int(body.motor_of_joint[joint])
        if motor in out and joint != left:
            continue
        out[motor] = value
    return out


@qi.multiThreaded()
class ALMotion:
    """The stand-in's ALMotion (see the module docstring)."""

    def __init__(self, body: SimulatedNao) -> None:
        self._body = body

    def setAngles(self, names, angles, fractionMaxSpeed) -> None:  # noqa: N802, N803
        """New targets, reached at ``fractionMaxSpeed`` of each joint's maximum speed;
        non-blocking, replaces earlier targets. Angles outside a joint's range are clipped."""
        joints = resolve_joints("setAngles", names)
        values = _values("setAngles", "angles", angles, len(joints), allow_scalar=False)
        fraction = _number("setAngles", "fractionMaxSpeed", fractionMaxSpeed)
        if not 0.0 < fraction <= 1.0:
            raise RuntimeError(f"ALMotion::setAngles: fractionMaxSpeed {fraction} not in (0, 1]")
        self._body.set_targets(_by_motor(self._body, joints, values), fraction)

    def getAngles(self, names, useSensors) -> list:  # noqa: N802, N803
        joints = resolve_joints("getAngles", names)
        if not isinstance(useSensors, bool):
            raise RuntimeError(f"ALMotion::getAngles: useSensors must be a bool: {useSensors!r}")
        return self._body.angles(joints, useSensors)

    def setStiffnesses(self, names, stiffnesses) -> None:  # noqa: N802
        """Stiffness 0..1 (clipped) per joint, or one value for all the named joints."""
        joints = resolve_joints("setStiffnesses", names)
        values = _values("setStiffnesses", "stiffnesses", stiffnesses, len(joints), True)
        self._body.set_stiffnesses(_by_motor(self._body, joints, values))

    def getStiffnesses(self, names) -> list:  # noqa: N802
        return self._body.stiffnesses(resolve_joints("getStiffnesses", names))

    def getJointNames(self, name) -> list:  # noqa: N802
        return [JOINT_NAMES[j] for j in resolve_joints("getJointNames", name)]

    def robotIsWakeUp(self) -> bool:  # noqa: N802
        return bool(self._body.awake)

    def wakeUp(self) -> None:  # noqa: N802
        """Blocking: hold the current pose, ramp stiffness to 1, move to ``stand``.

        Waking clears the fall flags (a fallen robot is woken after being stood up)."""
        body = self._body
        with body.lock:
            if body.awake:
                return
            body.falling = body.fallen = False
            hold = body.angles(list(body.joint_of_motor), True)
            body.move_to(hold, DEVICE_PERIOD_S)
            start = body.stiffness.copy()
        steps = max(1, round(WAKE_STIFFNESS_RAMP_S / DEVICE_PERIOD_S))
        for k in range(1, steps + 1):
            s = start + (1.0 - start) * k / steps
            body.set_stiffnesses(dict(enumerate(s.tolist())))
            time.sleep(DEVICE_PERIOD_S)
        with body.lock:
            body.awake = True
            body.move_to(body.stand_motor_rad, POSTURE_MOVE_S)
        self._wait_reached(POSTURE_MOVE_S)

    def rest(self) -> None:
        """Blocking: move to the crouch, then stiffness 0 everywhere; the robot is not awake."""
        body = self._body
        if not body.awake:
            return
        body.move_to(body.crouch_motor_rad, POSTURE_MOVE_S)
        self._wait_reached(POSTURE_MOVE_S)
        with body.lock:
            body.awake = False
            body.set_stiffnesses(dict.fromkeys(range(body.model.nu), 0.0))

    def setFallManagerEnabled(self, enabled) -> None:  # noqa: N802
        if not isinstance(enabled, bool):
            raise RuntimeError(f"ALMotion::setFallManagerEnabled: not a bool: {enabled!r}")
        self._body.fall_manager_enabled = enabled

    def getFallManagerEnabled(self) -> bool:  # noqa: N802
        return bool(self._body.fall_manager_enabled)

    def _wait_reached(self, duration_s: float) -> None:
        deadline = time.monotonic() + 2.0 * duration_s + 1.0
        while not self._body.reached() and time.monotonic() < deadline:
            time.sleep(DEVICE_PERIOD_S)


@qi.multiThreaded()
class ALMemory:
    """The stand-in's ALMemory: the device loop's sensor view, NAOqi keys and units."""

    def __init__(self, body: SimulatedNao) -> None:
        self._body = body

    def getData(self, key):  # noqa: N802
        if not isinstance(key, str):
            raise RuntimeError(f"ALMemory::getData: the key must be a string, got {key!r}")
        memory = self._body.memory()
        if key not in memory:
            raise RuntimeError(f"ALMemory::getData: there is no data for the key {key!r}")
        return memory[key]

    def getListData(self, keys) -> list:  # noqa: N802
        if not isinstance(keys, (list, tuple)):
            raise RuntimeError("ALMemory::getListData: keys must be a list of strings")
        memory = self._body.memory()  # one cycle's view for the whole list
        out = []
        for key in keys:
            if not isinstance(key, str) or key not in memory:
                raise RuntimeError(f"ALMemory::getListData: there is no data for the key {key!r}")
            out.append(memory[key])
        return out

    def getDataListName(self) -> list:  # noqa: N802
        return sorted(self._body.memory())


@qi.multiThreaded()
class StandIn:
    """Faults and resets for tests and rehearsals (not a NAOqi service)."""

    def __init__(self, body: SimulatedNao) -> None:
        self._body = body

    def reset(self) -> None:
        """Back to standing in ``stand``, awake, no fall, no fault."""
        self._body.reset()

    def setTemperatureStatus(self, joint, status) -> None:  # noqa: N802
        """Force a joint's temperature status (0 normal .. 3 critical: stiffness 0)."""
        (index,) = resolve_joints("setTemperatureStatus", [joint])
        if not isinstance(status, int) or isinstance(status, bool) or not 0 <= status <= 3:
            raise RuntimeError(f"StandIn::setTemperatureStatus: status must be 0..3: {status!r}")
        self._body.set_temperature_status(index, status)

    def setBatteryCharge(self, charge) -> None:  # noqa: N802
        value = _number("setBatteryCharge", "charge", charge)
        if not 0.0 <= value <= 1.0:
            raise RuntimeError(f"StandIn::setBatteryCharge: charge must be in [0, 1]: {value}")
        self._body.set_battery_charge(value)

    def push(self, fx, fy, fz, duration) -> None:
        """A force (N, world) on the torso for ``duration`` s."""
        force = tuple(_number("push", "force", f) for f in (fx, fy, fz))
        self._body.push(force, _number("push", "duration", duration))

    def setAnglesCount(self) -> int:  # noqa: N802
        """How many setAngles calls ALMotion accepted since the start (for tests)."""
        return int(self._body.set_angles_calls)

    def torsoHeight(self) -> float:  # noqa: N802
        """Height of the torso origin above the floor, m (ground truth, for tests)."""
        return self._body.torso_height_m()
