"""
The tolerance box of the bundle model, by interval arithmetic (no ROS; floats or arrays).

A healthy bundle obeys ``C dT' = g P - lambda dT (1 + beta dT)`` with ``C_th``, ``lambda`` and
``R`` (``g = R_model / R``) each within ``+-tolerance`` of the layer's values, extra convective
cooling up to ``convection_beta`` and the room within ``T_amb_tolerance`` of ``safety.T_amb``.
:class:`ThermalBox` gives the fastest and slowest rate any such rig can have at a rise, and the
largest power after which the hottest one stays below a limit.
"""
from __future__ import annotations

import numpy as np

from .monitor_config import MonitorConfig


class ThermalBox:
    """Fastest and slowest temperature rate over the tolerance box."""

    def __init__(self, cfg: MonitorConfig):
        tol = cfg.tolerance
        self.Ts = cfg.Ts
        self.g_lo, self.g_hi = 1.0 / (1.0 + tol), 1.0 / (1.0 - tol)   # true/model power (R)
        self.lam_lo, self.lam_hi = cfg.lam * (1.0 - tol), cfg.lam * (1.0 + tol)
        self.C_lo, self.C_hi = cfg.C_th * (1.0 - tol), cfg.C_th * (1.0 + tol)
        self.beta = cfg.convection_beta

        self.tau_lo, self.tau_hi = self.C_lo / self.lam_hi, self.C_hi / self.lam_lo
        self.T_amb_tolerance = cfg.T_amb_tolerance

    def rate_hi(self, P, dT, heat=None):
        """
        Return the highest dT' [degC/s] any rig in the box has at rise ``dT`` under power ``P``.

        ``P`` in model W, ``dT`` above ``safety.T_amb``; the room may be warmer by up to
        ``T_amb_tolerance`` (the bundle's true rise is then smaller: it cools less). With an
        identified heating coefficient ``heat = (h_lo, h_hi)`` [degC/J], only the rigs in it.
        Floats or arrays that broadcast (every anchor of both bundles at once). Each term takes
        its extreme over the box's ends: the least loss (``lambda_lo`` above the room,
        ``lambda_hi`` below it), then the smallest ``C`` while heating, the largest while cooling.
        Plain floats are worked out with Python's own operations (the same IEEE results, a
        fraction of numpy's cost per call: the cap asks this on every output).
        """
        x = dT - self.T_amb_tolerance
        if not (isinstance(x, np.ndarray) or isinstance(P, np.ndarray)
                or isinstance(heat, np.ndarray)):
            num = P * self.g_hi - min(self.lam_lo * x, self.lam_hi * x)
            rate = max(num / self.C_lo, num / self.C_hi)
            if heat is not None:
                loss = min(x / self.tau_hi, x / self.tau_lo)
                rate = min(P * heat[1] - loss, rate)
            return rate
        num = P * self.g_hi - np.minimum(self.lam_lo * x, self.lam_hi * x)
        rate = np.maximum(num / self.C_lo, num / self.C_hi)
        if heat is not None:
            loss = np.minimum(x / self.tau_hi, x / self.tau_lo)
            rate = np.minimum(P * heat[1] - loss, rate)
        return rate

    def rate_lo(self, P, dT, heat=None):
        """
        Return the lowest dT' [degC/s] (fastest cooling, slowest heating; the room up to colder).

        As :meth:`rate_hi` with the other extremes: the largest loss (``lambda_hi`` with the
        convection above the room, ``lambda_lo`` below it), the largest ``C`` while heating.
        """
        x = dT + self.T_amb_tolerance
        if not (isinstance(x, np.ndarray) or isinstance(P, np.ndarray)
                or isinstance(heat, np.ndarray)):
            convection = 1.0 + self.beta * max(x, 0.0)
            num = P * self.g_lo - max(self.lam_hi * convection * x, self.lam_lo * x)
            rate = min(num / self.C_hi, num / self.C_lo)
            if heat is not None:
                loss = max(x * convection / self.tau_lo, x / self.tau_hi)
                rate = max(P * heat[0] - loss, rate)
            return rate
        convection = 1.0 + self.beta * np.maximum(x, 0.0)   # only above the room
        num = P * self.g_lo - np.maximum(self.lam_hi * convection * x, self.lam_lo * x)
        rate = np.minimum(num / self.C_hi, num / self.C_lo)
        if heat is not None:
            loss = np.maximum(x * convection / self.tau_lo, x / self.tau_hi)
            rate = np.maximum(P * heat[0] - loss, rate)
        return rate

    def cap_power(self, dT_hi: float, dT_limit: float) -> float:
        """Largest model power after which the highest rise stays at or below ``dT_limit``."""
        headroom = (dT_limit - dT_hi) / self.Ts
        x = dT_hi - self.T_amb_tolerance           # the room warmer: the least cooling
        cooling = self.lam_lo * x if x >= 0.0 else self.lam_hi * x
        if headroom <= 0.0:
            # the bound is at or above the limit: at most the power under which it cannot rise
            return max(0.0, cooling / self.g_hi)
        return max(0.0, (self.C_lo * headroom + cooling) / self.g_hi)
