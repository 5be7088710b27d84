"""
One run's samples (:class:`RunLog`) and the numbers judged on it (issue 3's metrics.json).

Angle errors use the TRUE angle over the profile's steady-state windows; temperatures are the
TRUE bundle temperatures over the whole run; the stiffness error compares the TRUE joint
stiffness with the commanded one where a stiffness (or T_s) is commanded, inside the windows.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
import json

import numpy as np

_ARRAYS = ('t', 'theta', 'theta_ref', 'T1', 'T2', 'T_sum_target', 'stiffness', 'stiffness_cmd',
           'duty', 'power', 'solve_time_s')


@dataclass
class RunLog:
    """One sample per row, numpy arrays of equal length (see CONTRACTS.md)."""

    t: np.ndarray
    theta: np.ndarray
    theta_ref: np.ndarray
    T1: np.ndarray
    T2: np.ndarray
    T_sum_target: np.ndarray
    stiffness: np.ndarray
    stiffness_cmd: np.ndarray
    duty: np.ndarray
    power: np.ndarray
    solve_time_s: np.ndarray
    name: str = 'run'
    T_max: float = 80.0
    T_amb: float = 25.0
    steady_windows: list[tuple[float, float]] = field(default_factory=list)
    solver: str = ''
    tde: bool = True
    seed: int = 0
    fallback_count: int = 0
    kappa: np.ndarray | None = None   # N/(m degC) the stiffness map used per sample (optional)

    def __post_init__(self):
        for name in _ARRAYS:
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        n = self.t.shape[0]
        for name in _ARRAYS:
            if getattr(self, name).shape[0] != n:
                rows = getattr(self, name).shape[0]
                raise ValueError(f'RunLog.{name} has {rows} rows, t has {n}')
        self.steady_windows = [(float(a), float(b)) for a, b in self.steady_windows]
        if self.kappa is not None:
            self.kappa = np.asarray(self.kappa, dtype=float)
            if self.kappa.shape != self.t.shape:
                raise ValueError(f'RunLog.kappa has shape {self.kappa.shape}, '
                                 f't has {self.t.shape}')

    def save_npz(self, path) -> None:
        meta = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in _ARRAYS and f.name != 'kappa'}
        extra = {} if self.kappa is None else {'kappa': self.kappa}
        np.savez_compressed(path, **{n: getattr(self, n) for n in _ARRAYS}, **extra,
                            meta=json.dumps(meta))

    @classmethod
    def load_npz(cls, path) -> 'RunLog':
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z['meta']))
            arrays = {n: z[n] for n in _ARRAYS}
            if 'kappa' in z.files:
                arrays['kappa'] = z['kappa']
        meta['steady_windows'] = [tuple(w) for w in meta.get('steady_windows', [])]
        return cls(**arrays, **meta)

    def window_mask(self) -> np.ndarray:
        """Return the mask of samples inside any steady-state window (all when there is none)."""
        if not self.steady_windows:
            return np.ones(self.t.shape, dtype=bool)
        mask = np.zeros(self.t.shape, dtype=bool)
        for a, b in self.steady_windows:
            mask |= (self.t >= a) & (self.t <= b)
        return mask


def compute_metrics(log: RunLog) -> dict:
    """Compute the keys of issue 3's metrics.json for one run."""
    mask = log.window_mask()
    err = np.degrees(log.theta - log.theta_ref)[mask]
    temps = np.concatenate([log.T1, log.T2])
    cmd = log.stiffness_cmd
    has_cmd = mask & np.isfinite(cmd) & (cmd > 0)
    if np.any(has_cmd):
        rel = (log.stiffness[has_cmd] - cmd[has_cmd]) / cmd[has_cmd]
        stiffness_error = float(100.0 * np.sqrt(np.mean(rel**2)))
    else:
        stiffness_error = None
    st = log.solve_time_s[np.isfinite(log.solve_time_s)] * 1e3
    dt = float(np.median(np.diff(log.t))) if log.t.size > 1 else 0.0
    return {
        'max_abs_error_deg': float(np.max(np.abs(err))) if err.size else float('nan'),
        'rms_error_deg': float(np.sqrt(np.mean(err**2))) if err.size else float('nan'),
        'max_temperature_c': float(np.max(temps)) if temps.size else float('nan'),
        'temperature_limit_violations': int(np.sum(np.maximum(log.T1, log.T2) > log.T_max)),
        'stiffness_error_pct': stiffness_error,
        'solve_time_ms': {
            'median': float(np.median(st)) if st.size else float('nan'),
            'p99': float(np.percentile(st, 99)) if st.size else float('nan'),
            'max': float(np.max(st)) if st.size else float('nan'),
        },
        'solver': log.solver,
        'tde': bool(log.tde),
        'seed': int(log.seed),
        'duration_s': float(log.t[-1] - log.t[0] + dt) if log.t.size else 0.0,
        'fallback_count': int(log.fallback_count),
        **({'kappa_final': float(log.kappa[-1])}
           if log.kappa is not None and log.kappa.size else {}),
    }
