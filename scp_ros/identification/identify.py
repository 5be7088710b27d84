"""
System identification: characterisation data (CSV) -> the ``model`` section of the params file.

One function per test of the paper's protocol (section II-III), each returning a
:class:`FitResult` with every estimate's 95 % confidence interval (from the least-squares
Jacobian or the regression covariance, assuming white residuals), the fit quality (R^2,
residual RMS) of each fitted signal and the data against the fit for a figure.

- ``thermal``: ``C_th dT/dt = P - lambda (T - T_amb)`` seen through the IR sensor's first-order
  lag (known, ``plant.ir.lag_s`` of the config) -> ``C_th``, ``lambda`` (+ ``T_amb``).
- ``isometric``: force against temperature at a fixed length -> ``c`` (the slope is
  ``c + kappa x``; ``kappa`` from the config removes the length part when a displacement column
  is given).
- ``isothermal``: the paper's third-order force-strain fit at each held temperature ->
  ``k(T)``; a line through ``k(T)`` -> ``k`` at ambient and ``kappa``.
- ``dynamic``: a load lifted by the bundle under power steps, ``m xddot = m g - F`` with
  ``F = b xdot + k x + k3 x^3 + c dT + kappa dT x`` (``k``, ``c``, ``kappa`` known) -> ``b``.
- ``joint``: joint angle against both bundle temperatures -> the gain ``c / (2 k r)`` and the
  thermal and mechanical time constants, a check of a full model against joint data.

Bad data raise :class:`IdentificationError` naming the file and the column.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares
from scipy.signal import lfilter, savgol_filter

from ..units import GRAVITY

Z95 = 1.959963984540054  # two-sided 95 % normal quantile
MIN_POINTS = 20

TESTS = {
    'thermal': ('time_s', 'power_w', 'temperature_c'),
    'isometric': ('time_s', 'temperature_c', 'force_n'),
    'isothermal': ('time_s', 'displacement_m', 'force_n', 'temperature_c'),
    'dynamic': ('time_s', 'power_w', 'temperature_c', 'displacement_m', 'load_kg'),
    'joint': ('time_s', 'duty_1', 'duty_2', 'temperature_1_c', 'temperature_2_c', 'theta_rad'),
}
OPTIONAL = {
    'thermal': ('ambient_c',),
    'isometric': ('displacement_m',),
    'isothermal': (),
    'dynamic': ('ambient_c',),
    'joint': (),
}


class IdentificationError(ValueError):
    """Data that cannot identify anything; the message names the file and the column."""


# --- data ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Dataset:
    """One CSV test file: the columns a test uses, as float arrays (SI units, degC)."""

    path: str
    columns: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def has(self, name: str) -> bool:
        return name in self.columns

    @property
    def n(self) -> int:
        return len(self.columns['time_s'])

    def error(self, column: str, problem: str) -> IdentificationError:
        return IdentificationError(f"{self.path}: column '{column}': {problem}")


def read_csv(path: str | Path, test: str) -> Dataset:
    """
    Read one test file: header row, numeric rows.

    The required columns of ``test`` must exist and be finite, with strictly increasing
    ``time_s`` and at least :data:`MIN_POINTS` rows.
    """
    if test not in TESTS:
        raise IdentificationError(f'unknown test {test!r}; expected one of {", ".join(TESTS)}')
    path = Path(path)
    try:
        with path.open(newline='') as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise IdentificationError(f'{path}: cannot read the file ({exc.strerror})') from None
    if not rows:
        raise IdentificationError(f'{path}: empty file; expected a header row naming the columns')
    header = [h.strip() for h in rows[0]]
    wanted = TESTS[test] + OPTIONAL[test]
    missing = [c for c in TESTS[test] if c not in header]
    if missing:
        raise IdentificationError(
            f"{path}: column '{missing[0]}' is missing (a {test} test needs "
            f"{', '.join(TESTS[test])}; the header has {', '.join(header) or 'nothing'})")
    body = [r for r in rows[1:] if any(cell.strip() for cell in r)]
    columns: dict[str, np.ndarray] = {}
    for name in wanted:
        if name not in header:
            continue
        j = header.index(name)
        values = np.empty(len(body))
        for i, row in enumerate(body):
            cell = row[j].strip() if j < len(row) else ''
            try:
                values[i] = float(cell)
            except ValueError:
                raise IdentificationError(
                    f"{path}: column '{name}': row {i + 2} holds {cell!r}, not a number") from None
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size:
            raise IdentificationError(
                f"{path}: column '{name}': {bad.size} NaN or infinite value(s), first at row "
                f'{bad[0] + 2}')
        columns[name] = values
    data = Dataset(str(path), columns)
    if data.n < MIN_POINTS:
        raise data.error('time_s', f'only {data.n} rows; a {test} fit needs at least {MIN_POINTS}')
    dt = np.diff(data['time_s'])
    if np.any(dt <= 0):
        i = int(np.flatnonzero(dt <= 0)[0])
        raise data.error('time_s', f'time is not strictly increasing at row {i + 3} '
                                   f'({data["time_s"][i]:g} s then {data["time_s"][i + 1]:g} s)')
    return data


def require_excitation(data: Dataset, column: str, min_range: float, unit: str, why: str) -> None:
    """Refuse a test whose input ``column`` spans less than ``min_range``: it excites nothing."""
    span = float(np.ptp(data[column]))
    if span < min_range:
        raise data.error(column, f'spans only {span:.3g} {unit} (needs at least {min_range:g} '
                                 f'{unit}): {why}')


# --- results -------------------------------------------------------------------------------------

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


# --- linear simulation with piecewise-constant inputs --------------------------------------------

def _mode_step(w, h):
    """
    Exact ZOH step of ``z' = w z + v``: ``z+ = a z + g v``.

    Here ``a = e^{w h}`` and ``g = (a - 1) / w``.
    """
    a = np.exp(w * h)
    small = np.abs(w * h) < 1e-12
    g = np.where(small, h, (a - 1.0) / np.where(small, 1.0, w))
    return a, g


def lti_response(A: np.ndarray, B: np.ndarray, t: np.ndarray, u: np.ndarray,
                 x0: np.ndarray) -> np.ndarray:
    """
    States at the times ``t`` of ``x' = A x + B u`` with ``u[k]`` held over ``[t_k, t_k+1)``.

    The hold is an exact zero-order hold. Modal form: one recursive filter per mode for uniform
    sampling, a per-sample modal step otherwise; matrix exponentials only for a defective ``A``.
    Returns shape ``(len(t), n)``.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    n = A.shape[0]
    u = np.asarray(u, dtype=float).reshape(len(t), -1)
    dt = np.diff(t)
    X = np.empty((len(t), n))
    X[0] = x0
    if len(t) == 1:
        return X
    w, V = np.linalg.eig(A)
    if np.linalg.cond(V) < 1e8:
        Vinv = np.linalg.inv(V)
        z0 = Vinv @ x0
        W = u[:-1] @ (Vinv @ B).T
        Z = np.empty((len(t) - 1, n), dtype=complex)
        if np.allclose(dt, dt[0], rtol=1e-6, atol=0.0):
            a, g = _mode_step(w, dt[0])
            k = np.arange(1, len(t))[:, None]
            for i in range(n):
                Z[:, i] = lfilter([g[i]], [1.0, -a[i]], W[:, i])
            Z += a[None, :] ** k * z0[None, :]
        else:
            a, g = _mode_step(w[None, :], dt[:, None])
            gW = g * W
            z = z0.astype(complex)
            for i in range(len(dt)):
                z = a[i] * z + gW[i]
                Z[i] = z
        X[1:] = np.real(Z @ V.T)
        return X
    m = B.shape[1]
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    cache: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    x = np.asarray(x0, dtype=float)
    for i, h in enumerate(dt):
        key = round(float(h), 12)
        if key not in cache:
            E = expm(M * h)
            cache[key] = (E[:n, :n], E[:n, n:])
        Ad, Bd = cache[key]
        x = Ad @ x + Bd @ u[i]
        X[i + 1] = x
    return X


