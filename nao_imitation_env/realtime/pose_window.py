"""When a real-time tick waits for the stream's next pose, and until when.

A tick due at ``t_k`` (period ``T``) needs, once it has its pose, the time ``c`` to compute and
hand over the command and finish its work, and it ends a margin ``m`` before ``t_k + T``; before
the pose it reads the robot state, which takes ``r``. It started at ``t``; the stream expects
its poses at ``a + j P`` (``j >= 0``). The tick takes the first pose that arrives after its
read, waiting for it until ``u = t_k + T - c - m`` at most, and only when one is expected by
``u`` and the tick started at most ``CATCH_UP_S`` late; otherwise it takes the newest pose at
once. The read is timed for the *target*, the first pose expected at or after ``t + r``: it
starts at ``target - r``, so the state the controller uses is about ``r`` older than the pose
(not a whole window). If the target is expected after
``u``, the read starts at once and the tick takes the pose expected before it (it arrives during
the read: nothing later would fit).

``c`` and ``r`` are the ``QUANTILE`` of the last ``HISTORY`` ticks (``c`` of those that ran the
controller, half a period before any; ``r`` with ``READ_SLACK_S`` more), so the window shrinks on
its own when the machine is loaded or a tick does more (a viewer, a video).
"""

from __future__ import annotations

import math
from collections import deque

#: Ticks of history behind the time budgets.
HISTORY = 50
#: Quantile of the history a budget covers.
QUANTILE = 0.9
#: Kept on top of the read's quantile, s, so that the read most often ends before the pose.
READ_SLACK_S = 0.0005
#: A tick that starts this much after its due time does not wait, s: it catches up (after a
#: tick that ran long, the next ones do not wait into their own periods one after the other).
CATCH_UP_S = 0.002


class PoseWindow:
    """The waiting plan of the module docstring.

    Args:
        period_s: the control period ``T``.
        margin_s: the margin ``m`` kept at the end of each period.
    """

    def __init__(self, period_s: float, margin_s: float) -> None:
        if not 0.0 <= margin_s < period_s:
            raise ValueError(f"margin_s must be in [0, {period_s}), got {margin_s}")
        self.period_s = float(period_s)
        self.margin_s = float(margin_s)
        self._after: deque[float] = deque(maxlen=HISTORY)
        self._before: deque[float] = deque(maxlen=HISTORY)
        self._budgets_s = (READ_SLACK_S, 0.5 * self.period_s)

    def budgets_s(self) -> tuple[float, float]:
        """(``r``, ``c``): the time kept for the read before the pose and for the work after."""
        return self._budgets_s

    def plan(
        self, due_s: float, now_s: float, forecast: tuple[float, float] | None
    ) -> tuple[float, float] | None:
        """(read at, wait until) in clock seconds for the tick due at ``due_s``, started at
        ``now_s``, with the stream's ``forecast`` (next pose expected at, its period); None: do
        not wait."""
        if forecast is None or now_s - due_s > CATCH_UP_S:
            return None
        next_s, stream_period_s = forecast
        read_s, after_s = self.budgets_s()
        until_s = due_s + self.period_s - after_s - self.margin_s
        steps = max(0, math.ceil((now_s + read_s - next_s) / stream_period_s))
        target_s = next_s + steps * stream_period_s
        if target_s > until_s and steps > 0:
            target_s -= stream_period_s
        if target_s > until_s or until_s <= now_s:
            return None
        return max(now_s, target_s - read_s), until_s

    def note(self, before_pose_s: float, after_pose_s: float | None) -> None:
        """One tick's busy times: the read and what follows it before the pose, and from the
        pose to the end of the tick's work (None: not representative, e.g. no controller ran)."""
        self._before.append(before_pose_s)
        if after_pose_s is not None:
            self._after.append(after_pose_s)
        after = _quantile(self._after) if self._after else self._budgets_s[1]
        self._budgets_s = (_quantile(self._before) + READ_SLACK_S, after)


def _quantile(values: deque[float]) -> float:
    """The ``QUANTILE`` of ``values`` (the nearest lower rank; a few tens of values)."""
    ranked = sorted(values)
    return ranked[int(QUANTILE * (len(ranked) - 1))]
