"""
Joint check: joint angle against both bundle temperatures -> gain and time constants.

The gain ``theta / (dT2 - dT1)`` is compared with the model's ``c / (2 k r)`` (eq. 2-3 at rest),
the mechanical lag with ``b / k`` and each bundle's thermal time constant with
``C_th / lambda``: a check of a full model against joint data, no model keys written.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from .dataset import Dataset, ir_sensor_lag, known_value, require_excitation
from .lti import first_order_lag
from .results import (covariance_from_jacobian, Estimate, FitResult, quality, ratio_se, Trace,
                      Z95)
from .thermal import fit_thermal_series


def identify_joint(datasets: Sequence[Dataset], known: Mapping[str, Any]) -> FitResult:
    """
    Joint gain ``theta / (dT2 - dT1)`` and time constants from a duty sequence on the joint.

    Each bundle's thermal model is fitted from its duty (power ``duty V^2 / R`` with the config's
    ``V_supply`` and ``R``), then ``theta = theta0 + G lag_tau_m(dT2 - dT1)`` with the fitted
    (unlagged) temperatures. Compared with the config's model: ``G`` against ``c / (2 k r)``,
    ``tau_m`` against ``b / k``, ``tau_th`` against ``C_th / lambda``.
    """
    V = known_value(known, 'model.V_supply', 'joint')
    R = known_value(known, 'model.R', 'joint')
    lag = ir_sensor_lag(known)
    for d in datasets:
        if np.ptp(d['duty_1']) < 1e-3 and np.ptp(d['duty_2']) < 1e-3:
            raise d.error('duty_1', 'duty_1 and duty_2 are constant: nothing excites the joint')
        if np.any((d['duty_1'] < 0) | (d['duty_1'] > 1)):
            raise d.error('duty_1', 'duty outside [0, 1]')
        if np.any((d['duty_2'] < 0) | (d['duty_2'] > 1)):
            raise d.error('duty_2', 'duty outside [0, 1]')
        require_excitation(d, 'theta_rad', 1e-3, 'rad', 'the joint never moved')
    est, keys, traces, qs = [], {}, [], []
    dT = {}
    th_fits = {}
    for i in (1, 2):
        series = [(Path(d.path).name, d['time_s'], d[f'duty_{i}'] * V**2 / R,
                   d[f'temperature_{i}_c'], None)
                  for d in datasets]
        th = fit_thermal_series(series, lag)
        th_fits[i] = th
        tau = th.C_th / th.lam
        est.append(Estimate(f'tau_th_{i}', tau, Z95 * ratio_se(th.C_th, th.lam, th.cov[:2, :2]),
                            's',
                            f'bundle {i}: C_th {th.C_th:.4g} J/degC, lambda {th.lam:.4g} W/degC'))
        dT[i] = [Tt - th.T_amb for Tt in th.true_temperature]
        for s, m in zip(series, th.measured_fit):
            traces.append(Trace(f'temperature {i} ({s[0]})', s[1], s[3], m, 'degC'))
        qs.append(quality(f'temperature_{i}_c', np.concatenate([s[3] for s in series]),
                          np.concatenate(th.measured_fit), 'degC'))
    diffs = [b - a for a, b in zip(dT[1], dT[2])]
    theta_first = [float(np.median(d['theta_rad'][:5])) for d in datasets]

    def simulate(p):
        G, tau = p[0] * 1e-3, math.exp(p[1])
        return [p[2 + j] + G * first_order_lag(d['time_s'], D, tau,
                                               (theta_first[j] - p[2 + j]) / G if G else 0.0)
                for j, (d, D) in enumerate(zip(datasets, diffs))]

    def residuals(p):
        return np.concatenate([s - d['theta_rad'] for s, d in zip(simulate(p), datasets)])

    p0 = [5.0, math.log(0.5)] + theta_first
    sol = least_squares(residuals, p0, method='lm', x_scale='jac')
    cov = covariance_from_jacobian(sol.jac, sol.fun)
    G, tau_m = sol.x[0] * 1e-3, math.exp(sol.x[1])
    est.insert(0,
               Estimate('angle_gain', G, Z95 * 1e-3 * math.sqrt(cov[0, 0]), 'rad/degC',
                        'c / (2 k r)'))
    est.insert(1, Estimate('tau_m', tau_m, Z95 * tau_m * math.sqrt(cov[1, 1]), 's', 'b / k'))
    for j, d in enumerate(datasets):
        est.append(Estimate(f'theta0[{Path(d.path).name}]', sol.x[2 + j],
                            Z95 * math.sqrt(cov[2 + j, 2 + j]),
                            'rad', 'angle offset (gravity, pretension)'))
    sims = simulate(sol.x)
    for d, s in zip(datasets, sims):
        traces.insert(0,
                      Trace(f'angle ({Path(d.path).name})', d['time_s'], d['theta_rad'], s, 'rad'))
    qs.insert(0,
              quality('theta_rad', np.concatenate([d['theta_rad'] for d in datasets]),
                      np.concatenate(sims), 'rad'))
    notes = []
    if all(f'model.{n}' in known for n in ('c', 'k', 'r', 'b', 'C_th', 'lambda')):
        g_model = known['model.c'] / (2 * known['model.k'] * known['model.r'])
        checks = [('angle_gain', G, g_model),
                  ('tau_m', tau_m, known['model.b'] / known['model.k']),
                  ('tau_th_1', est[2].value, known['model.C_th'] / known['model.lambda']),
                  ('tau_th_2', est[3].value, known['model.C_th'] / known['model.lambda'])]
        for name, got, want in checks:
            notes.append(f'check {name}: identified {got:.5g}, config model {want:.5g} '
                         f'({100 * (got - want) / want:+.2f} %)')
    return FitResult('joint', [d.path for d in datasets], est, keys, qs, traces, notes)
