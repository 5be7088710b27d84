"""A warning throttle on the sample clock: the same warning at most once per period."""
from __future__ import annotations

import math


class WarningThrottle:
    """Let a warning through at most once per ``period`` [s] of sample time."""

    def __init__(self, period: float):
        self.period = float(period)
        self.reset()

    def reset(self) -> None:
        """Let the next warning through whatever its time."""
        self._last = -math.inf

    def due(self, t: float) -> bool:
        """Tell whether a warning at ``t`` [s] goes out now (and if so count it as sent)."""
        if t - self._last >= self.period:
            self._last = t
            return True
        return False
