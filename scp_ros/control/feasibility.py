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
from .thermal_limits import bounds_pair
from ..compiled import compiled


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


@compiled('UniTuple(float64, 6)(float64, float64, float64, float64, float64, float64, float64, '
          'float64, float64, float64, float64, float64)')
def first_move_pair(C_th, lam, Ts, T_amb, T_max, margin, p_hw, tolerance, observed1, observed2,
                    T1, T2):
    """
    Return the first move's power bounds [W] and which bundle is at ``T_max - margin``.

    Eq. 10 on the observed temperatures [degC], never below the readings minus ``tolerance``;
    a raw reading above T_max itself cuts that bundle's heating at once. As ``(lower1, lower2,
    upper1, upper2, over1, over2)``, ``over`` 1.0 where the bundle is at ``T_max - margin``.
    """
    T_ceiling = T_max - margin
    at1, at2 = max(observed1, T1 - tolerance), max(observed2, T2 - tolerance)
    lower1, lower2, upper1, upper2 = bounds_pair(C_th, lam, Ts, T_amb, T_ceiling, p_hw, at1, at2)
    over1 = 1.0 if at1 >= T_ceiling else 0.0
    over2 = 1.0 if at2 >= T_ceiling else 0.0
    if T1 > T_max:
        lower1 = upper1 = 0.0
        over1 = 1.0
    if T2 > T_max:
        lower2 = upper2 = 0.0
        over2 = 1.0
    return lower1, lower2, upper1, upper2, over1, over2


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


def clamp_temperature_offset(limited: ModelParams, theta: float, T_s: float,
                             dT_max: float | None = None) -> tuple[float, str | None]:
    """
    Return the offset ``T_s`` [degC] reachable at ``|theta|`` [rad] nearest ``T_s``, warning.

    ``dT_max``: ``limited``'s largest rise [degC] (:func:`~scp_ros.control.model.sum_range`).
    """
    s_min, s_max = mdl.sum_range(limited, theta, dT_max)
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
        self.m_mech = M[0, :2].tolist()
        self.g_ss = float(M[0, 3] / M[3, 3])
        self.K = K                 # degC/rad, the paper's difference per angle (no load)

    def bounds(self, theta_ref: np.ndarray, d: np.ndarray | None,
               dT_max: float) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the least and largest sum at each angle, each bundle within ``[0, dT_max]``.

        The difference ``D`` the angle needs is against the load ``d`` when given, else
        ``K |theta|``; the sum lies in ``[|D|, max(2 dT_max - |D|, |D|)]`` (:func:`sum_bounds`).
        """
        theta_ref = np.ascontiguousarray(theta_ref, dtype=float)
        lo, hi = np.empty_like(theta_ref), np.empty_like(theta_ref)
        d0, d1 = (0.0, 0.0) if d is None else (float(d[0]), float(d[1]))
        sum_bounds(theta_ref, d is not None, d0, d1, self.m_mech[0], self.m_mech[1],
                   self.g_ss, self.K, dT_max, lo, hi)
        return lo, hi


@compiled('void(float64[::1], boolean, float64, float64, float64, float64, float64, float64, '
          'float64, float64[::1], float64[::1])')
def sum_bounds(theta_ref, load_aware, d0, d1, m0, m1, g_ss, K, dT_max, lo, hi):
    """
    :meth:`SumLimits.bounds` into ``lo``, ``hi`` [degC] at the angles ``theta_ref`` [rad].

    With ``load_aware`` the difference held is ``(theta - M[0,0] d0 - M[0,1] d1) / g`` (the load
    ``d`` held, ``M = (I - A_d)^-1``), else ``K |theta|``.
    """
    held = m0 * d0 + m1 * d1
    for i in range(theta_ref.shape[0]):
        D = abs((theta_ref[i] - held) / g_ss) if load_aware else abs(theta_ref[i]) * K
        lo[i] = D
        hi[i] = max(2.0 * dT_max - D, D)


@compiled('void(float64[::1], float64[::1], float64[::1], float64)')
def keep_headroom(s, s_model, hi, headroom):
    """
    Keep a sum ``s`` a kappa estimate raised above the model's ``s_model`` below ``hi - headroom``.

    So the angle loop keeps room to heat one bundle while the other cools; never below the
    model's target itself (the cap is at least ``s_model``, so a sum not raised is kept). In place
    on ``s`` [degC].
    """
    for i in range(s.shape[0]):
        s[i] = min(s[i], max(s_model[i], hi[i] - headroom))
