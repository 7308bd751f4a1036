"""Where human frames come from: the :class:`HumanSource` protocol and a take played back.

The controller asks a source for the newest frame at each control tick. A recorded take and the
live MVN UDP stream implement the same protocol, so nothing downstream knows which one it has.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Protocol, runtime_checkable

from nao_imitation_env.human.frame import HumanFrame
from nao_imitation_env.human.take import Take

#: Playback speeds the project supports (times real time).
MIN_SPEED = 0.5
MAX_SPEED = 3.0


@runtime_checkable
class HumanSource(Protocol):
    """Anything that yields the newest human pose at a given time."""

    def latest(self, now_s: float) -> HumanFrame | None:
        """The newest frame available at clock time ``now_s`` (seconds), or None if none yet."""
        ...


class TakeSource:
    """Plays a :class:`Take` back at ``speed`` times real time.

    The frame shown at clock time ``now_s`` is ``take.frame_at(take.start_s + (now_s - start_s)
    * speed)``: interpolated between recorded frames, clamped to the last frame once the take has
    ended (or wrapped around with ``loop=True``). Before ``start_s`` there is no frame (None).

    Args:
        take: the recording.
        speed: playback speed factor, MIN_SPEED..MAX_SPEED (0.5 to 3).
        start_s: clock time at which playback starts, seconds.
        loop: start again from the first frame after the last one.
    """

    def __init__(self, take: Take, speed: float = 1.0, start_s: float = 0.0, loop: bool = False):
        if not (math.isfinite(speed) and MIN_SPEED <= speed <= MAX_SPEED):
            raise ValueError(f"playback speed must be in [{MIN_SPEED}, {MAX_SPEED}], got {speed}")
        self.take = take
        self.speed = float(speed)
        self.start_s = float(start_s)
        self.loop = bool(loop)

    @property
    def duration_s(self) -> float:
        """Clock time the take lasts at this speed, seconds."""
        return self.take.duration_s / self.speed

    def take_time(self, now_s: float) -> float:
        """Take time (on ``take.times``) shown at clock time ``now_s``."""
        elapsed = (now_s - self.start_s) * self.speed
        if self.loop and self.take.duration_s > 0.0:
            elapsed %= self.take.duration_s
        return self.take.start_s + elapsed

    def finished(self, now_s: float) -> bool:
        """True once the last frame has been shown (never with ``loop``)."""
        # Compare in take time with a nanosecond of slack: (start + d) - start may round below d.
        elapsed = (now_s - self.start_s) * self.speed
        return not self.loop and elapsed >= self.take.duration_s - 1e-9

    def latest(self, now_s: float) -> HumanFrame | None:
        if now_s < self.start_s:
            return None
        return self.take.frame_at(self.take_time(now_s))


def holding_start_pose(take: Take, n: int, period_s: float) -> list[HumanFrame]:
    """``n`` frames of a person holding the take's start pose before it plays.

    The take's first frame, restamped ``period_s`` apart (take time) and ending one period
    before it, with sample counters counting up to it: each is a new frame to a controller, as a
    live stream of someone standing still would be. Fed before a take, they let the
    controller's engagement ramp reach the start pose, so that the take's first tick already
    imitates it.
    """
    first = take.frame_at(take.start_s)
    return [
        replace(first, time_s=first.time_s - back * period_s, sample=first.sample - back)
        for back in range(n, 0, -1)
    ]


def holding_end_pose(take: Take, k: int, period_s: float) -> HumanFrame:
    """The ``k``-th frame (``k >= 1``) of a person holding the take's last pose after it ends.

    The last frame restamped ``k * period_s`` later (take time), its sample counter ``k`` past
    the last one: a new frame to a controller each tick, as a live stream of someone standing
    still in the final pose would be (the mirror of :func:`holding_start_pose`).
    """
    if k < 1:
        raise ValueError(f"holding_end_pose: k must be >= 1, got {k}")
    last = take.frame_at(take.start_s + take.duration_s)
    return replace(last, time_s=last.time_s + k * period_s, sample=last.sample + k)