# --- thermal ------------------------------------------------------------------------------------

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


def _sensor_lag(known: Mapping[str, Any]) -> float:
    """
    Return the IR sensor's first-order lag [s].

    It is ``plant.ir.lag_s`` (none on a ``plant.nominal`` rig).
    """
    if known.get('plant.nominal', False):
        return 0.0
    return float(known.get('plant.ir.lag_s', 0.0))


def _need(known: Mapping[str, Any], name: str, test: str) -> float:
    if name not in known:
        raise IdentificationError(f'a {test} fit needs the known value {name}; '
                                  'pass --config FILE with it')
    return float(known[name])


def identify_thermal(datasets: Sequence[Dataset], known: Mapping[str, Any]) -> FitResult:
    """``C_th`` and ``lambda`` (and ``T_amb`` without an ambient column) from power steps."""
    series = []
    for d in datasets:
        require_excitation(d, 'power_w', 0.1, 'W', 'constant power excites no thermal dynamics')
        require_excitation(d, 'temperature_c', 1.0, 'degC', 'the bundle temperature never changed')
        series.append((Path(d.path).name, d['time_s'], d['power_w'], d['temperature_c'],
                       d['ambient_c'] if d.has('ambient_c') else None))
    lag = _sensor_lag(known)
    th = fit_thermal_series(series, lag)
    se = np.sqrt(np.diag(th.cov))
    est = [Estimate('C_th', th.C_th, Z95 * se[0], 'J/degC'),
           Estimate('lambda', th.lam, Z95 * se[1], 'W/degC'),
           Estimate('tau_th', th.C_th / th.lam, Z95 * _ratio_se(th.C_th, th.lam, th.cov[:2, :2]),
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


def _ratio_se(a: float, b: float, cov: np.ndarray) -> float:
    g = np.array([1.0 / b, -a / b**2])
    return float(np.sqrt(g @ cov @ g))


# --- isometric ----------------------------------------------------------------------------------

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


# --- isothermal ---------------------------------------------------------------------------------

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
    T_amb = _need(known, 'model.T_amb', 'isothermal')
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


# --- dynamic ------------------------------------------------------------------------------------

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
    k = _need(known, 'model.k', 'dynamic')
    c = _need(known, 'model.c', 'dynamic')
    kappa = float(known.get('model.kappa', 0.0))
    lag = _sensor_lag(known)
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


# --- joint --------------------------------------------------------------------------------------

def first_order_lag(t: np.ndarray, u: np.ndarray, tau: float, y0: float) -> np.ndarray:
    """``tau y' = u - y`` for a sampled smooth ``u`` (mean of both ends held per sample)."""
    u_mid = np.append(0.5 * (u[:-1] + u[1:]), u[-1])
    return lti_response(np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), t, u_mid,
                        np.array([y0]))[:, 0]


def identify_joint(datasets: Sequence[Dataset], known: Mapping[str, Any]) -> FitResult:
    """
    Joint gain ``theta / (dT2 - dT1)`` and time constants from a duty sequence on the joint.

    Each bundle's thermal model is fitted from its duty (power ``duty V^2 / R`` with the config's
    ``V_supply`` and ``R``), then ``theta = theta0 + G lag_tau_m(dT2 - dT1)`` with the fitted
    (unlagged) temperatures. Compared with the config's model: ``G`` against ``c / (2 k r)``,
    ``tau_m`` against ``b / k``, ``tau_th`` against ``C_th / lambda``.
    """
    V = _need(known, 'model.V_supply', 'joint')
    R = _need(known, 'model.R', 'joint')
    lag = _sensor_lag(known)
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
        est.append(Estimate(f'tau_th_{i}', tau, Z95 * _ratio_se(th.C_th, th.lam, th.cov[:2, :2]),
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


IDENTIFIERS: dict[str, Callable[[Sequence[Dataset], Mapping[str, Any]], FitResult]] = {
    'thermal': identify_thermal,
    'isometric': identify_isometric,
    'isothermal': identify_isothermal,
    'dynamic': identify_dynamic,
    'joint': identify_joint,
}


def identify(test: str, paths: Sequence[str | Path], known: Mapping[str, Any]) -> FitResult:
    """
    Read ``paths`` as ``test`` data and fit.

    ``known`` holds flat config values (``model.k``).
    """
    if test not in IDENTIFIERS:
        raise IdentificationError(f'unknown test {test!r}; expected one of '
                                  f'{", ".join(IDENTIFIERS)}')
    if not paths:
        raise IdentificationError(f'a {test} fit needs at least one data file')
    datasets = [read_csv(p, test) for p in paths]
    with np.errstate(over='ignore', invalid='ignore'):
        result = IDENTIFIERS[test](datasets, known)
    bad = [e.name for e in result.estimates if not math.isfinite(e.value)]
    if bad:
        raise IdentificationError(f'{", ".join(result.files)}: the {test} fit diverged '
                                  f'({", ".join(bad)} not finite)')
    return result


# --- output -------------------------------------------------------------------------------------

def params_yaml(result: FitResult) -> str:
    """Return the identified ``model`` keys as a ROS 2 params file (for config/scp_joint.yaml)."""
    import yaml
    lines = [f'# model keys identified by `identify {result.test}` from {", ".join(result.files)}']
    for e in result.estimates:
        if e.name in result.model_keys:
            lines.append(f'#   {e.name} = {e.value:.6g} +- {e.ci95:.3g} {e.unit} (95 %)')
    lines.append('# The safety layer keeps its own copy (safety.R, C_th, lambda, T_amb, ...), '
                 'cross-checked against model.* at start-up: update it deliberately.')
    model = {k: float(f'{v:.6g}') for k, v in result.model_keys.items()}
    body = {'/**': {'ros__parameters': {'model': model}}}
    return '\n'.join(lines) + '\n' + yaml.safe_dump(body, sort_keys=False)


def plot(result: FitResult, path: str | Path) -> Path:
    """Plot data against fit (and residuals) for every trace of ``result``."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = len(result.traces)
    fig, axes = plt.subplots(n, 2, figsize=(10, 2.4 * n + 0.6), squeeze=False,
                             gridspec_kw={'width_ratios': [3, 1.2]})
    for (ax, axr), tr in zip(axes, result.traces):
        every = max(1, tr.t.size // 2500)  # keep the figure small: at most ~2500 points a panel
        t, data, fit = tr.t[::every], tr.data[::every], tr.fit[::every]
        ax.plot(t, data, '.', ms=1.5, color='0.55', label='data')
        if tr.x_label == 'time [s]':
            ax.plot(t, fit, '-', lw=1.0, color='C3', label='fit')
        else:  # not a function of the x axis (rate, temperature): fitted points
            ax.plot(t, fit, '.', ms=0.8, color='C3', label='fit')
        ax.set_ylabel(f'{tr.label}\n[{tr.unit}]', fontsize=8)
        ax.set_xlabel(tr.x_label, fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, loc='best')
        axr.plot(t, data - fit, '.', ms=1.0, color='C0')
        axr.set_title('residual (data - fit)', fontsize=8)
        axr.set_xlabel(tr.x_label, fontsize=8)
        axr.tick_params(labelsize=7)
    head = '; '.join(f'{e.name} = {e.value:.4g} +- {e.ci95:.2g} {e.unit}'
                     for e in result.estimates[:3])
    fig.suptitle(f'identify {result.test}: {head}', fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
