"""The real-time loop: the newest human pose and the robot's state in, a joint command out.

Every tick of a :class:`~nao_imitation_env.realtime.scheduler.FixedRateScheduler` (period ``T``
of the transport), top to bottom::

    if a pose of the stream is expected within the tick's window (:mod:`.pose_window`):
        idle until just before it is expected  # which may be a little before the due time
    else:
        idle until the due time
    state = transport.read_state()             # encoders, IMU, FSRs
    controller.prepare(state)                  # when imitating: the work without the pose
    pose  = the first pose that arrives after the read, waited for until the window's end
            if one is expected by then; else source.poll(now), the newest (never blocks)
    if the stream is fresh (age < stale_s) and calibrated:
        (re)engage once: controller.reset(state, last command, calibration)
        command = controller.step(pose.frame, state)
    else:                                      # no human: hold, then back to stand
        command = stand_return.step(now)
    transport.send(command)                    # latency = now - pose.arrival_s
    transport.wait_next_tick()                 # simulation: physics; robot: returns at once
    spare time: Python's garbage collection (:mod:`.spare_gc`), the recorder's formatting

The tick so takes a pose that arrives after its sensor read, within a window that ends early
enough for the command and the rest of the tick's work to fit in the period; only the
controller lies between that pose and the command. A stale or silent stream, a take, a stop or
a pose the tick will not use (no calibration yet) never make it wait.

The stream watchdog: a pose older than ``stale_s`` (0.2 s) holds the last command, until the
stream has been silent ``stand_after_s`` (2 s); then the joints move to ``stand`` at the safety
layer's blend speed (:class:`~.standby.StandReturn`). When fresh poses come back the controller
is reset from the measured state and the last command and engages onto them again with its
engagement ramp, so the commands never jump (every command passes a rate limit from the one
before it, whoever computed it). No pose for ``lost_after_s`` ends the session (``stream_lost``).

Stopping (:meth:`RealtimeLoop.request_stop`, e.g. from SIGINT/SIGTERM; the end of a take; the
``duration_s``): hold ``stop_hold_s``, return to ``stand`` within the rate limits, then close the
transport. A second request stops at once. A robot that falls (the transport says so, or the
IMU tilt exceeds ``fall_tilt_rad``) or disconnects gets no further command.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from nao_imitation_env.control.controller import Controller
from nao_imitation_env.control.geometry import tilt_rad
from nao_imitation_env.errors import NaoImitationError
from nao_imitation_env.realtime.live_source import LivePose, RealtimeSource
from nao_imitation_env.realtime.metrics import MeasuredHands, SessionStats
from nao_imitation_env.realtime.pose_window import PoseWindow
from nao_imitation_env.realtime.residual import LivePolicy
from nao_imitation_env.realtime.scheduler import FixedRateScheduler
from nao_imitation_env.realtime.spare_gc import SpareTimeCollector
from nao_imitation_env.realtime.standby import StandReturn
from nao_imitation_env.transport.base import Transport
from nao_imitation_env.transport.naoqi import (
    RobotDisconnectedError,
    RobotFaultError,
    RobotFellError,
)

#: Why a session ended (``stop_reason``).
STOP_REASONS = (
    "end_of_take",
    "duration",
    "interrupted",
    "robot_fell",
    "robot_disconnected",
    "robot_fault",
    "stream_lost",
)
#: Stop reasons that are not a clean stop (non-zero exit status).
FAULTS = ("robot_fell", "robot_disconnected", "robot_fault")


class Mode(IntEnum):
    """What drives the command: the stand return (no human) or the controller."""

    STANDBY = 0
    IMITATING = 1


@dataclass(frozen=True)
class LoopConfig:
    """Settings of :class:`RealtimeLoop` (seconds, radians).

    Attributes:
        stale_s: a pose this old holds the robot.
        stand_after_s: a stream silent this long sends the robot back to ``stand``.
        lost_after_s: no pose for this long (from the start, or since the last) ends the session.
        duration_s: end the session after this long (None: no limit).
        stop_hold_s: hold before returning to ``stand`` on a stop.
        fall_tilt_rad: measured torso tilt that counts as a fall (DESIGN.md: 50 deg).
        status_period_s: seconds between status lines.
        dry_run: the transport sends nothing; status lines say so.
        wait_for_pose: a tick waits, bounded, for the stream's next pose (module docstring);
            False: it takes the newest pose at once.
        tick_margin_s: a waiting tick's work ends this long before the next tick is due: room
            for a tick that runs long on a loaded machine.
    """

    stale_s: float = 0.2
    stand_after_s: float = 2.0
    lost_after_s: float = 10.0
    duration_s: float | None = None
    stop_hold_s: float = 0.2
    fall_tilt_rad: float = math.radians(50.0)
    status_period_s: float = 1.0
    dry_run: bool = False
    wait_for_pose: bool = True
    tick_margin_s: float = 0.002


def transport_fault(exc: BaseException) -> str | None:
    """The stop reason of a transport error, or None for any other error."""
    for kind, reason in (
        (RobotFellError, "robot_fell"),
        (RobotDisconnectedError, "robot_disconnected"),
        (RobotFaultError, "robot_fault"),
    ):
        if isinstance(exc, kind):
            return reason
    return None


@dataclass
class TickRecord:
    """What one tick did (for the recorder and the status line). ``time_s`` is when it read the
    robot (since the session's start) and ``lateness_s`` how long after its due time (negative:
    a tick that reads ahead of a pose due early in its window); ``wait_until_s`` is the end of
    the window the tick waited for its pose in (clock seconds; None: it did not wait),
    ``tick_s`` its busy time (without the waits)."""

    index: int
    time_s: float
    lateness_s: float
    mode: Mode
    state: Any
    command: Any
    pose: LivePose | None
    stream_age_s: float
    latency_s: float | None
    support_phase: int
    residual_com_m: np.ndarray | None
    stages_s: dict[str, float]
    tick_s: float
    wait_until_s: float | None = None


class RealtimeLoop:
    """The loop of the module docstring.

    Args:
        transport: the robot (MuJoCo paced to the wall clock, or a NAO over NAOqi).
        controller: the controller (its rate must be the transport's).
        source: where poses come from (:class:`~.live_source.LiveSource` or a take).
        config: watchdog timings, duration, fall threshold.
        recorder: optional :class:`~.recording.SessionRecorder`; gets every tick.
        status: called with a status line about every ``status_period_s``.
        on_tick: called after every tick with this loop (viewer, video).
        policy: optional residual policy (:class:`~.residual.LivePolicy`): reset at every
            (re)engagement; each imitating tick its ``residual(state, info, frame) -> (2,) m``,
            with ``info`` the controller's last step (None right after a (re)engagement), goes
            to ``Controller.step`` as ``residual_com_m``.
        clock: monotonic seconds.
    """

    def __init__(
        self,
        transport: Transport,
        controller: Controller,
        source: RealtimeSource,
        config: LoopConfig | None = None,
        *,
        recorder=None,
        status: Callable[[str], None] | None = None,
        on_tick: Callable[[RealtimeLoop], None] | None = None,
        policy: LivePolicy | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.policy = policy
        self.transport = transport
        self.controller = controller
        self.source = source
        self.config = config or LoopConfig()
        self.recorder = recorder
        self.status = status
        self.on_tick = on_tick
        self.clock = clock
        self.period_s = float(transport.control_period_s)
        if abs(controller.dt_s - self.period_s) > 1e-9:
            raise ValueError(
                f"controller period {controller.dt_s} s != transport period {self.period_s} s"
            )
        nao = controller.nao
        self.stand = StandReturn(self.period_s, nao.stand_joints_rad(), controller.config.safety)
        self.hands = MeasuredHands(nao)
        self.stats = SessionStats(self.period_s)
        self.scheduler = FixedRateScheduler(self.period_s, clock)
        self.pose_window = PoseWindow(self.period_s, self.config.tick_margin_s)
        self.garbage = SpareTimeCollector()
        self.mode = Mode.STANDBY
        self.last: TickRecord | None = None
        self._stop_reason: str | None = None
        self._stop_started = False
        self._abort = False
        self._last_cmd: np.ndarray | None = None
        self._engage_ticks = max(1, round(controller.config.engage_s / self.period_s))
        self._imitated_ticks = 0
        self._hand_targets: tuple[np.ndarray, list, int] | None = None
        self.stream_stale_ticks = 0
        self.fall_time_s: float | None = None
        self._seen_pose = False
        self._last_fresh_s: float | None = None
        self._next_status_s = 0.0
        self._latency_pose: LivePose | None = None
        #: Every distinct warning the transport gave; those not yet on a status line.
        self.warnings: list[str] = []
        self._new_warnings: list[str] = []

    # -- control from outside (signal handlers) ------------------------------------------------
    def request_stop(self, reason: str = "interrupted") -> None:
        """Begin the safe stop (the first request's reason is kept); a second one aborts."""
        if self._stop_reason is None:
            self._stop_reason = reason
        else:
            self._abort = True

    @property
    def stopping(self) -> bool:
        return self._stop_reason is not None

    # -- the session ---------------------------------------------------------------------------
    def run(self) -> dict[str, Any]:
        """Run until a stop; close the transport; return the session record."""
        reason = None
        error: str | None = None
        self.start_s = self.clock()
        try:
            state = self.transport.read_state()
            self._last_cmd = np.array(state.q_rad, dtype=float)
            self.stand.start(self._last_cmd, self.start_s, hold_s=0.0)
            with self.garbage:
                due = self.scheduler.start()
                while True:
                    reason = self._tick(due)
                    if reason is not None:
                        break
                    due = self.scheduler.advance()
        except NaoImitationError as exc:
            reason = transport_fault(exc)
            if reason is None:
                raise
            error = str(exc)
            if reason == "robot_fell" and self.fall_time_s is None:
                self.fall_time_s = self.clock() - self.start_s
        finally:
            self.stopped_at_s = self.clock()
            closed = self._close_transport()
        return self._result(reason, error, closed)

    def _close_transport(self) -> str:
        try:
            said = self.transport.close()
        except NaoImitationError as exc:
            return f"close failed: {exc}"
        return "" if said is None else str(said)

    def _tick(self, due_s: float) -> str | None:
        cfg, clock = self.config, self.clock
        t0 = clock()
        plan = self._pose_plan(due_s, t0)
        self.scheduler.sleep_until(due_s if plan is None else plan.read_at_s)
        t1 = clock()
        state = self.transport.read_state()
        t2 = clock()
        for warning in getattr(self.transport, "warnings", None) or ():
            self._warn(warning)
        if tilt_rad(state.torso_quat_wxyz) > cfg.fall_tilt_rad:
            self.fall_time_s = t2 - self.start_s
            return "robot_fell"
        if self._abort:
            return self._stop_reason
        self._measure_hands(state)
        if self.mode == Mode.IMITATING and not self.stopping:
            self.controller.prepare(state)  # what does not need the pose, before it
        t3 = clock()
        pose = self.source.poll(t3)
        if plan is not None and (pose is None or pose.arrival_s <= t2):
            forecast = self.source.forecast(t3)
            if forecast is not None and forecast[0] <= plan.until_s:
                pose = self.source.wait_for_pose(t2, plan.until_s)
            else:
                plan = None  # nothing more will come in time: this tick did not wait
        t4 = clock()
        now = t4
        age = math.inf if pose is None else now - pose.arrival_s
        fresh = age < cfg.stale_s
        if pose is not None:
            self._seen_pose = True
        if fresh:
            self._last_fresh_s = now
        elif self._seen_pose:
            self.stream_stale_ticks += 1

        command, used, residual = self._command(state, pose, fresh, now)
        t5 = clock()
        self.transport.send(command)
        t6 = clock()
        self.transport.wait_next_tick()
        t7 = clock()
        self._last_cmd = command.q_cmd_rad
        self.stats.command(command.q_cmd_rad)
        # Latency of a pose counts once, on the tick that first used it (reuse is staleness).
        latency = processing = None
        if used is not None and used is not self._latency_pose:
            latency = t5 - used.arrival_s
            processing = t5 - max(t1, used.arrival_s)
            self._latency_pose = used
        info = self.controller.last if self.mode == Mode.IMITATING else None
        self._keep_hand_targets(info)
        stages = {
            "read_wait": t1 - t0,
            "state": t2 - t1,
            "prepare": t3 - t2,
            "pose_wait": t4 - t3,
            "control": t5 - t4,
            "send": t6 - t5,
            "transport_tick": t7 - t6,
        }
        pose_wait = 0.0 if plan is None else t4 - t3
        record = TickRecord(
            index=self.scheduler.ticks - 1,
            time_s=t1 - self.start_s,
            lateness_s=t1 - due_s,
            mode=self.mode,
            state=state,
            command=command,
            pose=used,
            stream_age_s=age,
            latency_s=latency,
            support_phase=-1 if info is None else int(info.support_phase),
            residual_com_m=residual,
            stages_s=stages,
            tick_s=t7 - t1 - pose_wait,
            wait_until_s=None if plan is None else plan.until_s,
        )
        self.last = record
        if self.recorder is not None:
            self.recorder.add_tick(record)
        if self.on_tick is not None:
            self.on_tick(self)
        self._report(record)
        reason = self._check_stop(now)
        t8 = clock()
        if self.mode == Mode.IMITATING:
            self.pose_window.note(t3 - t1, t5 - t4, t8 - t4)
        else:
            self.pose_window.note(t3 - t1, None, None)
        self.garbage.collect()  # in the period's spare time, as the recorder's work
        if self.recorder is not None and self.recorder.error is None:
            self.recorder.work(self.pose_window.spare_until_s(due_s + self.period_s))
            if self.recorder.error is not None:
                self._warn(f"recording stopped: {self.recorder.error}")
        end = clock()
        record.tick_s = end - t1 - pose_wait
        self.stats.tick(record.tick_s, stages, latency, processing, end - due_s)
        return reason

    def _warn(self, warning: str) -> None:
        """For the next status line, and once for the record's ``warnings``."""
        self._new_warnings.append(warning)
        if warning not in self.warnings:
            self.warnings.append(warning)

    def _pose_plan(self, due_s: float, now_s: float) -> tuple[float, float] | None:
        """(read at, wait until) when this tick waits for a pose of the stream
        (:meth:`.PoseWindow.plan`), else None: only a pose the tick will imitate is waited for."""
        if not self.config.wait_for_pose or self.stopping:
            return None
        if self.mode != Mode.IMITATING and self.source.calibration() is None:
            return None
        return self.pose_window.plan(due_s, now_s, self.source.forecast(now_s))

    def _command(self, state, pose: LivePose | None, fresh: bool, now: float):
        """The tick's command, the pose it imitates and the policy's residual (None, None in
        standby): the mode switches of the module docstring, then the controller or the stand
        return."""
        cfg = self.config
        if self.stopping and not self._stop_started:  # the safe stop: hold, then stand
            self._stop_started = True
            self.stand.start(self._last_cmd, now, cfg.stop_hold_s)
            self.mode = Mode.STANDBY
        elif fresh and not self.stopping and self.mode == Mode.STANDBY:
            calibration = self.source.calibration()
            if calibration is not None:  # (re)engage from what the robot holds now
                self.controller.reset(state, self._last_cmd, calibration)
                self.mode = Mode.IMITATING
                self._imitated_ticks = 0
                if self.policy is not None:
                    self.policy.reset()
        elif self.mode == Mode.IMITATING and not fresh:  # stale: hold, stand at stand_after_s
            self.stand.start(self._last_cmd, now, cfg.stand_after_s - cfg.stale_s)
            self.mode = Mode.STANDBY
        if self.mode == Mode.STANDBY:
            return self.stand.step(now), None, None
        residual = None
        if self.policy is not None:
            residual = self.policy.residual(state, self.controller.last, pose.frame)
        self._imitated_ticks += 1
        command = self.controller.step(
            pose.frame,
            state,
            residual_com_m=residual,
            lift_ahead=self.source.lift_ahead(now),
            swing_ahead=self.source.swing_ahead(now),
        )
        return command, pose, residual

    def _check_stop(self, now: float) -> str | None:
        cfg = self.config
        if self.stopping:
            if self.mode == Mode.STANDBY and self.stand.at_stand:
                return self._stop_reason
            return None
        since = self._last_fresh_s if self._last_fresh_s is not None else self.start_s
        if self.source.finished(now):
            self.request_stop("end_of_take")
        elif cfg.duration_s is not None and now - self.start_s >= cfg.duration_s:
            self.request_stop("duration")
        elif now - since >= cfg.lost_after_s:
            self.request_stop("stream_lost")
        return None

    def _keep_hand_targets(self, info) -> None:
        """The targets this command aimed at, scored against the next tick's measured hands."""
        engaged = self._imitated_ticks > self._engage_ticks
        if info is None or info.targets is None or info.tipping or not engaged:
            self._hand_targets = None
            return
        soles = list(self.controller.contact.soles_world)
        self._hand_targets = (info.hands_target_world_m.copy(), soles, info.support_phase)

    def _measure_hands(self, state) -> None:
        if self._hand_targets is None:
            return
        targets, soles, phase = self._hand_targets
        self.stats.hand_error(self.hands.hands_world_m(state.q_rad, soles, phase), targets)

    # -- output --------------------------------------------------------------------------------
    def _report(self, record: TickRecord) -> None:
        if self.status is None or record.time_s < self._next_status_s:
            return
        self._next_status_s = record.time_s + self.config.status_period_s
        self.status(self.status_line(record))

    def status_line(self, r: TickRecord) -> str:
        age = "none" if math.isinf(r.stream_age_s) else f"{1e3 * r.stream_age_s:.0f} ms"
        phase = {-1: "-", 0: "double", 1: "left", 2: "right"}[r.support_phase]
        latency = "-" if r.latency_s is None else f"{1e3 * r.latency_s:.1f} ms"
        mode = "imitating" if r.mode == Mode.IMITATING else "standby"
        if self.stopping:
            mode = f"stopping ({self._stop_reason})"
        line = (
            f"{r.time_s:7.1f} s  tick {r.index}  stream age {age}  support {phase}  "
            f"tick {1e3 * r.tick_s:.1f} ms  latency {latency}  {mode}  "
            f"misses {self.scheduler.deadline_misses}"
        )
        if self.config.dry_run:
            line += "  DRY RUN: no command sent"
        problem = self.source.calibration_problem
        if problem and r.mode == Mode.STANDBY:
            line += f"  calibration: {problem}; stand still in the N-pose"
        if self._new_warnings:
            line += "  warning: " + "; ".join(dict.fromkeys(self._new_warnings))
            self._new_warnings = []
        return line

    def _result(self, reason: str | None, error: str | None, closed: str) -> dict[str, Any]:
        s = self.stats.result()
        return {
            "ticks": self.scheduler.ticks,
            "deadline_misses": self.scheduler.deadline_misses,
            "tick_ms_median": s["tick_ms_median"],
            "tick_ms_p99": s["tick_ms_p99"],
            "latency_ms_median": s["latency_ms_median"],
            "latency_ms_p99": s["latency_ms_p99"],
            "stream_stale_ticks": self.stream_stale_ticks,
            "datagrams_rejected": self.source.datagrams_rejected,
            "fell": reason == "robot_fell",
            "fall_time_s": self.fall_time_s,
            "stop_reason": reason,
            "hand_error_mm": s["hand_error_mm"],
            "limit_violations": s["limit_violations"],
            "tick_ms_max": s["tick_ms_max"],
            "latency_ms_max": s["latency_ms_max"],
            "processing_ms_median": s["processing_ms_median"],
            "processing_ms_p99": s["processing_ms_p99"],
            "tick_end_ms_p99": s["tick_end_ms_p99"],
            "tick_end_ms_max": s["tick_end_ms_max"],
            "stage_ms_median": s["stages"],
            "skipped_periods": self.scheduler.skipped_periods,
            "commands": s["commands"],
            "control_rate_hz": 1.0 / self.period_s,
            "duration_s": self.stopped_at_s - self.start_s,
            "stopped_at_monotonic_s": self.stopped_at_s,
            "dry_run": self.config.dry_run,
            "policy": "none" if self.policy is None else self.policy.name,
            "error": error,
            "warnings": self.warnings,
            "transport_close": closed,
        }
