"""
What the controller accepts as a setpoint: angles, trajectories and schedules, checked.

Each check raises ValueError naming what is wrong (the nodes pass the text on as the reason a
setpoint was rejected; the previous one is kept). Angles [rad] are finite and within
``MAX_ANGLE`` (beyond half a turn is a mistake, not a target); times [s] are absolute (the
sample clock), finite and strictly increasing; a stiffness [N m/rad] is positive, a temperature
offset ``T_s`` [degC] finite. A trajectory is linear between its points and held at its ends; a
schedule (:class:`scp_ros.layouts.Schedule`, the ``setpoint/schedule`` layout) is checked where
it is built and read the same way.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from ..layouts import time_series

MAX_ANGLE = math.pi


def finite(x: float, what: str) -> float:
    """Return ``x`` as a float; raise ValueError naming ``what`` if it is not a finite number."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f'{what}: {x!r} is not a number') from None
    if not math.isfinite(v):
        raise ValueError(f'{what}: {x!r} is not finite')
    return v


def angle(theta: float) -> float:
    """Return a scalar angle setpoint [rad], checked finite and within +-MAX_ANGLE."""
    v = finite(theta, 'angle setpoint [rad]')
    if abs(v) > MAX_ANGLE:
        raise ValueError(f'angle setpoint {v!r} rad is beyond +-pi')
    return v


def stiffness(k: float) -> float:
    """Return a scalar stiffness setpoint [N m/rad], checked finite and positive."""
    v = finite(k, 'stiffness setpoint [N m/rad]')
    if v <= 0.0:
        raise ValueError(f'stiffness setpoint [N m/rad]: {v!r} must be positive')
    return v


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Joint angles [rad] at absolute times [s], checked (module docstring)."""

    times: np.ndarray
    angles: np.ndarray

    def __post_init__(self):
        t, a = time_series(self.times, self.angles, 'trajectory')
        if np.any(np.abs(a) > MAX_ANGLE):
            raise ValueError('trajectory: angles beyond +-pi rad')
        object.__setattr__(self, 'times', t)
        object.__setattr__(self, 'angles', a)

    def at(self, times) -> np.ndarray:
        """Return the angles [rad] at ``times`` [s]."""
        return np.interp(times, self.times, self.angles)
