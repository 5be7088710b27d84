"""
The firmware's output watchdog, for simulated devices.

No valid duty command for ``timeout`` seconds (wall clock) and the power stage holds zero heating
until the next command.
"""
from __future__ import annotations

import numpy as np


class DeviceWatchdog:
    """
    Holds the newest duties; :meth:`duty` gives zero once they are older than ``timeout`` s.

    ``trips`` counts the times it expired after a command (never before the first one).
    """

    def __init__(self, timeout: float):
        if not timeout > 0.0:
            raise ValueError(f'device watchdog timeout must be positive, got {timeout!r}')
        self.timeout = float(timeout)
        self.trips = 0
        self.expired = True
        self._duty = np.zeros(2)
        self._t_command: float | None = None

    def command(self, duty, now: float) -> None:
        """Record a valid duty command that arrived at ``now`` [s]."""
        self._duty = np.array(duty, dtype=float)
        self._t_command = now
        self.expired = False

    def duty(self, now: float) -> np.ndarray:
        """Return the duties the power stage holds at ``now`` [s]."""
        if self._t_command is None:
            return np.zeros(2)
        if now - self._t_command > self.timeout:
            if not self.expired:
                self.trips += 1
                self.expired = True
            return np.zeros(2)
        return self._duty.copy()
