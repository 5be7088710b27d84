"""
Isothermal fit: the paper's third-order force-strain fit at each held temperature -> ``k(T)``.

The paper's isothermal test (section II-B, Fig. 3-4) for ``k`` of eq. 2. A line through
``k(T)`` gives the stiffness ``k`` at ambient and its temperature slope ``kappa`` (the design
notes' ``k0 + kappa dT``, from the paper's observation that the bundle stiffens when heated).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.signal import savgol_filter

from .dataset import Dataset, IdentificationError, known_value, require_excitation
from .results import Estimate, FitResult, linear_regression, quality, Trace, Z95


def temperature_levels(T: np.ndarray, bin_c: float = 1.0,
                       min_share: float = 0.01) -> list[np.ndarray]:
    """
    Return the indices of the samples held at each temperature level.

    A level is a run of 1 degC bins that each hold at least ``min_share`` of the samples; samples
    in sparse bins (transitions) belong to none.
    """
    lo = math.floor(T.min() / bin_c) * bin_c
    idx = np.floor((T - lo) / bin_c).astype(int)
    counts = np.bincount(idx)
    dense = counts >= max(5, min_share * T.size)
    levels, start = [], None
    for i, ok in enumerate(np.append(dense, False)):
        if ok and start is None:
            start = i
        elif not ok and start is not None:
            levels.append(np.flatnonzero((idx >= start) & (idx < i)))
            start = None
    return levels


def _velocity(t: np.ndarray, x: np.ndarray, window_s: float = 1.0) -> np.ndarray:
    """
    Smoothed derivative (Savitzky-Golay, cubic, about ``window_s`` wide) [unit/s].

    Jittered samples go through a uniform grid and back.
    """
    h = float(np.median(np.diff(t)))
    win = max(5, int(round(window_s / h)) | 1)
    if win >= x.size:
        return np.gradient(x, t)
    if np.allclose(np.diff(t), h, rtol=1e-3, atol=0.0):
        return savgol_filter(x, win, 3, deriv=1, delta=h)
    grid = np.arange(t[0], t[-1] + 0.5 * h, h)
    v = savgol_filter(np.interp(grid, t, x), win, 3, deriv=1, delta=h)
    return np.interp(t, grid, v)


def identify_isothermal(datasets: Sequence[Dataset], known: Mapping[str, Any]) -> FitResult:
    """
    Paper's third-order force-strain fit at each held temperature, then ``k`` and ``kappa``.

    Per level: ``F = p0 + p1 x + p2 x^2 + p3 x^3 + b xdot + q1 dT' + q2 dT' x`` where ``dT'`` is
    the deviation from the level's mean temperature (the +-2 degC of a held temperature); the
    stiffness at the level is ``p1``. Then ``k(T) = k + kappa (T - T_amb)``.
    """
    T_amb = known_value(known, 'model.T_amb', 'isothermal')
    rows = []
    for d in datasets:
        require_excitation(d, 'displacement_m', 1e-3, 'm',
                           'an isothermal test must stretch the bundle')
        v = _velocity(d['time_s'], d['displacement_m'])
        rows.append(np.column_stack([d['time_s'], d['displacement_m'], d['force_n'],
                                     d['temperature_c'], v]))
    data = np.vstack(rows)
    file_of = np.concatenate([np.full(d.n, i) for i, d in enumerate(datasets)])
    levels = temperature_levels(data[:, 3])
    levels = [g for g in levels if np.ptp(data[g, 1]) > 1e-3]
    if len(levels) < 2:
        raise IdentificationError(
            f"{', '.join(d.path for d in datasets)}: column 'temperature_c': found {len(levels)} "
            f'held temperature level(s) with strain ramps; kappa needs ramps at two or more '
            f'temperatures')
    fit = np.full(data.shape[0], np.nan)
    k_levels, k_se, T_levels, b_vals, p3_vals = [], [], [], [], []
    for g in levels:
        x, F, T, v = data[g, 1], data[g, 2], data[g, 3], data[g, 4]
        Tm = float(T.mean())
        dT = T - Tm
        X = np.column_stack([np.ones_like(x), x, x**2, x**3, v, dT, dT * x])
        coef, cov, f = linear_regression(X, F)
        fit[g] = f
        k_levels.append(coef[1])
        k_se.append(math.sqrt(cov[1, 1]))
        T_levels.append(Tm)
        b_vals.append(coef[4])
        p3_vals.append(coef[3])
    k_levels, k_se, T_levels = map(np.asarray, (k_levels, k_se, T_levels))
    Xk = np.column_stack([np.ones_like(T_levels), T_levels - T_amb])
    ck, covk, _ = linear_regression(Xk, k_levels)
    if len(levels) == 2:  # a line through two points: interval from the per-level errors only
        Xi = np.linalg.inv(Xk)
        covk = Xi @ np.diag(k_se**2) @ Xi.T
    else:
        covk = covk + np.linalg.pinv(Xk.T @ np.diag(1.0 / k_se**2) @ Xk)
    k, kappa = ck
    est = [Estimate('k', k, Z95 * math.sqrt(covk[0, 0]), 'N/m', f'at T_amb = {T_amb:g} degC'),
           Estimate('kappa', kappa, Z95 * math.sqrt(covk[1, 1]), 'N/(m degC)')]
    for Tm, kl, se in zip(T_levels, k_levels, k_se):
        est.append(Estimate(f'k({Tm:.1f} degC)', kl, Z95 * se, 'N/m',
                            'third-order fit, linear term'))
    est.append(Estimate('b (rate)', float(np.mean(b_vals)),
                        Z95 * float(np.std(b_vals, ddof=1)) if len(b_vals) > 1 else float('nan'),
                        'N s/m',
                        'from the ramp-rate dependence; not written (the dynamic test gives b)'))
    est.append(Estimate('k3 (cubic)', float(np.mean(p3_vals)),
                        Z95 * float(np.std(p3_vals, ddof=1)) if len(p3_vals) > 1 else float('nan'),
                        'N/m^3', 'third-order coefficient, mean over levels'))
    used = ~np.isnan(fit)
    traces = []
    for i, d in enumerate(datasets):
        sel = used & (file_of == i)
        order = np.argsort(data[sel, 0])
        traces.append(Trace(f'force ({Path(d.path).name})', data[sel, 0][order],
                            data[sel, 2][order],
                            fit[sel][order], 'N'))
    for g, Tm in zip(levels, T_levels):
        traces.append(Trace(f'force-strain {Tm:.0f} degC', data[g, 1], data[g, 2], fit[g], 'N',
                            'displacement [m]'))
    notes = [f'{used.sum()} of {used.size} samples lie on {len(levels)} held temperature levels '
             f'({", ".join(f"{t:.1f}" for t in T_levels)} degC); the rest (transitions) are not '
             f'fitted']
    return FitResult('isothermal', [d.path for d in datasets], est,
                     {'k': float(k), 'kappa': float(kappa)},
                     [quality('force_n', data[used, 2], fit[used], 'N')], traces, notes)
