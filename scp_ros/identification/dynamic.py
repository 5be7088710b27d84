"""
Dynamic fit: a load lifted by the bundle under power steps -> the damping ``b``.

The paper's model check (section III-B, Fig. 5: 1.9 kg, voltage steps) used to fit ``b`` of
eq. 2: ``m xddot = m g - F`` with ``F = b xdot + k x + k3 x^3 + c dT + kappa dT x`` (``k``,
``c``, ``kappa`` known from the config), the true temperature from the thermal model (eq. 1,
:mod:`.thermal`), both parts fitted together.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.optimize import least_squares

from .dataset import Dataset, ir_sensor_lag, known_value, require_excitation
from .results import covariance_from_jacobian, Estimate, FitResult, quality, Trace, Z95
from .thermal import ThermalSeries
from ..units import GRAVITY


def _quasi_static(t, dT, m, x0, b, k, k3, c, kappa):
    """
    Displacement of a hanging load with inertia neglected: ``b x' = m g - F_static``.

    Here ``F_static = (k + kappa dT) x + k3 x^3 + c dT`` (classic RK4 per sample, ``dT`` and
    ``m`` linear between samples).
    """
    drive = (m * GRAVITY - c * dT) / b              # (m g - c dT) / b at the samples
    stiff = (k + kappa * dT) / b                    # (k + kappa dT) / b at the samples
    g0, s0 = drive[:-1].tolist(), stiff[:-1].tolist()
    g1, s1 = drive[1:].tolist(), stiff[1:].tolist()
    h = np.diff(t).tolist()
    cub = k3 / b
    out = [float(x0)]
    x = float(x0)
    for i in range(len(h)):
        hi = h[i]
        ga, sa, gb, sb = g0[i], s0[i], g1[i], s1[i]
        gm, sm = 0.5 * (ga + gb), 0.5 * (sa + sb)
        r1 = ga - sa * x - cub * x * x * x
        xa = x + 0.5 * hi * r1
        r2 = gm - sm * xa - cub * xa * xa * xa
        xb = x + 0.5 * hi * r2
        r3 = gm - sm * xb - cub * xb * xb * xb
        xc = x + hi * r3
        r4 = gb - sb * xc - cub * xc * xc * xc
        x += hi * (r1 + 2.0 * r2 + 2.0 * r3 + r4) / 6.0
        out.append(x)
    return np.array(out)


LOAD_SETTLE_TAUS = 6.0   # mechanical time constants b/k after a load change left out of the b fit


def _after_load_changes(t: np.ndarray, load: np.ndarray, settle_s: float) -> np.ndarray:
    """
    Weights of the displacement residuals: 0 within ``settle_s`` after load changes, else 1.

    The load changes are the logged ones. A load hung on or taken off moves the bundle in a
    transient of ``b / k`` that the inertia-free model gets wrong twice: the change happened
    somewhere between two samples (the log says only which), and the load's inertia (``m / b``) is
    not in the model. Both errors scale with the sample interval and the load, not with ``b``, and
    would go into ``b``; the static levels after the change still inform ``x0`` and the cubic.
    """
    w = np.ones(t.size)
    for i in np.flatnonzero(np.diff(load) != 0.0) + 1:
        w[(t >= t[i - 1]) & (t < t[i] + settle_s)] = 0.0
    return w


def identify_dynamic(datasets: Sequence[Dataset], known: Mapping[str, Any]) -> FitResult:
    """
    ``b`` from a load lifted under power steps, given ``k``, ``c`` and ``kappa``.

    Model: the thermal model of :func:`fit_thermal_series` for the true temperature, and
    ``b x' = m g - (k x + k3 x^3 + c dT + kappa dT x)`` for the displacement, with a nuisance
    cubic ``k3`` and the initial ``x``. The temperature input is slow next to both poles of
    ``m s^2 + b s + k_loc``, so the load follows it with the sum of their time constants,
    ``b / k_loc``: the inertia-free fit's damping is ``b`` itself (to first order in ``s``).

    ``b`` lives in a lag of about 0.4 s behind a 12 s thermal response, so an error of the
    thermal time constant passes into ``b`` almost second for second. The thermal and mechanical
    parameters are therefore fitted together at the end, each signal weighted by its residual
    RMS from the separate fits: the precise displacement then also informs the thermal time
    constant.
    """
    k = known_value(known, 'model.k', 'dynamic')
    c = known_value(known, 'model.c', 'dynamic')
    kappa = float(known.get('model.kappa', 0.0))
    lag = ir_sensor_lag(known)
    series = []
    for d in datasets:
        require_excitation(d, 'power_w', 0.1, 'W', 'constant power moves nothing')
        require_excitation(d, 'displacement_m', 1e-4, 'm', 'the load never moved')
        if np.any(d['load_kg'] <= 0):
            raise d.error('load_kg', 'must be positive (the mass the bundle lifts)')
        series.append((Path(d.path).name, d['time_s'], d['power_w'], d['temperature_c'],
                       d['ambient_c'] if d.has('ambient_c') else None))
    thermal = ThermalSeries(series, lag)
    first = least_squares(thermal.residuals, thermal.p0, method='lm', x_scale='jac')
    th = thermal.result(first.x, covariance_from_jacobian(first.jac, first.fun))
    n_th = th.p.size

    def displacement(p_th, p_mech):
        b, k3 = math.exp(p_mech[0]), p_mech[1] * 1e4
        true_T = [x[0] for x in thermal.simulate(p_th)]
        # force depends on T - T_amb with T_amb a constant reference: the file's mean ambient
        # (the ambient reading's own noise would otherwise enter the force)
        return [_quasi_static(d['time_s'], Tt - float(np.mean(a)), d['load_kg'], x0, b, k, k3, c,
                              kappa)
                for d, Tt, a, x0 in zip(datasets, true_T, thermal.ambient(p_th), p_mech[2:])]

    weights = [np.ones(d.n) for d in datasets]

    def x_residuals(p_th, p_mech):
        return np.concatenate([w * (xs - d['displacement_m'])
                               for xs, d, w in zip(displacement(p_th, p_mech), datasets, weights)])

    # 1) mechanics on the separately fitted thermal model; then once more without the
    #    transients of load changes (see LOAD_SETTLE_TAUS), timed by the first fit's b
    p_mech0 = ([math.log(150.0), 0.0]
               + [float(np.median(d['displacement_m'][:5])) for d in datasets])
    mech = least_squares(lambda q: x_residuals(th.p, q), p_mech0, method='lm', x_scale='jac')
    settle = LOAD_SETTLE_TAUS * math.exp(mech.x[0]) / k
    weights[:] = [_after_load_changes(d['time_s'], d['load_kg'], settle) for d in datasets]
    if any(np.any(w == 0.0) for w in weights):
        mech = least_squares(lambda q: x_residuals(th.p, q), mech.x, method='lm', x_scale='jac')
    sigma_T = max(float(np.sqrt(np.mean(thermal.residuals(th.p) ** 2))), 1e-9)
    sigma_x = max(float(np.sqrt(np.mean(mech.fun ** 2))), 1e-12)

    # 2) everything together, each signal in units of its own residual RMS
    def joint(q):
        return np.concatenate([thermal.residuals(q[:n_th]) / sigma_T,
                               x_residuals(q[:n_th], q[n_th:]) / sigma_x])

    sol = least_squares(joint, np.concatenate([th.p, mech.x]), method='lm', x_scale='jac')
    cov = covariance_from_jacobian(sol.jac, sol.fun)
    th = thermal.result(sol.x[:n_th], cov[:n_th, :n_th])
    p_mech = sol.x[n_th:]
    cov_m = cov[n_th:, n_th:]
    b, k3 = math.exp(p_mech[0]), p_mech[1] * 1e4
    sims = displacement(th.p, p_mech)
    dT_all = np.concatenate([Tt - float(np.mean(a))
                             for Tt, a in zip(th.true_temperature, th.ambient)])
    x_all = np.concatenate([d['displacement_m'] for d in datasets])
    m_mean = float(np.mean(np.concatenate([d['load_kg'] for d in datasets])))
    k_loc = float(np.mean(k + 3 * k3 * x_all**2 + kappa * dT_all))
    b_rel = math.sqrt(cov_m[0, 0])
    est = [Estimate('b', b, Z95 * b * b_rel, 'N s/m'),
           Estimate('tau_mech', b / k_loc, Z95 * b / k_loc * b_rel, 's',
                    'b / k_loc: lag of the load behind the temperature'),
           Estimate('k3 (cubic)', k3, Z95 * 1e4 * math.sqrt(cov_m[1, 1]), 'N/m^3',
                    'nuisance: static nonlinearity'),
           Estimate('C_th (aux)', th.C_th, Z95 * math.sqrt(th.cov[0, 0]), 'J/degC',
                    'thermal part, not written'),
           Estimate('lambda (aux)', th.lam, Z95 * math.sqrt(th.cov[1, 1]), 'W/degC',
                    'thermal part, not written')]
    traces = []
    for d, xs, Tm in zip(datasets, sims, th.measured_fit):
        name = Path(d.path).name
        traces.append(Trace(f'displacement ({name})', d['time_s'], d['displacement_m'], xs, 'm'))
        traces.append(Trace(f'temperature ({name})', d['time_s'], d['temperature_c'], Tm, 'degC'))
    T_all = np.concatenate([d['temperature_c'] for d in datasets])
    qs = [quality('displacement_m', x_all, np.concatenate(sims), 'm'),
          quality('temperature_c', T_all, np.concatenate(th.measured_fit), 'degC')]
    notes = [f'known: k = {k:g} N/m, c = {c:g} N/degC, kappa = {kappa:g} N/(m degC), IR lag '
             f'{lag:g} s; mean load {m_mean:g} kg, mean local stiffness {k_loc:.4g} N/m',
             'thermal and mechanical parts fitted together (the displacement also times the '
             'thermal response)']
    left_out = sum(int(np.sum(w == 0.0)) for w in weights)
    if left_out:
        notes.append(f'{left_out} samples within {settle:.2g} s after load changes left out of '
                     'the fit (their timing inside a sample interval and the load inertia are not '
                     'modelled)')
    return FitResult('dynamic', [d.path for d in datasets], est, {'b': float(b)}, qs, traces,
                     notes)
