"""When a real-time tick waits for the stream's next pose, and until when.

A tick due at ``t_k`` (period ``T``) needs, once it has its pose, the time ``c`` to compute and
hand over the command and finish its work, and it ends a margin ``m`` before ``t_k + T``; before
the pose it reads the robot state, which takes ``r``. It started at ``t``; the stream expects
its poses at ``a + j P`` (``j >= 0``). The tick waits for the *target* pose, the first expected
at or after ``t + r`` (or, if that one comes too late, the one before, which then arrives during
the read), until ``u = t_k + T - c - m`` at most, and only if the target is expected by ``u``;
otherwise it takes the newest pose at once. It reads the state at ``target - r``, so the read
lies before the pose rather than between the pose and the command, and the state the controller
uses is about ``r`` older than the pose (not a whole window). A pose that arrives after
``target - P / 2`` is the target (one a little early still is).

``c`` and ``r`` are the ``QUANTILE`` of the last ``HISTORY`` ticks (``c`` half a period before
any; ``r`` with ``m / 4`` more), so the window shrinks on its own when the machine is loaded or a
tick does more (a viewer, a video).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

#: Ticks of history behind the time budgets.
HISTORY = 50
#: Quantile of the history a budget covers.
QUANTILE = 0.95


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

    def budgets_s(self) -> tuple[float, float]:
        """(``r``, ``c``): the time kept for the read before the pose and for the work after."""
        after = float(np.quantile(self._after, QUANTILE)) if self._after else 0.5 * self.period_s
        before = float(np.quantile(self._before, QUANTILE)) if self._before else 0.0
        return before + 0.25 * self.margin_s, after

    def plan(
        self, due_s: float, now_s: float, forecast: tuple[float, float] | None
    ) -> tuple[float, float, float] | None:
        """(read at, target after, wait until) in clock seconds for the tick due at ``due_s``,
        started at ``now_s``, with the stream's ``forecast`` (next pose expected at, its
        period); None: do not wait."""
        if forecast is None:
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
        return max(now_s, target_s - read_s), target_s - 0.5 * stream_period_s, until_s

    def note(self, before_pose_s: float, after_pose_s: float) -> None:
        """One tick's busy times: the read and what follows it before the pose, and from the
        pose to the end of the tick's work."""
        self._before.append(before_pose_s)
        self._after.append(after_pose_s)
