"""
The hottest each bundle can be from the power let through alone (no ROS, no readings).

After a sensor fault the reading is no evidence, and a monitor started anew by a reset has no
history: an operator who resets a lagging, low-gain or drifting sensor each time it trips let
the true bundle reach 115-168 degC in closed loop (one reset every 2 s, or as soon as each is
accepted). What is left is the power the layer let through: stepped with the fastest heating
and the slowest cooling of the tolerance box from the first trusted reading on, the highest
rise any healthy rig can have holds the true bundle whatever its sensor says. The safety layer
takes a reset of a sensor fault only once this bound is below ``safety.T_reset``, and then holds
the bundle *on probation* (its heating capped so that the bound stays at the limit) until it has
been heated for ``safety.probation`` s without a new fault: a fault that persists is found
again under power that cannot overheat the bundle.

Rises degC above ``safety.T_amb``, powers model W, times s.
"""
from __future__ import annotations

import math

from .thermal_box import ThermalBox


class PowerBound:
    """The highest rise of each of the two bundles from the power let through since the start."""

    def __init__(self, box: ThermalBox):
        self.box = box
        self.rise: list[float | None] = [None, None]   # None: no trusted reading yet

    def start(self, i: int, rise: float) -> None:
        """Start bundle ``i`` at ``rise`` (the first trusted reading, with its noise allowance)."""
        if self.rise[i] is None:
            self.rise[i] = rise

    def step(self, i: int, dt: float, P_hi: float) -> None:
        """
        Advance bundle ``i`` by ``dt`` s under at most ``P_hi`` model W.

        The box's highest rate falls as the rise grows, so the larger of its values at both
        ends of the step (the second from a first-order prediction) is an upper bound of the
        rate over the step: heating takes the start's, cooling the end's.
        """
        x = self.rise[i]
        if x is None or dt <= 0.0:
            return
        rate = self.box.rate_hi(P_hi, x)
        self.rise[i] = x + dt * max(rate, self.box.rate_hi(P_hi, x + dt * rate))

    def cooling_time(self, i: int, rise: float) -> float:
        """Return the longest time [s] bundle ``i`` needs off to come down to ``rise``."""
        x = self.rise[i]
        if x is None or x <= rise:
            return 0.0
        if rise <= self.box.T_amb_tolerance:
            return math.inf
        # the slowest cooling: the largest time constant, the room warmer by its tolerance
        tol = self.box.T_amb_tolerance
        return self.box.tau_hi * math.log((x - tol) / (rise - tol))
