"""
Fit results and their statistics: estimates with 95 % intervals, fit quality, covariances.

The intervals come from the least-squares Jacobian or the regression covariance, assuming white
residuals (a correlated residual gets a note in the report).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

Z95 = 1.959963984540054  # two-sided 95 % normal quantile


@dataclass(frozen=True)
class Estimate:
    """An identified value with its 95 % confidence half-width."""

    name: str
    value: float
    ci95: float
    unit: str
    note: str = ''

    def line(self) -> str:
        rel = abs(self.ci95 / self.value) * 100 if self.value else float('nan')
        note = f'  ({self.note})' if self.note else ''
        return (f'{self.name:<16} = {self.value:<12.6g} +- {self.ci95:<10.3g} {self.unit:<11} '
                f'[{rel:.2f} %]{note}')


@dataclass(frozen=True)
class Quality:
    """Fit quality of one fitted signal."""

    signal: str
    r2: float
    rms: float
    unit: str
    n: int
    r1: float  # lag-1 autocorrelation of the residual: near 0 when the model explains the data

    def line(self) -> str:
        return (f'{self.signal:<16} R^2 = {self.r2:.5f}  residual RMS = {self.rms:.4g} '
                f'{self.unit}  residual lag-1 autocorrelation = {self.r1:.2f}  (n = {self.n})')


@dataclass(frozen=True)
class Trace:
    """Data against fit for one panel of the figure."""

    label: str
    t: np.ndarray
    data: np.ndarray
    fit: np.ndarray
    unit: str
    x_label: str = 'time [s]'


@dataclass
class FitResult:
    test: str
    files: list[str]
    estimates: list[Estimate]
    model_keys: dict[str, float]
    quality: list[Quality]
    traces: list[Trace]
    notes: list[str] = field(default_factory=list)

    def estimate(self, name: str) -> Estimate:
        for e in self.estimates:
            if e.name == name:
                return e
        raise KeyError(name)

    def report(self) -> str:
        lines = [f'{self.test} fit of {", ".join(self.files)}',
                 'parameters (95 % confidence interval):']
        lines += ['  ' + e.line() for e in self.estimates]
        lines.append('fit quality:')
        lines += ['  ' + q.line() for q in self.quality]
        lines += [f'note: {n}' for n in self.notes]
        lines += [f'note: the {q.signal} residual is correlated (lag-1 {q.r1:.2f}): part of it is '
                  f'model error, and the intervals, which assume white residuals, understate the '
                  f'uncertainty'
                  for q in self.quality if q.r1 > 0.5]
        return '\n'.join(lines)


def quality(signal: str, data: np.ndarray, fit: np.ndarray, unit: str) -> Quality:
    res = data - fit
    ss_tot = float(np.sum((data - data.mean()) ** 2))
    r2 = 1.0 - float(np.sum(res**2)) / ss_tot if ss_tot > 0 else float('nan')
    centred = res - res.mean()
    denom = float(centred @ centred)
    r1 = float(centred[1:] @ centred[:-1]) / denom if denom > 0 else 0.0
    return Quality(signal, r2, float(np.sqrt(np.mean(res**2))), unit, int(data.size), r1)


def covariance_from_jacobian(jac: np.ndarray, residuals: np.ndarray) -> np.ndarray:
    """Parameter covariance ``s^2 (J^T J)^-1`` with ``s^2 = SSR / (n - p)``."""
    n, p = jac.shape
    s2 = float(residuals @ residuals) / max(n - p, 1)
    return np.linalg.pinv(jac.T @ jac) * s2


def linear_regression(X: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ordinary least squares: coefficients, their covariance and the fitted values."""
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    fit = X @ coef
    return coef, covariance_from_jacobian(X, y - fit), fit


def ratio_se(a: float, b: float, cov: np.ndarray) -> float:
    """Return the standard error of ``a / b`` from the covariance of ``(a, b)``, to first order."""
    g = np.array([1.0 / b, -a / b**2])
    return float(np.sqrt(g @ cov @ g))
