"""Human poses for a real-time loop: the live MVN stream, or a take played against the wall clock.

Both give, at every tick and without blocking, the newest pose (:class:`LivePose`: the frame and
the clock time its last datagram arrived, so the loop knows its age and its latency), and a
:class:`~nao_imitation_env.retarget.HumanCalibration` once the person has stood in the N-pose
for ``calibration_s`` at the start. A stream also forecasts its next pose (the last arrival plus the
median interval ``P`` of the last ``ARRIVALS_KEPT`` arrivals, and ``P``) and lets the loop wait,
bounded, for a pose that arrives after a given time:

* :class:`LiveSource` wraps :class:`~nao_imitation_env.human.listener.MvnListener`. A pose is
  taken once it is complete (its own joint angles and CoM arrived) or superseded by a newer
  pose (streams without types 20/24). The calibration is the mean of the poses that arrived in
  the first ``calibration_s`` of the stream.
* :class:`TakeReplay` plays a take at ``speed``: a person holding the take's first frame for
  ``hold_s`` (one new frame a tick, as a stream of someone standing still), then the take.
  The calibration is the first frame's, as :class:`~nao_imitation_env.control.Controller`
  takes it in a closed-loop episode. Its poses are made when polled: none is ever waited for.

Times are ``time.monotonic`` seconds.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

from nao_imitation_env.balance.phase import SupportPhase
from nao_imitation_env.control.weight_shift import LiftPreview, SwingAhead
from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.listener import ListenerStats, MvnListener, StreamSample
from nao_imitation_env.human.source import MAX_SPEED, MIN_SPEED
from nao_imitation_env.human.take import Take
from nao_imitation_env.retarget.calibration import CalibrationError, HumanCalibration

#: Seconds of N-pose at the start of a stream that the calibration averages.
CALIBRATION_S = 1.0
#: Arrival times kept to measure the stream's period.
ARRIVALS_KEPT = 33


@dataclass(frozen=True)
class LivePose:
    """A pose and when it became available.

    Attributes:
        frame: the human frame.
        arrival_s: monotonic time at which the datagram completing it arrived, s.
    """

    frame: HumanFrame
    arrival_s: float


class RealtimeSource(Protocol):
    """What the real-time loop reads every tick."""

    def poll(self, now_s: float) -> LivePose | None:
        """The newest pose at clock time ``now_s`` (never blocks); None before any."""
        ...

    def forecast(self, now_s: float) -> tuple[float, float] | None:
        """(clock time at which the next pose is expected, the stream's period), s; the time may
        be just past, for a pose running late. None when no pose is expected."""
        ...

    def wait_for_pose(self, after_s: float, until_s: float) -> LivePose | None:
        """The newest pose as soon as it arrived after clock time ``after_s``, or whatever is
        newest at ``until_s`` (blocks until then at most)."""
        ...

    def calibration(self) -> HumanCalibration | None:
        """The subject's calibration once the N-pose window has passed, else None."""
        ...

    def finished(self, now_s: float) -> bool:
        """True once the source has nothing more to play (a take's end; never for a stream)."""
        ...

    def lift_ahead(self, now_s: float) -> SupportPhase | None:
        """The single support the human enters soon, where the source knows its future (a
        recording, :class:`~nao_imitation_env.control.weight_shift.LiftPreview`); None live."""
        ...

    def swing_ahead(self, now_s: float) -> SwingAhead | None:
        """The human's swing foot a little ahead, where the source knows its future (a
        recording, :meth:`~nao_imitation_env.control.weight_shift.LiftPreview.swing_ahead`);
        None live."""
        ...

    #: Why the last N-pose window did not calibrate (None: no problem).
    calibration_problem: str | None

    @property
    def datagrams_rejected(self) -> int: ...

    def close(self) -> None: ...


class LiveSource:
    """The live MVN stream as a :class:`RealtimeSource` (see the module docstring).

    Args:
        bind, port: where to listen (loopback unless told otherwise; port 0 picks a free one).
        senders: accept datagrams only from these hosts (None: any sender).
        calibration_s: N-pose window at the start of the stream, s.
        on_pose: called from the receiving thread with every pose taken (a recorder); quick.
        listener_options: passed to :class:`MvnListener` (``character_id``, ``position_unit``).
    """

    def __init__(
        self,
        bind: str = "127.0.0.1",
        port: int = 9763,
        *,
        senders: Iterable[str] | None = None,
        calibration_s: float = CALIBRATION_S,
        on_pose: Callable[[LivePose], None] | None = None,
        **listener_options,
    ) -> None:
        self.calibration_s = float(calibration_s)
        self._on_pose = on_pose
        self._lock = threading.Lock()
        self._newest: LivePose | None = None
        self._arrivals: deque[float] = deque(maxlen=ARRIVALS_KEPT)
        self._pending: StreamSample | None = None
        self._window: list[HumanFrame] = []
        self._window_start_s: float | None = None
        self._window_done = False
        self._calibration: HumanCalibration | None = None
        #: Why the last N-pose window did not calibrate (None: no problem).
        self.calibration_problem: str | None = None
        sender = None if senders is None else list(senders)
        self.listener = MvnListener(
            bind,
            port,
            sender=sender,
            on_sample=self._on_sample,
            clock=time.monotonic,
            **listener_options,
        )

    @property
    def address(self) -> tuple[str, int]:
        return self.listener.address

    # -- the receiving thread ------------------------------------------------------------------
    def _on_sample(self, sample: StreamSample) -> None:
        pending = self._pending
        superseded = pending is not None and (
            sample.frame.sample != pending.frame.sample or sample.stream != pending.stream
        )
        self._pending = sample
        if superseded:
            self._take(pending)
        if sample.complete:
            self._pending = None
            self._take(sample)

    def _take(self, sample: StreamSample) -> None:
        pose = LivePose(sample.frame, sample.available_s)
        with self._lock:
            if self._newest is not None and self._newest.frame is sample.frame:
                return
            self._newest = pose
            self._arrivals.append(pose.arrival_s)
            if not self._window_done:
                if self._window_start_s is None:
                    self._window_start_s = pose.arrival_s
                if pose.arrival_s - self._window_start_s <= self.calibration_s:
                    self._window.append(sample.frame)
                else:
                    self._window_done = True
        if self._on_pose is not None:
            self._on_pose(pose)

    # -- the loop's side -----------------------------------------------------------------------
    def poll(self, now_s: float) -> LivePose | None:
        with self._lock:
            return self._newest

    def period_s(self) -> float | None:
        """Median interval between the last ``ARRIVALS_KEPT`` poses, s; None before three."""
        with self._lock:
            arrivals = list(self._arrivals)
        if len(arrivals) < 3:
            return None
        steps = sorted(b - a for a, b in zip(arrivals[:-1], arrivals[1:], strict=True))
        return 0.5 * (steps[(len(steps) - 1) // 2] + steps[len(steps) // 2])

    def forecast(self, now_s: float) -> tuple[float, float] | None:
        """(``last + k P``, ``P``) with ``P`` the :meth:`period_s` and ``k >= 1`` the nearest
        step to ``now_s`` (a pose up to half a period late is still expected); None before three
        poses or once ``now_s`` is two periods past the last one."""
        period = self.period_s()
        with self._lock:
            last = self._arrivals[-1] if self._arrivals else None
        if period is None or last is None or period <= 0.0:
            return None
        since = now_s - last
        if since > 2.0 * period:
            return None
        return last + max(1, math.ceil(since / period - 0.5)) * period, period

    def wait_for_pose(self, after_s: float, until_s: float) -> LivePose | None:
        """As :meth:`RealtimeSource.wait_for_pose`; the waiting thread takes in the datagrams
        itself (:meth:`MvnListener.receive_until`): the pose needs no hand-over between
        threads."""

        def arrived() -> bool:
            newest = self.poll(0.0)
            return newest is not None and newest.arrival_s > after_s

        self.listener.receive_until(arrived, until_s)
        return self.poll(0.0)

    def calibration(self) -> HumanCalibration | None:
        """Computed once, on the first call after the N-pose window has passed. If those frames
        do not show a standing person, :attr:`calibration_problem` says why and the next
        ``calibration_s`` of the stream are tried instead."""
        if self._calibration is None:
            with self._lock:
                done, frames = self._window_done, list(self._window)
            if not done:
                return None
            try:
                self._calibration = HumanCalibration.from_frames(frames)
            except CalibrationError as exc:
                self.calibration_problem = str(exc)
                with self._lock:
                    self._window, self._window_start_s, self._window_done = [], None, False
                return None
            self.calibration_problem = None
        return self._calibration

    def finished(self, now_s: float) -> bool:
        return False

    def lift_ahead(self, now_s: float) -> None:
        return None  # a live stream has no future

    def swing_ahead(self, now_s: float) -> None:
        return None

    def stats(self) -> ListenerStats:
        return self.listener.stats()

    @property
    def datagrams_rejected(self) -> int:
        return self.listener.stats().rejected

    def close(self) -> None:
        self.listener.close()


class TakeReplay:
    """A take played against the wall clock as a :class:`RealtimeSource` (module docstring).

    Args:
        take: the recording.
        speed: playback speed, 0.5 to 3.
        hold_s: seconds of the first frame held still before the take plays.
        period_s: how often a held frame is new (the control period).
        on_pose: called with every pose given out (a recorder).
        lifts: the take's upcoming lifts, for the controller's early weight shift (None: the
            robot shifts its weight when the human lifts, as live).
    """

    calibration_problem = None

    def __init__(
        self,
        take: Take,
        speed: float = 1.0,
        hold_s: float = 2.0,
        period_s: float = 0.02,
        on_pose: Callable[[LivePose], None] | None = None,
        lifts: LiftPreview | None = None,
    ):
        if not MIN_SPEED <= speed <= MAX_SPEED:
            raise ValueError(f"playback speed must be in [{MIN_SPEED}, {MAX_SPEED}], got {speed}")
        self.take = take
        self.speed = float(speed)
        self.hold_s = float(hold_s)
        self.period_s = float(period_s)
        self._first = take.frame(0)
        self._start_s: float | None = None
        self._calibration = HumanCalibration.from_frames([self._first])
        self._on_pose = on_pose
        self._lifts = lifts

    def poll(self, now_s: float) -> LivePose:
        if self._start_s is None:
            self._start_s = now_s
        elapsed = now_s - self._start_s - self.hold_s
        if elapsed < 0.0:
            ticks_left = round(-elapsed / self.period_s)
            frame = dataclasses.replace(
                self._first,
                time_s=self._first.time_s + elapsed * self.speed,
                sample=self._first.sample - ticks_left - 1,
            )
        else:
            take_time = min(self.take.start_s + elapsed * self.speed, self.take.times[-1])
            frame = self.take.frame_at(take_time)
        pose = LivePose(frame, now_s)
        if self._on_pose is not None:
            self._on_pose(pose)
        return pose

    def forecast(self, now_s: float) -> None:
        return None

    def wait_for_pose(self, after_s: float, until_s: float) -> LivePose:
        """Never waits (poses are made when polled): the pose at ``until_s``."""
        return self.poll(until_s)

    def calibration(self) -> HumanCalibration:
        return self._calibration

    def finished(self, now_s: float) -> bool:
        if self._start_s is None:
            return False
        return (now_s - self._start_s - self.hold_s) * self.speed >= self.take.duration_s - 1e-9

    def lift_ahead(self, now_s: float) -> SupportPhase | None:
        take_time_s = self._ahead_take_time_s(now_s)
        return None if take_time_s is None else self._lifts.upcoming(take_time_s, self.speed)

    def swing_ahead(self, now_s: float) -> SwingAhead | None:
        take_time_s = self._ahead_take_time_s(now_s)
        return None if take_time_s is None else self._lifts.swing_ahead(take_time_s, self.speed)

    def _ahead_take_time_s(self, now_s: float) -> float | None:
        """The take time played at ``now_s``, while the lifts can be looked ahead (None
        without lifts, before the start and after the end)."""
        if self._lifts is None or self._start_s is None or self.finished(now_s):
            return None
        return self.take.start_s + (now_s - self._start_s - self.hold_s) * self.speed

    @property
    def datagrams_rejected(self) -> int:
        return 0

    def close(self) -> None:
        pass
