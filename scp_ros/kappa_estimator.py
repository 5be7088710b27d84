"""Online estimate of the stiffening coefficient ``kappa`` [N/(m degC)] from the joint's torque
balance, for the stiffness -> temperature-sum map only.

Why this estimator. The truth has ``J thetaddot = c r (dT2 - dT1) - r^2 (2 k + kappa S) theta
- 2 b r^2 thetadot + tau_0`` with ``S = dT1 + dT2`` and a slowly varying load torque ``tau_0``
(gravity, pretension, anything the model leaves out). The mechanical poles are fast (0.5 s)
next to the thermal ones (12 s), so, with ``J thetaddot`` neglected, the torque the linear model
cannot explain,

    y = c r D - 2 k r^2 theta - 2 b r^2 thetadot     (model's c, k, b; D = dT2 - dT1)

is linear in two unknowns: ``y = kappa x - tau_0`` with ``x = r^2 S theta``. A straight-line
least-squares fit of ``y`` on ``x`` with exponential forgetting (recursive least squares with a
regressor ``[x, 1]``, written in closed form as weighted means and covariances) separates the
constant load (intercept) from the kappa term (slope), needs no tuning beyond a memory, and its
covariance gives the confidence. ``x`` and ``y`` are low-pass filtered alike first (IR and
encoder noise; the velocity is the filtered angle's exact derivative, so the filter commutes).

Safety of use: the fit only counts when ``S theta`` has varied (its weighted standard deviation
at least ``mpc.kappa_excitation_min``); otherwise the estimate is frozen. The value handed to the
controller is clipped to ``[mpc.kappa_min, mpc.kappa_max]`` (an estimate outside is reported as
at the bound), is taken only when its standard deviation is below ``mpc.kappa_max_std``, and
moves at most ``mpc.kappa_rate_limit`` per second. It enters only the stiffness -> sum map, never
the MPC's prediction model, and the sum target stays clamped to what the bundles can hold, so it
cannot destabilise the angle loop.

Limit: a force-per-degC ``c`` that differs between the bundles adds a torque ``(c2 - c1) r S / 2``
that, at a constant angle, cannot be told from ``kappa S theta``; the estimate then absorbs
``-(c2 - c1) / (2 r theta)``. A ``c`` common to both bundles but off by a factor scales the
estimate by the inverse factor (the fit measures torque in the model's units of ``c``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .params import POSITIVE, ModelParams, Spec, register

KAPPA = [
    Spec('mpc.kappa_estimation', bool, True, 'estimate the stiffening kappa online and map the '
         'stiffness (or the T_s stiffness it stands for) to the temperature sum with the estimate',
         dynamic=True),
    Spec('mpc.kappa_min', float, 0.3, 'smallest kappa the estimate may take (physical range); '
         'positive: the stiffness map divides by it', 'N/(m degC)', POSITIVE, 1e4),
    Spec('mpc.kappa_max', float, 15.0, 'largest kappa the estimate may take (physical range)',
         'N/(m degC)', POSITIVE, 1e4),
    Spec('mpc.kappa_memory', float, 60.0, 'time constant of the fit\'s exponential forgetting',
         's', 1.0, 1e5),
    Spec('mpc.kappa_filter', float, 2.0, 'time constant of the low-pass on the fit\'s data',
         's', 0.01, 1e3),
    Spec('mpc.kappa_excitation_min', float, 0.05, 'weighted standard deviation of S theta '
         '(temperature sum times angle) below which the estimate is frozen', 'degC rad', POSITIVE, 1e3),
    Spec('mpc.kappa_max_std', float, 1.0, 'standard deviation above which an estimate is not used',
         'N/(m degC)', POSITIVE, 1e4),
    Spec('mpc.kappa_rate_limit', float, 0.5, 'fastest change of the kappa the map uses',
         'N/(m degC s)', POSITIVE, 1e4),
]
register(KAPPA)


@dataclass(frozen=True)
class KappaSettings:
    """The ``mpc.kappa_*`` values (see :data:`KAPPA` for meaning and units)."""

    enabled: bool
    kappa_min: float
    kappa_max: float
    memory_s: float
    filter_s: float
    excitation_min: float
    max_std: float
    rate_limit: float

    @classmethod
    def from_values(cls, v) -> 'KappaSettings':
        s = cls(bool(v['mpc.kappa_estimation']), float(v['mpc.kappa_min']), float(v['mpc.kappa_max']),
                float(v['mpc.kappa_memory']), float(v['mpc.kappa_filter']),
                float(v['mpc.kappa_excitation_min']), float(v['mpc.kappa_max_std']),
                float(v['mpc.kappa_rate_limit']))
        if not s.kappa_min < s.kappa_max:
            raise ValueError(f'mpc.kappa_min ({s.kappa_min:g}) must be below mpc.kappa_max '
                             f'({s.kappa_max:g})')
        return s


class KappaEstimator:
    """Forgetting least-squares fit of ``y = kappa x - tau_0`` (module docstring) per sample."""

    def __init__(self, model: ModelParams, Ts: float, settings: KappaSettings):
        self.model = model
        self.Ts = float(Ts)
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        """Back to the model's kappa with no data (also after a gap in the samples)."""
        m = self.model
        self.value = min(max(m.kappa, self.settings.kappa_min), self.settings.kappa_max)
        self.fit = float('nan')          # latest least-squares slope (unbounded)
        self.std = float('inf')          # its standard deviation
        self.excited = False
        self.at_bound = False
        self._filt: tuple[float, float, float] | None = None   # theta_f, (S theta)_f, D_f
        self._sums = [0.0] * 6                                   # w, x, y, xx, xy, yy
        self._samples = 0

    def set_settings(self, settings: KappaSettings) -> None:
        self.settings = settings
        self.value = min(max(self.value, settings.kappa_min), settings.kappa_max)

    def update(self, theta: float, dT1: float, dT2: float) -> float:
        """Feed one sample (angle [rad], temperature rises above ambient [degC]); returns the
        kappa the stiffness map should use now."""
        m, s = self.model, self.settings
        S, D = dT1 + dT2, dT2 - dT1
        if self._filt is None:
            self._filt = (theta, S * theta, D)
        th_f, sth_f, D_f = self._filt
        a = min(self.Ts / s.filter_s, 1.0)
        thetadot_f = (theta - th_f) / s.filter_s   # derivative of the filtered angle
        th_f += a * (theta - th_f)
        sth_f += a * (S * theta - sth_f)
        D_f += a * (D - D_f)
        self._filt = (th_f, sth_f, D_f)
        self._samples += 1
        if self._samples * self.Ts < 3.0 * s.filter_s:   # filters still settling on the first sample
            return self.value
        r2 = m.r * m.r
        x = sth_f
        y = (m.c * m.r * D_f - 2.0 * m.k * r2 * th_f - 2.0 * m.b * r2 * thetadot_f) / r2
        w = math.exp(-self.Ts / s.memory_s)
        sm = self._sums
        for i, val in enumerate((1.0, x, y, x * x, x * y, y * y)):
            sm[i] = w * sm[i] + val
        n = sm[0]
        mx, my = sm[1] / n, sm[2] / n
        var_x = max(sm[3] / n - mx * mx, 0.0)
        cov = sm[4] / n - mx * my
        var_y = max(sm[5] / n - my * my, 0.0)
        self.excited = math.sqrt(var_x) >= s.excitation_min
        if self.excited:
            self.fit = cov / var_x
            n_eff = max(n * self.Ts / (2.0 * s.filter_s), 1.0)   # filtered data are correlated
            res = max(var_y - cov * cov / var_x, 0.0)
            self.std = math.sqrt(res / (var_x * n_eff))
            target = min(max(self.fit, s.kappa_min), s.kappa_max)
            self.at_bound = target != self.fit
            if self.std <= s.max_std:
                step = s.rate_limit * self.Ts
                self.value += min(max(target - self.value, -step), step)
        return self.value
