"""When a real-time tick reads the robot, which pose of the stream it waits for, and until when.

A tick due at ``t_k`` (period ``T``) needs, once it has its pose, ``h`` to hand the command over
and ``c`` (``>= h``) to finish its work, which ends a margin ``m`` before ``t_k + T``; before the
pose it reads the robot state, which takes ``r``. The stream expects its poses at ``a + j P``
(``j >= 0``). So the tick may use a pose that arrives by ``u_k = t_k + T - c - m``, and the poses
that arrive after ``u_{k-1} = t_k - c - m`` were too late for the tick before: each tick has a
window ``(u_{k-1}, u_k]`` of a whole period ``T``, and with ``P <= T`` (a 60 Hz stream at 50 Hz
ticks, say) every window holds a pose at every phase of the stream, whatever ``c`` and ``m``.

The tick's *target* is the first pose expected in its window at or after ``t_k - h`` (so that the
command is handed over at about its due time, not before) and at or after ``now + r`` (the read
fits before it); if that falls past ``u_k``, the first one expected in the window at all. The
tick reads at ``target - r``, which may be before ``t_k``, so the state the controller uses is
about ``r`` older than the pose and only the controller lies between the pose and the command.
A window that holds no expected pose (``P > T``, a loaded machine), a silent stream, a tick that
started more than ``CATCH_UP_S`` late: no wait, the tick starts at ``t_k`` and takes the newest
pose (at once, if that one arrived in the window).

``h`` and ``c`` are the ``QUANTILE`` of the last ``HISTORY`` ticks that ran the controller (a
quarter and half a period before any), ``r`` the ``READ_QUANTILE`` of the last ``HISTORY`` ticks
with ``READ_SLACK_S`` more (a read that overruns its budget makes the pose wait for it), so the
window moves on its own when the machine is loaded or a tick does more (a viewer, a video).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

#: Ticks of history behind the time budgets.
HISTORY = 50
#: Quantile of the history a budget covers.
QUANTILE = 0.9
#: Quantile the read's budget covers: a read that overruns makes the pose wait for it.
READ_QUANTILE = 0.98
#: Kept on top of the read's quantile, s, so that the read most often ends before the pose.
READ_SLACK_S = 0.0005
#: A tick that starts this much after its due time does not wait, s: it catches up (after a
#: tick that ran long, the next ones do not wait into their own periods one after the other).
CATCH_UP_S = 0.002


@dataclass(frozen=True)
class Budgets:
    """The times a tick plans with, s: ``read`` (the read and what precedes the pose), ``handover``
    (pose to command handed over) and ``after`` (pose to the end of the tick's work)."""

    read: float
    handover: float
    after: float


@dataclass(frozen=True)
class PosePlan:
    """A waiting tick's plan, clock seconds: read the robot at ``read_at_s``, then wait for a pose
    that arrives after the read until ``until_s`` at most."""

    read_at_s: float
    until_s: float


class PoseWindow:
    """The plan of the module docstring.

    Args:
        period_s: the control period ``T``.
        margin_s: the margin ``m`` kept at the end of each period.
    """

    def __init__(self, period_s: float, margin_s: float) -> None:
        if not 0.0 <= margin_s < period_s:
            raise ValueError(f"margin_s must be in [0, {period_s}), got {margin_s}")
        self.period_s = float(period_s)
        self.margin_s = float(margin_s)
        self._read: deque[float] = deque(maxlen=HISTORY)
        self._handover: deque[float] = deque(maxlen=HISTORY)
        self._after: deque[float] = deque(maxlen=HISTORY)
        self.budgets = Budgets(READ_SLACK_S, 0.25 * self.period_s, 0.5 * self.period_s)

    def plan(
        self, due_s: float, now_s: float, forecast: tuple[float, float] | None
    ) -> PosePlan | None:
        """The plan of the tick due at ``due_s``, planned at ``now_s`` (the previous tick's work
        done), with the stream's ``forecast`` (next pose expected at, its period); None: do not
        wait (start at ``due_s``, take the newest pose)."""
        if forecast is None or now_s - due_s > CATCH_UP_S:
            return None
        next_s, stream_period_s = forecast
        b = self.budgets
        opens_s = due_s - b.after - self.margin_s  # the previous tick's window ended here
        until_s = opens_s + self.period_s
        if until_s <= now_s:
            return None

        def first_expected(at_or_after_s: float) -> float:
            steps = max(0, math.ceil((at_or_after_s - next_s) / stream_period_s - 1e-9))
            return next_s + steps * stream_period_s

        target_s = first_expected(max(opens_s, due_s - b.handover, now_s + b.read))
        if target_s > until_s:
            target_s = first_expected(max(opens_s, now_s))
        if target_s > until_s:
            if next_s - stream_period_s > opens_s:  # the newest arrived in the window: take it
                return PosePlan(now_s, until_s)
            return None
        return PosePlan(max(now_s, target_s - b.read), until_s)

    def spare_until_s(self, next_due_s: float) -> float:
        """Until when the spare work after a tick may run: the earliest read the tick due at
        ``next_due_s`` plans when the stream's pose is due early in its window."""
        b = self.budgets
        return next_due_s - min(b.handover, b.after + self.margin_s) - b.read

    def note(self, read_s: float, handover_s: float | None, after_s: float | None) -> None:
        """One tick's busy times: the read and what follows it before the pose; from the pose to
        the hand-over and to the end of the tick's work (None: not representative, e.g. no
        controller ran)."""
        self._read.append(read_s)
        if handover_s is not None and after_s is not None:
            self._handover.append(handover_s)
            self._after.append(after_s)
        b = self.budgets
        self.budgets = Budgets(
            _quantile(self._read, READ_QUANTILE) + READ_SLACK_S,
            _quantile(self._handover) if self._handover else b.handover,
            _quantile(self._after) if self._after else b.after,
        )


def _quantile(values: deque[float], quantile: float = QUANTILE) -> float:
    """The ``quantile`` of ``values`` (the nearest lower rank; a few tens of values)."""
    ranked = sorted(values)
    return ranked[int(quantile * (len(ranked) - 1))]
