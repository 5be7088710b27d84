"""
The tolerance box of the bundle model, by interval arithmetic (no ROS; floats or arrays).

A healthy bundle obeys ``C dT' = g P - lambda dT (1 + beta dT)`` with ``C_th``, ``lambda`` and
``R`` (``g = R_model / R``) each within ``+-tolerance`` of the layer's values, extra convective
cooling up to ``convection_beta`` and the room within ``T_amb_tolerance`` of ``safety.T_amb``.
:class:`ThermalBox` gives the fastest and slowest rate any such rig can have at a rise, and the
largest power after which the hottest one stays below a limit. The rates are compiled
(:func:`rate_hi_of`, :func:`rate_lo_of`) so the monitor's compiled passes use the same code.
"""
from __future__ import annotations

import numpy as np

from .monitor_config import MonitorConfig
from ..compiled import compiled

# the box as one float array for the compiled rates
G_LO, G_HI, LAM_LO, LAM_HI, C_LO, C_HI, BETA, TAU_LO, TAU_HI, T_AMB_TOL = range(10)


@compiled('float64(float64[::1], float64, float64, float64, boolean)')
def rate_hi_of(c, P, dT, h_hi, with_heat):
    """
    :meth:`ThermalBox.rate_hi` on the box's array ``c``: the highest dT' [degC/s] at ``dT``.

    ``h_hi`` [degC/J] the identified heating coefficient's upper end, used ``with_heat``.
    Python's min and max (the first argument kept on a tie or nan).
    """
    x = dT - c[T_AMB_TOL]
    a, b = c[LAM_LO] * x, c[LAM_HI] * x
    num = P * c[G_HI] - (b if b < a else a)
    a, b = num / c[C_LO], num / c[C_HI]
    rate = b if b > a else a
    if with_heat:
        a, b = x / c[TAU_HI], x / c[TAU_LO]
        loss = b if b < a else a
        a = P * h_hi - loss
        rate = rate if rate < a else a
    return rate


@compiled('float64(float64[::1], float64, float64, float64, boolean)')
def rate_lo_of(c, P, dT, h_lo, with_heat):
    """
    :meth:`ThermalBox.rate_lo` on the box's array ``c``: the lowest dT' [degC/s] at ``dT``.

    ``h_lo`` [degC/J] the identified heating coefficient's lower end, used ``with_heat``.
    """
    x = dT + c[T_AMB_TOL]
    convection = 1.0 + c[BETA] * (0.0 if 0.0 > x else x)     # only above the room
    a, b = c[LAM_HI] * convection * x, c[LAM_LO] * x
    num = P * c[G_LO] - (b if b > a else a)
    a, b = num / c[C_HI], num / c[C_LO]
    rate = b if b < a else a
    if with_heat:
        a, b = x * convection / c[TAU_LO], x / c[TAU_HI]
        loss = b if b > a else a
        a = P * h_lo - loss
        rate = rate if rate > a else a
    return rate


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
        self.c = np.array([self.g_lo, self.g_hi, self.lam_lo, self.lam_hi, self.C_lo, self.C_hi,
                           self.beta, self.tau_lo, self.tau_hi, self.T_amb_tolerance])

    def rate_hi(self, P: float, dT: float, heat: tuple[float, float] | None = None) -> float:
        """
        Return the highest dT' [degC/s] any rig in the box has at rise ``dT`` under power ``P``.

        ``P`` in model W, ``dT`` above ``safety.T_amb``; the room may be warmer by up to
        ``T_amb_tolerance`` (the bundle's true rise is then smaller: it cools less). With an
        identified heating coefficient ``heat = (h_lo, h_hi)`` [degC/J], only the rigs in it.
        Each term takes its extreme over the box's ends: the least loss (``lambda_lo`` above the
        room, ``lambda_hi`` below it), then the smallest ``C`` while heating, the largest while
        cooling (:func:`rate_hi_of`).
        """
        return rate_hi_of(self.c, P, dT, 0.0 if heat is None else heat[1], heat is not None)

    def rate_lo(self, P: float, dT: float, heat: tuple[float, float] | None = None) -> float:
        """
        Return the lowest dT' [degC/s] (fastest cooling, slowest heating; the room up to colder).

        As :meth:`rate_hi` with the other extremes: the largest loss (``lambda_hi`` with the
        convection above the room, ``lambda_lo`` below it), the largest ``C`` while heating
        (:func:`rate_lo_of`).
        """
        return rate_lo_of(self.c, P, dT, 0.0 if heat is None else heat[0], heat is not None)

    def cap_power(self, dT_hi: float, dT_limit: float) -> float:
        """Largest model power after which the highest rise stays at or below ``dT_limit``."""
        headroom = (dT_limit - dT_hi) / self.Ts
        x = dT_hi - self.T_amb_tolerance           # the room warmer: the least cooling
        cooling = self.lam_lo * x if x >= 0.0 else self.lam_hi * x
        if headroom <= 0.0:
            # the bound is at or above the limit: at most the power under which it cannot rise
            return max(0.0, cooling / self.g_hi)
        return max(0.0, (self.C_lo * headroom + cooling) / self.g_hi)
