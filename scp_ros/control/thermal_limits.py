"""
Per-sample power limits from the heat model (paper eq. 9-10).

From ``C_th (T_{k+1} - T_k) / T = P_k - lambda (T_k - T_amb)`` the power that brings a bundle
exactly to a temperature bound within one sample is
``P = C_th (T_bound - T_k) / T + lambda (T_k - T_amb)``. The upper bound uses
``T_max - margin`` (the margin absorbs the IR sensor's lag and noise); the lower bound uses
``T_min`` (ambient unless given). Both are then clipped to the hardware range ``[0, P_max]``,
so a reading above ``T_max`` gives a zero upper bound (no heating) instead of an infeasible,
negative one.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import max_power, ModelParams
from ..compiled import compiled


@compiled('UniTuple(float64, 2)(float64, float64, float64, float64, float64, float64, float64)')
def eq10_limits(C_th, lam, Ts, T_amb, T_min, T_max, T_k):
    """Return eq. 10 as printed: ``(P_min, P_max)`` [W] for a bundle temperature ``T_k`` [degC]."""
    p_min = C_th * (T_min - T_k) / Ts + lam * (T_k - T_amb)
    p_max = C_th * (T_max - T_k) / Ts + lam * (T_k - T_amb)
    return p_min, p_max


@compiled('UniTuple(float64, 4)(float64, float64, float64, float64, float64, float64, float64, '
          'float64)')
def bounds_pair(C_th, lam, Ts, T_amb, T_ceiling, p_hw, T1, T2):
    """
    Eq. 10 on both bundles at ``T1``, ``T2`` [degC]: ``(lower1, lower2, upper1, upper2)`` [W].

    ``T_min = T_amb``, ``T_max = T_ceiling``, intersected with ``[0, p_hw]``.
    """
    p_min1, p_max1 = eq10_limits(C_th, lam, Ts, T_amb, T_amb, T_ceiling, T1)
    p_min2, p_max2 = eq10_limits(C_th, lam, Ts, T_amb, T_amb, T_ceiling, T2)
    upper1, upper2 = min(max(p_max1, 0.0), p_hw), min(max(p_max2, 0.0), p_hw)
    return min(max(p_min1, 0.0), upper1), min(max(p_min2, 0.0), upper2), upper1, upper2


@dataclass(frozen=True)
class PowerBounds:
    lower: np.ndarray       # W, per bundle
    upper: np.ndarray       # W, per bundle
    over_limit: np.ndarray  # bool per bundle: the reading is at or above T_max - margin


def power_bounds_pair(m: ModelParams, Ts: float, T1: float, T2: float,
                      margin: float) -> tuple[list[float], list[float], list[bool]]:
    """
    Bounds for the next input of both bundles given their absolute temperatures [degC].

    Eq. 10 with ``T_max - margin`` and ``T_min = T_amb``, intersected with ``[0, max_power]``, as
    ``([lower1, lower2], [upper1, upper2], [over1, over2])`` (:func:`bounds_pair`).
    """
    T_ceiling = m.T_max - margin
    T1, T2 = float(T1), float(T2)
    lower1, lower2, upper1, upper2 = bounds_pair(m.C_th, m.lam, Ts, m.T_amb, T_ceiling,
                                                 max_power(m), T1, T2)
    return [lower1, lower2], [upper1, upper2], [T1 >= T_ceiling, T2 >= T_ceiling]


def power_bounds(m: ModelParams, Ts: float, temperatures, margin: float) -> PowerBounds:
    """:func:`power_bounds_pair` as arrays, for temperatures ``(T1, T2)`` [degC]."""
    T1, T2 = temperatures
    lower, upper, over = power_bounds_pair(m, Ts, T1, T2, margin)
    return PowerBounds(np.array(lower), np.array(upper), np.array(over))
