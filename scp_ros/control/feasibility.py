"""
What the bundles can hold below ``T_max - margin``: the controller's feasibility clamps.

Setpoints beyond the reachable range (:func:`scp_ros.control.model.feasible_range` of the model
with ``T_max - margin``) are clamped with a warning that says the range; the temperature-sum
target over the horizon is clipped to what the bundles can hold at each previewed angle
(:class:`SumLimits`), with the load the TDE estimates when asked. SI units, temperatures in degC
(sums and differences above ambient).
"""
from __future__ import annotations

import math

import numpy as np

from . import model as mdl
from .model import ModelParams
from .thermal_limits import power_bounds_pair


class MarginLimits:
    """The model with ``T_max - margin`` and the largest rise [degC] below it, per margin."""

    def __init__(self, model: ModelParams):
        self.model = model
        self._margin: float | None = None

    def at(self, margin: float) -> tuple[ModelParams, float]:
        """Return the limited model and its ``dT_max`` (cached: the step asks every sample)."""
        if margin != self._margin:
            m = self.model
            self._limited = m.replace(T_max=max(m.T_max - margin, m.T_amb + 1e-6))
            self._dT_max = mdl.max_temperature_rise(self._limited)
            self._margin = margin
        return self._limited, self._dT_max


def first_move_bounds(m: ModelParams, Ts: float, observed: tuple[float, float],
                      readings: tuple[float, float], tolerance: float,
                      margin: float) -> tuple[list[float], list[float], list[bool]]:
    """
    Return the first move's power bounds [W] and which bundle is at ``T_max - margin``.

    Eq. 10 on the observed temperatures [degC], never below the readings minus ``tolerance``;
    a raw reading above T_max itself cuts that bundle's heating at once.
    """
    (T1, T2), (observed1, observed2), T_max = readings, observed, m.T_max
    lower, upper, over = power_bounds_pair(m, Ts, max(observed1, T1 - tolerance),
                                           max(observed2, T2 - tolerance), margin)
    if T1 > T_max:
        lower[0] = upper[0] = 0.0
        over[0] = True
    if T2 > T_max:
        lower[1] = upper[1] = 0.0
        over[1] = True
    return lower, upper, over


def clamp_stiffness(limited: ModelParams, theta: float, k: float) -> tuple[float, str | None]:
    """Return the stiffness [N m/rad] reachable at ``|theta|`` [rad] nearest ``k``, warning."""
    fr = mdl.feasible_range(limited, theta)
    if not math.isfinite(fr.stiffness_min) or fr.stiffness_min <= k <= fr.stiffness_max:
        return k, None
    k_c = min(max(k, fr.stiffness_min), fr.stiffness_max)
    return k_c, (f'stiffness setpoint {k:.4g} N m/rad is outside the reachable range '
                 f'[{fr.stiffness_min:.4g}, {fr.stiffness_max:.4g}] N m/rad at '
                 f'{math.degrees(theta):.2f} deg within T_max - margin = {limited.T_max:.1f} '
                 f'degC; clamped to {k_c:.4g} N m/rad')


def clamp_temperature_offset(limited: ModelParams, theta: float,
                             T_s: float) -> tuple[float, str | None]:
    """Return the offset ``T_s`` [degC] reachable at ``|theta|`` [rad] nearest ``T_s``, warning."""
    s_min, s_max = mdl.sum_range(limited, theta)
    hi = s_max - s_min if math.isfinite(s_max) else 0.0
    if 0.0 <= T_s <= hi:
        return T_s, None
    T_c = min(max(T_s, 0.0), max(hi, 0.0))
    return T_c, (f'temperature offset T_s = {T_s:.3g} degC is outside the reachable range '
                 f'[0, {hi:.3g}] degC at {math.degrees(theta):.2f} deg within T_max - margin = '
                 f'{limited.T_max:.1f} degC; clamped to {T_c:.3g} degC')


def sum_clamp_warning(model: ModelParams, kappa: float, s: float, bounds: tuple[float, float],
                      held: float, command: float) -> str:
    """
    Say that the sum target ``s`` [degC] was clamped to ``held`` within ``bounds`` [degC].

    In the setpoint's units too: the stiffness ``command`` [N m/rad] is not reachable; the
    range the joint holds here and the stiffness held, with stiffening ``kappa`` [N/(m degC)].
    """
    lo, hi = bounds
    m = model.replace(kappa=kappa)
    k_lo, k_hi, k_held = (mdl.joint_stiffness(m, x) for x in (lo, hi, held))
    return (f'temperature-sum target {s:.2f} degC is outside what the bundles can hold at the '
            f'previewed angle ([{lo:.2f}, {hi:.2f}] degC, with the estimated load); clamped to '
            f'{held:.2f} degC: the stiffness command {command:.4g} N m/rad is not reachable (with '
            f'kappa {kappa:.3g} N/(m degC) the joint holds [{k_lo:.4g}, {k_hi:.4g}] N m/rad '
            f'here); holding the nearest, {k_held:.4g} N m/rad (repeats on a new command or '
            'kappa, at most every 10 s)')


class SumLimits:
    """The temperature sums [degC] the bundles can hold at previewed angles, with the load."""

    def __init__(self, dm: mdl.DiscreteModel, K: float):
        M = np.linalg.inv(np.eye(4) - dm.A)
        self._m_mech = M[0, :2].tolist()
        self._g_ss = float(M[0, 3] / M[3, 3])
        self.K = K                 # degC/rad, the paper's difference per angle (no load)

    def difference_needed(self, theta_ref: np.ndarray, d: np.ndarray) -> np.ndarray:
        """
        Return ``dT2 - dT1`` [degC] that holds each previewed angle at the model's steady state.

        The disturbance ``d`` is held: ``theta = M[0,:2] d[:2] + g (dT2 - dT1)``,
        ``M = (I - A_d)^-1``.
        """
        m0, m1 = self._m_mech
        D = np.subtract(theta_ref, m0 * float(d[0]) + m1 * float(d[1]))
        return np.divide(D, self._g_ss, out=D)

    def bounds(self, theta_ref: np.ndarray, d: np.ndarray | None,
               dT_max: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the least and largest sum at each angle, each bundle within ``[0, dT_max]``.

        The difference ``D`` the angle needs is against the load ``d`` when given, else
        ``K |theta|``; the sum lies in ``[|D|, max(2 dT_max - |D|, |D|)]``.
        """
        if d is not None:
            D = self.difference_needed(theta_ref, d)
            np.abs(D, out=D)
        else:
            D = np.abs(theta_ref) * self.K
        hi = np.subtract(2.0 * dT_max, D)
        return D, np.maximum(hi, D, out=hi)


def kappa_headroom(s: np.ndarray, s_model: np.ndarray, hi: np.ndarray,
                   headroom: float) -> np.ndarray:
    """
    Keep a sum ``s`` a kappa estimate raised above the model's ``s_model`` below ``hi - headroom``.

    So the angle loop keeps room to heat one bundle while the other cools; never below the
    model's target itself (the cap is at least ``s_model``, so a sum not raised is kept).
    """
    return np.minimum(s, np.maximum(s_model, np.subtract(hi, headroom)))
