"""
Isometric fit: force against temperature at a fixed length -> the thermal force gain ``c``.

The paper's isometric test (section II-B) for ``c`` of eq. 2, with the design notes' stiffening
term: ``F = F0 + (c + kappa x) (T - T_amb)`` at a held length. The regression slope is
``c + kappa x``; ``kappa`` from the config removes the length part when a displacement column
is given.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .dataset import Dataset, require_excitation
from .results import Estimate, FitResult, linear_regression, quality, Trace, Z95


def identify_isometric(datasets: Sequence[Dataset], known: Mapping[str, Any]) -> FitResult:
    """``c`` from force against temperature at a fixed length: ``F = F0 + (c + kappa x) dT``."""
    for d in datasets:
        require_excitation(d, 'temperature_c', 2.0, 'degC',
                           'an isometric test must heat the bundle')
    T = np.concatenate([d['temperature_c'] for d in datasets])
    F = np.concatenate([d['force_n'] for d in datasets])
    # one force offset per file (each file may be at its own length), one common slope
    X = np.zeros((T.size, 1 + len(datasets)))
    X[:, 0] = T
    row = 0
    for j, d in enumerate(datasets):
        X[row:row + d.n, 1 + j] = 1.0
        row += d.n
    coef, cov, fit = linear_regression(X, F)
    slope, slope_se = coef[0], math.sqrt(cov[0, 0])
    notes = []
    x_mean = 0.0
    if all(d.has('displacement_m') for d in datasets):
        x_mean = float(np.mean(np.concatenate([d['displacement_m'] for d in datasets])))
    else:
        notes.append('no displacement_m column: c is the force slope at the zero-strain length')
    kappa = float(known.get('model.kappa', 0.0))
    c = slope - kappa * x_mean
    if x_mean:
        notes.append(f'c = dF/dT - kappa x = {slope:.6g} - {kappa:g} * {x_mean:.4g} m '
                     f'(kappa from the config; its uncertainty is not in the interval)')
    est = [Estimate('dF/dT', slope, Z95 * slope_se, 'N/degC', 'force slope at the test length'),
           Estimate('c', c, Z95 * slope_se, 'N/degC')]
    traces = []
    row = 0
    for d in datasets:
        traces.append(Trace(f'force ({Path(d.path).name})', d['time_s'], d['force_n'],
                            fit[row:row + d.n], 'N'))
        row += d.n
    order = np.argsort(T)
    traces.append(Trace('force against temperature', T[order], F[order], fit[order], 'N',
                        'temperature [degC]'))
    return FitResult('isometric', [d.path for d in datasets], est, {'c': c},
                     [quality('force_n', F, fit, 'N')], traces, notes)
