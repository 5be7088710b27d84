"""
Thermal fit: ``C_th dT/dt = P - lambda (T - T_amb)`` (paper eq. 1, section III-A) from power steps.

The bundle temperature is seen through the IR sensor's first-order lag (known,
``plant.ir.lag_s`` of the config) and simulated exactly; ``C_th``, ``lambda`` (and ``T_amb``
without an ambient reading) come from nonlinear least squares. The dynamic and joint fits reuse
:class:`ThermalSeries` for the true bundle temperature.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from .dataset import Dataset, ir_sensor_lag, require_excitation
from .lti import lti_response
from .results import (covariance_from_jacobian, Estimate, FitResult, quality, ratio_se, Trace,
                      Z95)


def thermal_response(t, power, ambient, C_th, lam, T0, sensor_lag):
    """Return the true bundle temperature and IR reading [degC] for ``power`` [W] per sample."""
    if sensor_lag > 0:
        A = np.array([[-lam / C_th, 0.0], [1.0 / sensor_lag, -1.0 / sensor_lag]])
        B = np.array([[1.0 / C_th, lam / C_th], [0.0, 0.0]])
        X = lti_response(A, B, t, np.column_stack([power, ambient]), np.array([T0, T0]))
        return X[:, 0], X[:, 1]
    A = np.array([[-lam / C_th]])
    B = np.array([[1.0 / C_th, lam / C_th]])
    X = lti_response(A, B, t, np.column_stack([power, ambient]), np.array([T0]))
    return X[:, 0], X[:, 0]


@dataclass
class ThermalFit:
    C_th: float
    lam: float
    T_amb: float | None
    cov: np.ndarray
    names: list[str]
    true_temperature: list[np.ndarray]
    measured_fit: list[np.ndarray]
    ambient: list[np.ndarray]
    p: np.ndarray  # solution in the parameterisation of ThermalSeries


class ThermalSeries:
    """
    The thermal model of one or more ``(label, t, power, temperature, ambient_or_None)`` series.

    Its parameters are ``[log C_th, log lambda, (T_amb), T0 per series]``; ``T_amb`` is fitted
    when a series has no ambient reading.
    """

    def __init__(self, series, sensor_lag: float, guess: tuple[float, float] = (8.0, 0.5)):
        self.series = list(series)
        self.sensor_lag = sensor_lag
        self.fit_amb = any(s[4] is None for s in self.series)
        T_first = [float(np.median(s[3][:5])) for s in self.series]
        amb = [min(T_first)] if self.fit_amb else []
        self.p0 = np.array([math.log(guess[0]), math.log(guess[1]), *amb, *T_first])
        self.n_shared = 3 if self.fit_amb else 2

    def unpack(self, p):
        return math.exp(p[0]), math.exp(p[1]), (p[2] if self.fit_amb else None), p[self.n_shared:]

    def ambient(self, p) -> list[np.ndarray]:
        Ta = self.unpack(p)[2]
        return [s[4] if s[4] is not None else np.full_like(s[1], Ta) for s in self.series]

    def simulate(self, p) -> list[tuple[np.ndarray, np.ndarray]]:
        """Return the ``(true, measured)`` temperature of each series [degC]."""
        C, lam, _, T0s = self.unpack(p)
        return [thermal_response(s[1], s[2], a, C, lam, T0, self.sensor_lag)
                for s, a, T0 in zip(self.series, self.ambient(p), T0s)]

    def residuals(self, p) -> np.ndarray:
        return np.concatenate([m - s[3] for (_, m), s in zip(self.simulate(p), self.series)])

    def result(self, p, cov_p) -> ThermalFit:
        """Return the fit at ``p`` with covariance ``cov_p`` of these parameters."""
        C, lam, Ta, _ = self.unpack(p)
        scale = np.ones(len(p))  # back from log parameters: d(exp q) = exp q dq
        scale[0], scale[1] = C, lam
        sims = self.simulate(p)
        names = (['C_th', 'lambda'] + (['T_amb'] if self.fit_amb else [])
                 + [f'T0[{s[0]}]' for s in self.series])
        return ThermalFit(C, lam, Ta, cov_p * np.outer(scale, scale), names, [x[0] for x in sims],
                          [x[1] for x in sims], self.ambient(p), np.asarray(p))


def fit_thermal_series(series, sensor_lag: float,
                       guess: tuple[float, float] = (8.0, 0.5)) -> ThermalFit:
    """
    Fit ``C_th``, ``lambda`` (and ``T_amb``, one initial temperature per series) to series.

    The series are ``(label, t, power, temperature, ambient_or_None)``; the fit is least squares.
    """
    model = ThermalSeries(series, sensor_lag, guess)
    sol = least_squares(model.residuals, model.p0, method='lm', x_scale='jac')
    return model.result(sol.x, covariance_from_jacobian(sol.jac, sol.fun))


def identify_thermal(datasets: Sequence[Dataset], known: Mapping[str, Any]) -> FitResult:
    """``C_th`` and ``lambda`` (and ``T_amb`` without an ambient column) from power steps."""
    series = []
    for d in datasets:
        require_excitation(d, 'power_w', 0.1, 'W', 'constant power excites no thermal dynamics')
        require_excitation(d, 'temperature_c', 1.0, 'degC', 'the bundle temperature never changed')
        series.append((Path(d.path).name, d['time_s'], d['power_w'], d['temperature_c'],
                       d['ambient_c'] if d.has('ambient_c') else None))
    lag = ir_sensor_lag(known)
    th = fit_thermal_series(series, lag)
    se = np.sqrt(np.diag(th.cov))
    est = [Estimate('C_th', th.C_th, Z95 * se[0], 'J/degC'),
           Estimate('lambda', th.lam, Z95 * se[1], 'W/degC'),
           Estimate('tau_th', th.C_th / th.lam, Z95 * ratio_se(th.C_th, th.lam, th.cov[:2, :2]),
                    's',
                    'C_th / lambda')]
    keys = {'C_th': th.C_th, 'lambda': th.lam}
    if th.T_amb is not None:
        est.append(Estimate('T_amb', th.T_amb, Z95 * se[2], 'degC', 'no ambient_c column: fitted'))
        keys['T_amb'] = th.T_amb
    all_T = np.concatenate([s[3] for s in series])
    all_fit = np.concatenate(th.measured_fit)
    traces = [Trace(f'temperature ({s[0]})', s[1], s[3], m, 'degC')
              for s, m in zip(series, th.measured_fit)]
    notes = [f'IR sensor lag {lag:g} s (plant.ir.lag_s) is part of the fitted model']
    return FitResult('thermal', [d.path for d in datasets], est, keys,
                     [quality('temperature_c', all_T, all_fit, 'degC')], traces, notes)
