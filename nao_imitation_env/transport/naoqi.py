"""A real NAO as a :class:`~nao_imitation_env.transport.base.Transport`, over NAOqi (libqi).

:class:`NaoqiTransport` talks to ``ALMotion`` and ``ALMemory`` at a NAOqi address
(``tcp://<nao-ip>:9559``). Per control tick:

- :meth:`~NaoqiTransport.read_state`: one ``ALMemory.getListData`` for the 24 encoders, the
  inertial angles, gyroscope and accelerometer, the 8 FSRs, the battery charge, the fall
  manager's keys and, in turn, 4 of the 24 joint temperature statuses (all 24 every 6 ticks, and
  all at connect), converted to a :class:`RobotState` (SI units, accelerometer as specific
  force, FSRs in N, torso quaternion from AngleX/Y/Z, yaw as the robot's drifting AngleZ);
- :meth:`~NaoqiTransport.send`: one non-blocking ``ALMotion.setAngles`` of 23 angles (the 24 joints
  with the shared HipYawPitch motor named once, as LHipYawPitch) at ``fractionMaxSpeed`` 1: the
  controller's commands already respect the velocity limits, so the robot's own interpolation must
  not add lag; a failed call is noticed at the next tick, never waited for.

Safety: when the fall manager reports a fall (``ALMotion/RobotIsFalling`` or ``robotHasFallen``),
a joint's temperature status reaches 3, or the connection is lost, the transport stops commanding
at once (every later :meth:`~NaoqiTransport.send` is ignored) and raises
:class:`RobotFellError`, :class:`RobotFaultError` or :class:`RobotDisconnectedError`.
:meth:`~NaoqiTransport.close` puts a robot it drove to rest (``ALMotion.rest``: crouch, then
stiffness off) and says in one sentence what it did.

``qi`` is imported on :meth:`~NaoqiTransport.connect` only (the ``robot`` extra).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np

from nao_imitation_env.control.state import JointCommand, RobotState
from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.robot import almemory as keys
from nao_imitation_env.robot.constants import JOINT_NAMES, N_JOINTS
from nao_imitation_env.robot.libqi import import_qi

#: fractionMaxSpeed of the streamed setAngles (see the module docstring).
FRACTION_MAX_SPEED = 1.0
#: A sensor read that takes longer than this means the robot is gone, s.
READ_TIMEOUT_S = 0.4
#: Longest wait for wakeUp / rest, s.
POSTURE_TIMEOUT_S = 20.0
#: connect() refuses a robot whose torso is tilted more than this (lying, or being carried).
UPRIGHT_TILT_DEG = 30.0
#: Joint temperature statuses read per tick (in turn; see NaoqiTransport._build_keys).
TEMPERATURE_KEYS_PER_READ = 4
#: Where the values of a read are: 41 sensor values, the battery, then the fall flags.
_BATTERY = 41
_FALL = 42
#: Battery charge (0..1) under which each read warns once.
LOW_BATTERY = 0.2
#: The joints setAngles names: all but RHipYawPitch (one motor with LHipYawPitch).
COMMAND_JOINTS: tuple[str, ...] = tuple(n for n in JOINT_NAMES if n != "RHipYawPitch")
_COMMAND_IDX = np.array([JOINT_NAMES.index(n) for n in COMMAND_JOINTS])


class RobotConnectionError(NaoImitationError):
    """The robot cannot be reached (wrong address, nothing listening, no answer in time)."""


class RobotDisconnectedError(NaoImitationError):
    """The connection to the robot was lost while driving it."""


class RobotFellError(NaoImitationError):
    """NAO's fall manager reports a fall (it took over and turned the stiffness off)."""


class RobotFaultError(NaoImitationError):
    """The robot reports a fault that stops the run (a joint at temperature status 3)."""


class RobotCommandError(NaoImitationError, ValueError):
    """A command the transport refuses to send (wrong shape, NaN/inf); nothing was sent."""


def _first_line(exc: BaseException | str) -> str:
    """libqi's remote errors carry the server's traceback after the first line."""
    text = str(exc).strip()
    line = text.splitlines()[0] if text else type(exc).__name__ if not isinstance(exc, str) else ""
    return line.removeprefix("RuntimeError: ")


