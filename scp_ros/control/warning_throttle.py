"""
Warning throttles on the sample clock: the same warning at most once per period.

:class:`ClampWarningThrottle` also keeps a persisting clamp's warning quiet until what it is
about changes (the command, or the kappa estimate by a relative step).
"""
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

    def quiet(self, t: float) -> bool:
        """Tell whether a warning at ``t`` [s] would be held back (nothing is counted)."""
        return t - self._last < self.period

    def due(self, t: float) -> bool:
        """Tell whether a warning at ``t`` [s] goes out now (and if so count it as sent)."""
        if t - self._last >= self.period:
            self._last = t
            return True
        return False


class ClampWarningThrottle:
    """
    Let a clamp's warning through once per subject, at most once per ``period`` [s].

    While one clamp lasts, it goes out again only on a new stiffness command or a kappa estimate
    moved by ``kappa_step`` (relative to the one the last warning had).
    """

    def __init__(self, period: float, kappa_step: float):
        self._throttle = WarningThrottle(period)
        self.kappa_step = float(kappa_step)
        self.reset()

    def reset(self) -> None:
        """Let the next warning through whatever its time and subject."""
        self._throttle.reset()
        self._warned = (math.nan, math.nan)   # command, kappa the last warning had

    def quiet(self, t: float) -> bool:
        """Tell whether no warning can go out at ``t`` [s] whatever its subject (the period)."""
        return self._throttle.quiet(t)

    def due(self, t: float, continuing: bool, command: float, kappa: float) -> bool:
        """
        Tell whether the warning of a clamp at ``t`` [s] goes out now (if so count it as sent).

        ``continuing``: the clamp was on at the previous sample too; ``command`` [N m/rad] and
        ``kappa`` [N/(m degC)] are what the warning would state.
        """
        last_command, last_kappa = self._warned
        if (continuing and command == last_command
                and abs(kappa - last_kappa) <= self.kappa_step * abs(last_kappa)):
            return False
        if not self._throttle.due(t):
            return False
        self._warned = (command, kappa)
        return True
