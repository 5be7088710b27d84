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
import math
from typing import Any, Mapping, TYPE_CHECKING

import numpy as np

from ..control.controller import STATUS_CODES
from ..control.model import duty_from_power, ModelParams
from ..layouts import ControllerState, GroundTruth

if TYPE_CHECKING:
    from .profiles import Profile

_ARRAYS = ('t', 'theta', 'theta_ref', 'T1', 'T2', 'T_sum_target', 'stiffness', 'stiffness_cmd',
           'duty', 'power', 'solve_time_s')


@dataclass
class RunLog:
    """
    One sample per row, numpy arrays of equal length.

    Built by :meth:`from_rows` from the ``sim/ground_truth`` and ``controller/state`` rows of a
    run, offline (the runner) and from a bag (``plot``) alike.
    """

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

    @classmethod
    def from_rows(cls, truth, state, values: Mapping[str, Any], *, name: str,
                  profile: Profile | None = None, duty=None, t0: float = 0.0) -> 'RunLog':
        """
        Build the log of a run from its rows, one per sample.

        ``truth`` in the :class:`~scp_ros.layouts.GroundTruth` layout, ``state`` in the
        :class:`~scp_ros.layouts.ControllerState` layout of the step at that sample; ``values``
        the run's parameter values (model, ``mpc.solver``, ``mpc.tde``, ``plant.seed``,
        ``sample_rate``); times relative to ``t0`` [s]. ``profile`` gives the steady-state
        windows, cut to the run's length. ``duty`` (n x 2): the duties applied; by default
        recovered from the state's powers with the model.
        """
        g, s = GroundTruth.columns(truth), ControllerState.columns(state)
        if g['t'].shape != s['t'].shape:
            raise ValueError(f"RunLog.from_rows: {g['t'].size} ground-truth rows but "
                             f"{s['t'].size} controller-state rows")
        t = g['t'] - t0
        power = np.column_stack([s['power_1'], s['power_2']])
        if duty is None:
            duty = np.clip(duty_from_power(ModelParams.from_values(values), power), 0.0, 1.0)
        length = float(t[-1] - t[0] + 1.0 / values['sample_rate']) if t.size else 0.0
        windows = [] if profile is None else [
            (a, min(b, length)) for a, b in profile.steady_windows() if a < length]
        return cls(t=t, theta=g['theta'], theta_ref=s['theta_ref'], T1=g['T1'], T2=g['T2'],
                   T_sum_target=s['T_sum_target'], stiffness=g['stiffness'],
                   stiffness_cmd=s['stiffness_cmd'], duty=duty, power=power,
                   solve_time_s=s['solve_time'], name=name, T_max=values['model.T_max'],
                   T_amb=values['model.T_amb'], steady_windows=windows,
                   solver=values['mpc.solver'], tde=bool(values['mpc.tde']),
                   seed=int(values['plant.seed']),
                   fallback_count=int(np.sum(s['status_code'] == STATUS_CODES['fallback'])),
                   kappa=s['kappa'])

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


def tde_ablation_metrics(with_tde: dict, without_tde: dict) -> dict:
    """
    Combine the metrics of the two ``tde_ablation`` runs (paper Fig. 7) into one metrics.json.

    The improvement ratios are the errors without TDE over those with it (inf if with is 0).
    """
    def ratio(key: str) -> float:
        return without_tde[key] / with_tde[key] if with_tde[key] > 0 else math.inf

    return {'with_tde': with_tde, 'without_tde': without_tde,
            'improvement_ratio': ratio('max_abs_error_deg'),
            'improvement_ratio_kind': 'max_abs_error_deg without TDE / with TDE',
            'rms_improvement_ratio': ratio('rms_error_deg'),
            'disturbance': 'paper: d_k = 0.0005 (1 + 0.01 sin(2 pi 0.01 t)) [1 1 1 1] added to '
                           'the plant state [rad, rad/s, degC, degC] after every sample',
            **{key: with_tde[key] for key in ('seed', 'solver', 'duration_s')}}