def quat_from_angles(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of ``Rz(yaw) Ry(pitch) Rx(roll)`` (NAO's AngleX, AngleY, AngleZ)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def check_robot_url(url: str) -> str:
    """``url`` if it has the form of a NAOqi address (``tcp://HOST:PORT`` or ``tcps://``), else
    :class:`RobotConnectionError`; nothing is resolved or connected."""
    if not (isinstance(url, str) and url.startswith(("tcp://", "tcps://")) and ":" in url[6:]):
        raise RobotConnectionError(
            f"robot address {url!r}: expected tcp://HOST:PORT, e.g. tcp://192.168.1.12:9559"
        )
    return url


class NaoqiTransport:
    """NAO over NAOqi at a fixed control rate (see the module docstring).

    Args:
        url: the robot's NAOqi address, ``tcp://HOST:PORT`` (classic port 9559).
        control_rate_hz: control ticks per second (the real-time loop paces them).
        dry_run: connect and read every sensor, but never stiffen, move or rest the robot.
        connect_timeout_s: longest wait for the connection and the services.
        stiffness_ramp_s: time over which :meth:`connect` raises the stiffness to 1.
    """

    def __init__(
        self,
        url: str,
        control_rate_hz: float = 50.0,
        *,
        dry_run: bool = False,
        connect_timeout_s: float = 5.0,
        stiffness_ramp_s: float = 1.0,
    ) -> None:
        if not (math.isfinite(control_rate_hz) and control_rate_hz > 0.0):
            raise ValueError(f"control_rate_hz must be > 0, got {control_rate_hz}")
        self.url = check_robot_url(url)
        self.control_period_s = 1.0 / control_rate_hz
        self.dry_run = bool(dry_run)
        self.connect_timeout_s = float(connect_timeout_s)
        self.stiffness_ramp_s = float(stiffness_ramp_s)
        #: Warnings raised by the last read_state (temperature status 2, low battery).
        self.warnings: list[str] = []
        self._session = None
        self._motion = None
        self._memory = None
        self._lost = threading.Event()
        self._stopped: str | None = None  # why commanding stopped (fall, fault, disconnect)
        self._commanded = False
        self._pending = None  # the last setAngles future
        self._stiffness = None
        self._hot: set[str] = set()
        self._battery_warned = False
        self._closed_with: str | None = None
        self._values: list = []
        self._stale_fall_keys: set[str] = set()
        self._first_read = True
        self._build_keys()

    def _build_keys(self) -> None:
        # Per read: the 41 sensor values RobotState needs, the battery, the fall flags, then
        # TEMPERATURE_KEYS_PER_READ of the 24 temperature statuses in turn (a full round every
        # 24 / TEMPERATURE_KEYS_PER_READ ticks: temperatures change over minutes, and each key
        # costs the read time).
        self._base_keys: list[str] = [keys.joint_key(j, keys.POSITION_SENSOR) for j in JOINT_NAMES]
        self._base_keys += [*keys.IMU_ANGLE_KEYS, *keys.GYRO_KEYS, *keys.ACCEL_KEYS]
        self._base_keys += [*keys.FSR_KEYS["left"], *keys.FSR_KEYS["right"]]
        self._base_keys.append(keys.BATTERY_CHARGE_KEY)
        self._fall_keys: list[str] = []
        self._status_keys = [keys.joint_key(j, keys.TEMPERATURE_STATUS) for j in JOINT_NAMES]
        self._status = np.zeros(N_JOINTS, dtype=int)
        self._reads = 0
        self._plan_reads()

    def _plan_reads(self) -> None:
        n = TEMPERATURE_KEYS_PER_READ
        head = self._base_keys + self._fall_keys
        self._groups = [list(range(i, min(i + n, N_JOINTS))) for i in range(0, N_JOINTS, n)]
        self._key_lists = [head + [self._status_keys[j] for j in g] for g in self._groups]
        self._all_keys = head + self._status_keys

    @property
    def memory_keys(self) -> tuple[str, ...]:
        """The ALMemory keys of one read_state, in order (the fall keys once connected)."""
        return tuple(self._key_lists[0])

    # -- connection ----------------------------------------------------------------------------
    def connect(self) -> None:
        """Connect, check the sensors answer, wake the robot and ramp its stiffness up.

        Raises RobotConnectionError (naming the URL) when nothing answers within
        ``connect_timeout_s``; RobotFellError if the robot is not upright or reports a fall;
        RobotFaultError if a joint is at temperature status 3. With ``dry_run`` the robot is
        only read. Calling it again once connected does nothing.
        """
        if self._session is not None:
            return
        qi = import_qi("driving a NAO")
        deadline = time.monotonic() + self.connect_timeout_s
        session = qi.Session()
        future = session.connect(self.url, _async=True)
        future.wait(int(self.connect_timeout_s * 1000))
        if not future.isFinished():
            future.cancel()
            session.close()
            raise RobotConnectionError(
                f"no NAOqi answer from {self.url} within {self.connect_timeout_s:g} s"
            )
        if future.hasError():
            session.close()
            raise RobotConnectionError(
                f"cannot connect to {self.url}: {_first_line(future.error())}"
            )
        self._session = session
        session.disconnected.connect(lambda *_: self._lost.set())
        try:
            self._motion = self._service("ALMotion", deadline)
            self._memory = self._service("ALMemory", deadline)
            self._probe_fall_keys()
            self._values = self._read_values(self._all_keys)  # every temperature status once
        except RobotConnectionError:
            session.close()
            raise
        self._check_upright()
        # A robotHasFallen left over from an earlier fall (the robot since stood up) is not a
        # new fall: during the run a fall is RobotIsFalling, or robotHasFallen turning true.
        self._stale_fall_keys = {
            k for k, v in zip(self._fall_keys, self._fall_flags(), strict=True) if v
        } - {keys.FALLING_KEY, keys.FALLING_KEY_OLD}
        self._check_fall()
        self._check_health(self._values, range(N_JOINTS))
        if self.dry_run:
            return
        self._wake_and_stiffen()

    def _service(self, name: str, deadline: float):
        future = self._session.service(name, _async=True)
        wait_ms = max(1, int((deadline - time.monotonic()) * 1000))
        future.wait(wait_ms)
        if future.isFinished() and not future.hasError():
            return future.value()
        error = _first_line(future.error()) if future.isFinished() else "no answer in time"
        raise RobotConnectionError(f"{self.url} has no usable {name} service: {error}")

    def _probe_fall_keys(self) -> None:
        """Keep the fall-manager keys this NAOqi publishes (versions name them differently)."""
        for key in (keys.FALLING_KEY, keys.FALLING_KEY_OLD, keys.HAS_FALLEN_KEY):
            future = self._memory.getData(key, _async=True)
            future.wait(int(READ_TIMEOUT_S * 1000))
            if not future.isFinished():
                raise RobotConnectionError(f"{self.url}: ALMemory does not answer")
            if not future.hasError():  # an unknown key is an error: this NAOqi lacks it
                self._fall_keys.append(key)
        if not any(k in self._fall_keys for k in (keys.FALLING_KEY, keys.FALLING_KEY_OLD)):
            self.warnings.append(
                f"{self.url} publishes no fall flag ({keys.FALLING_KEY}): falls are noticed from "
                "the IMU by the controller only"
            )
        self._plan_reads()

    def _check_upright(self) -> None:
        roll, pitch = float(self._values[24]), float(self._values[25])
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))
        if tilt > UPRIGHT_TILT_DEG:
            self._stop("the robot is not upright")
            raise RobotFellError(
                f"{self.url}: the robot is not upright (torso tilted {tilt:.0f} deg): stand it up"
                " before driving it"
            )

    def _wake_and_stiffen(self) -> None:
        motion = self._motion
        self._commanded = True  # from here on the robot may be stiff: close() rests it
        try:
            if not motion.robotIsWakeUp():
                self._wait(motion.wakeUp(_async=True), POSTURE_TIMEOUT_S, "wakeUp")
            self._check_fall()
            q = motion.getAngles(list(COMMAND_JOINTS), True)
            motion.setAngles(list(COMMAND_JOINTS), q, 0.1)  # hold here: nothing jumps
            start = np.array(motion.getStiffnesses(list(COMMAND_JOINTS)), dtype=float)
            steps = max(1, round(self.stiffness_ramp_s / 0.02))
            for k in range(1, steps + 1):
                s = start + (1.0 - start) * (k / steps)
                motion.setStiffnesses(list(COMMAND_JOINTS), s.tolist())
                time.sleep(self.stiffness_ramp_s / steps)
        except RuntimeError as exc:
            raise self._lost_or(exc, "waking the robot") from exc
        self._stiffness = 1.0

    def _wait(self, future, timeout_s: float, what: str) -> None:
        future.wait(int(timeout_s * 1000))
        if not future.isFinished():
            raise RobotConnectionError(f"{self.url}: {what} did not finish within {timeout_s:g} s")
        if future.hasError():
            raise RuntimeError(future.error())

    def _lost_or(self, exc: BaseException, doing: str) -> NaoImitationError:
        """RobotDisconnectedError if the session is gone, else a RobotFaultError for ``exc``."""
        if self._is_lost():
            self._stop("the connection was lost")
            return RobotDisconnectedError(f"lost the connection to {self.url} while {doing}")
        return RobotFaultError(f"{self.url} refused {doing}: {_first_line(exc)}")

    def _is_lost(self) -> bool:
        if self._lost.is_set():
            return True
        session = self._session
        if session is not None and not session.isConnected():
            self._lost.set()
        return self._lost.is_set()

    def _stop(self, reason: str) -> None:
        if self._stopped is None:
            self._stopped = reason

    # -- Transport protocol --------------------------------------------------------------------
    def _read_values(self, key_list: list[str]) -> list:
        if self._memory is None:
            raise RobotConnectionError(f"not connected to {self.url}: call connect() first")
        if self._is_lost():
            self._stop("the connection was lost")
            raise RobotDisconnectedError(f"lost the connection to {self.url}")
        future = self._memory.getListData(key_list, _async=True)
        future.wait(int(READ_TIMEOUT_S * 1000))
        if not future.isFinished():
            future.cancel()
            self._stop("the robot stopped answering")
            raise RobotDisconnectedError(
                f"{self.url} did not answer a sensor read within {READ_TIMEOUT_S * 1000:.0f} ms"
            )
        if future.hasError():
            error = future.error()
            if self._is_lost():
                self._stop("the connection was lost")
                raise RobotDisconnectedError(f"lost the connection to {self.url}")
            raise RobotConnectionError(
                f"{self.url}: reading the sensors failed: {_first_line(error)}"
            )
        return future.value()

    def read_state(self) -> RobotState:
        """The newest measurements (one getListData); time_s is ``time.monotonic()`` at the read.

        Raises RobotDisconnectedError, RobotFellError, RobotFaultError (and stops commanding).
        New warnings are in :attr:`warnings`.
        """
        group = self._groups[self._reads % len(self._groups)]
        values = self._read_values(self._key_lists[self._reads % len(self._groups)])
        self._reads += 1
        t = time.monotonic()
        # connect()'s warnings stay for the first read to report.
        self.warnings = self.warnings if self._first_read else []
        self._first_read = False
        self._values = values
        self._check_fall()
        self._check_health(values, group)
        v = np.asarray(values[:_BATTERY], dtype=float)
        return RobotState(
            time_s=t,
            q_rad=v[0:24].copy(),
            torso_quat_wxyz=quat_from_angles(v[24], v[25], v[26]),
            gyro_torso_rad_s=v[27:30].copy(),
            accel_torso_m_s2=keys.ACCEL_SIGN * v[30:33],
            fsr_left_n=v[33:37] * keys.G_M_S2,
            fsr_right_n=v[37:41] * keys.G_M_S2,
        )

    def _fall_flags(self) -> list:
        return self._values[_FALL : _FALL + len(self._fall_keys)]

    def _check_fall(self) -> None:
        flags = self._fall_flags()
        fallen = [
            k
            for k, v in zip(self._fall_keys, flags, strict=True)
            if v and k not in self._stale_fall_keys
        ]
        # A stale flag that drops re-arms: the next rise is a fall.
        self._stale_fall_keys &= {k for k, v in zip(self._fall_keys, flags, strict=True) if v}
        if fallen:
            self._stop("the robot fell")
            raise RobotFellError(
                f"{self.url}: the fall manager reports a fall ({', '.join(fallen)}); it took over "
                "and turned the stiffness off"
            )

    def _check_health(self, values: list, joints) -> None:
        """Temperature statuses of ``joints`` (the last values of the read) and the battery."""
        first = _FALL + len(self._fall_keys)
        self._status[list(joints)] = values[first : first + len(joints)]
        status = self._status.tolist()
        critical = [j for j, s in zip(JOINT_NAMES, status, strict=True) if s >= 3]
        if critical:
            self._stop("a joint overheated")
            raise RobotFaultError(
                f"{self.url}: temperature status 3 (critical, stiffness cut) on "
                f"{', '.join(critical)}: stopped; let the robot cool down"
            )
        hot = {j for j, s in zip(JOINT_NAMES, status, strict=True) if s >= 2}
        if hot - self._hot:
            self.warnings.append(
                f"temperature status 2 (very hot, stiffness reduced) on {', '.join(sorted(hot))}"
            )
        self._hot = hot
        charge = float(values[_BATTERY])
        if charge < LOW_BATTERY and not self._battery_warned:
            self.warnings.append(f"battery low: {charge * 100:.0f} % charge")
        self._battery_warned = charge < LOW_BATTERY

    def send(self, command: JointCommand) -> None:
        """Hand the 24 targets to ALMotion (one non-blocking setAngles); nothing in dry run or
        after a fall, fault or disconnect. Raises RobotCommandError for NaN/inf or a wrong shape,
        RobotDisconnectedError/RobotFaultError when the previous setAngles failed."""
        q = np.asarray(command.q_cmd_rad, dtype=float)
        if q.shape != (N_JOINTS,):
            raise RobotCommandError(f"q_cmd_rad must have shape ({N_JOINTS},), got {q.shape}")
        if not np.all(np.isfinite(q)):
            bad = [JOINT_NAMES[i] for i in np.flatnonzero(~np.isfinite(q))]
            raise RobotCommandError(f"q_cmd_rad is not finite for {', '.join(bad)}")
        stiffness = float(command.stiffness)
        if not 0.0 <= stiffness <= 1.0:
            raise RobotCommandError(f"stiffness must be in [0, 1], got {command.stiffness}")
        if self.dry_run or self._stopped is not None:
            return
        if self._motion is None:
            raise RobotConnectionError(f"not connected to {self.url}: call connect() first")
        self._check_pending()
        motion = self._motion
        try:
            if stiffness != self._stiffness:
                motion.setStiffnesses(list(COMMAND_JOINTS), stiffness, _async=True)
                self._stiffness = stiffness
            self._pending = motion.setAngles(
                list(COMMAND_JOINTS), q[_COMMAND_IDX].tolist(), FRACTION_MAX_SPEED, _async=True
            )
        except RuntimeError as exc:
            raise self._lost_or(exc, "setAngles") from exc

    def _check_pending(self) -> None:
        pending = self._pending
        if pending is not None and pending.isFinished() and pending.hasError():
            self._pending = None
            raise self._lost_or(RuntimeError(pending.error()), "setAngles")
        if self._is_lost():
            self._stop("the connection was lost")
            raise RobotDisconnectedError(f"lost the connection to {self.url}")

    def wait_next_tick(self) -> float:
        """Returns ``time.monotonic()`` at once: the real-time scheduler paces the loop."""
        return time.monotonic()

    def close(self) -> str:
        """Leave the robot safe and disconnect; returns one sentence saying what was done.

        A robot this transport stiffened and drove is put to rest (crouch, stiffness off). After
        a fall or fault, in dry run or after a lost connection nothing more is sent. Safe to call
        twice (the same sentence again).
        """
        if self._closed_with is not None:
            return self._closed_with
        self._closed_with = self._release()
        if self._session is not None:
            try:
                self._session.close()
            except RuntimeError:
                pass
        self._motion = self._memory = None
        return self._closed_with

    def _release(self) -> str:
        if self._session is None:
            return f"never connected to {self.url}: nothing to release"
        if self.dry_run:
            return f"dry run: nothing was sent to {self.url}; the robot was left as it was found"
        if self._is_lost():
            return (
                f"the connection to {self.url} was lost: the robot holds its last targets (or its "
                "fall manager took over); check it before approaching"
            )
        if self._stopped == "the robot fell":
            return (
                "the robot fell: its fall manager turned the stiffness off; nothing more was sent"
            )
        if not self._commanded:
            return f"nothing was sent to {self.url}; the robot was left as it was found"
        try:
            self._wait(self._motion.rest(_async=True), POSTURE_TIMEOUT_S, "rest")
        except (RuntimeError, RobotConnectionError) as exc:
            return (
                f"rest() failed on {self.url} ({_first_line(exc)}): the robot may still be stiff; "
                "hold it and switch it off by hand"
            )
        why = f" after {self._stopped}" if self._stopped else ""
        return f"put the robot to rest{why}: crouched, stiffness off"
