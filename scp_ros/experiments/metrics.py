"""
One run's samples (:class:`RunLog`) and the numbers judged on it (issue 3's metrics.json).

Angle errors use the TRUE angle over the profile's steady-state windows; temperatures are the
TRUE bundle temperatures over the whole run; the stiffness error compares the TRUE joint
stiffness with the commanded one where a stiffness (or T_s) is commanded, inside the windows.

A command may ask for a stiffness the truth plant cannot have at the commanded angle (the
angle against the load fixes the temperature difference, and with it the least temperature sum).
When the run logs the nearest stiffness the truth can hold (:func:`nearest_reachable_stiffness`),
the error is split per sample into ``(reachable - command) / command``, the part no controller
within the same temperature ceiling can remove (``stiffness_infeasible_pct``), and ``(true -
reachable) / command``, the controller's own (``stiffness_tracking_error_pct``); the two add up
to the total per sample (their RMS values bound the total's from above by their sum).
``stiffness_error_pct`` itself is unchanged.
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
from ..sim.plant_params import PlantParams

if TYPE_CHECKING:
    from .profiles import Profile

_ARRAYS = ('t', 'theta', 'theta_ref', 'T1', 'T2', 'T_sum_target', 'stiffness', 'stiffness_cmd',
           'duty', 'power', 'solve_time_s')
_OPTIONAL = ('kappa', 'stiffness_reachable')    # per-sample arrays a run may leave out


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
    # N m/rad: stiffness the truth can hold nearest the command at theta_ref (optional)
    stiffness_reachable: np.ndarray | None = None

    def __post_init__(self):
        for name in _ARRAYS:
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
        n = self.t.shape[0]
        for name in _ARRAYS:
            if getattr(self, name).shape[0] != n:
                rows = getattr(self, name).shape[0]
                raise ValueError(f'RunLog.{name} has {rows} rows, t has {n}')
        self.steady_windows = [(float(a), float(b)) for a, b in self.steady_windows]
        for name in _OPTIONAL:
            if getattr(self, name) is None:
                continue
            setattr(self, name, np.asarray(getattr(self, name), dtype=float))
            if getattr(self, name).shape != self.t.shape:
                raise ValueError(f'RunLog.{name} has shape {getattr(self, name).shape}, '
                                 f't has {self.t.shape}')

    @classmethod
    def from_rows(cls, truth, state, values: Mapping[str, Any], *, name: str,
                  profile: Profile | None = None, duty=None, t0: float = 0.0,
                  plant: PlantParams | None = None) -> 'RunLog':
        """
        Build the log of a run from its rows, one per sample.

        ``truth`` in the :class:`~scp_ros.layouts.GroundTruth` layout, ``state`` in the
        :class:`~scp_ros.layouts.ControllerState` layout of the step at that sample; ``values``
        the run's parameter values (model, ``mpc.solver``, ``mpc.tde``, ``plant.seed``,
        ``sample_rate``); times relative to ``t0`` [s]. ``profile`` gives the steady-state
        windows, cut to the run's length. ``duty`` (n x 2): the duties applied; by default
        recovered from the state's powers with the model. ``plant``: the truth plant, when known;
        the log then carries the stiffness it can hold nearest each command at the reference
        angle, within the controller's own ceiling ``model.T_max - mpc.temperature_margin``
        (:func:`nearest_reachable_stiffness`), for the error's split.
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
        reachable = None if plant is None else nearest_reachable_stiffness(
            plant, s['theta_ref'], s['stiffness_cmd'],
            values['model.T_max'] - values['mpc.temperature_margin'] - values['model.T_amb'])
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
                   kappa=s['kappa'], stiffness_reachable=reachable)

    def save_npz(self, path) -> None:
        meta = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in _ARRAYS and f.name not in _OPTIONAL}
        extra = {n: getattr(self, n) for n in _OPTIONAL if getattr(self, n) is not None}
        np.savez_compressed(path, **{n: getattr(self, n) for n in _ARRAYS}, **extra,
                            meta=json.dumps(meta))

    @classmethod
    def load_npz(cls, path) -> 'RunLog':
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z['meta']))
            arrays = {n: z[n] for n in _ARRAYS}
            arrays.update({n: z[n] for n in _OPTIONAL if n in z.files})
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


def reachable_stiffness(plant: PlantParams, theta, dT_ceiling: float
                        ) -> tuple[np.ndarray, np.ndarray]:
    """
    Least and largest TRUE joint stiffness [N m/rad] the plant can hold at steady state.

    At each angle ``theta`` [rad], with both bundles' rises in ``[0, dT_ceiling]`` [degC]. The
    truth's torque balance at rest, ``(c2 - kappa r theta) dT2 - (c1 + kappa r theta) dT1 =
    r (k01 + k02) theta - (k02 - k01) x0 - tau_g cos(theta) / r``, is a line in ``(dT1, dT2)``;
    the stiffness ``r^2 (k01 + k02 + kappa S)`` is affine in the sum ``S`` along it, so the range
    is at the ends of the line's segment inside the box. NaN where no rise in the box holds the
    angle. The heating power is taken to reach the ceiling (it does by far with the default
    supply). Both force coefficients must stay positive (``|kappa r theta| < c_i``).
    """
    th = np.asarray(theta, dtype=float)
    b1, b2 = plant.bundles
    r, kap = plant.r, plant.kappa
    a2 = b2.c - kap * r * th
    a1 = b1.c + kap * r * th
    if np.any(a1 <= 0.0) or np.any(a2 <= 0.0):
        raise ValueError('reachable_stiffness: the stiffening reverses the pull of a bundle at '
                         'these angles (c_i -+ kappa r theta <= 0)')
    rhs = (r * (b1.k0 + b2.k0) * th - (b2.k0 - b1.k0) * plant.x0
           - plant.gravity_torque * np.cos(th) / r)
    lo1 = np.maximum(0.0, -rhs / a1)                      # dT2 >= 0
    hi1 = np.minimum(dT_ceiling, (a2 * dT_ceiling - rhs) / a1)   # dT2 <= ceiling
    ok = lo1 <= hi1
    s_lo = lo1 * (1.0 + a1 / a2) + rhs / a2               # S = dT1 + dT2 along the line
    s_hi = hi1 * (1.0 + a1 / a2) + rhs / a2
    k_a = r * r * (b1.k0 + b2.k0 + kap * s_lo)
    k_b = r * r * (b1.k0 + b2.k0 + kap * s_hi)
    nan = np.full(th.shape, np.nan)
    return np.where(ok, np.minimum(k_a, k_b), nan), np.where(ok, np.maximum(k_a, k_b), nan)


def nearest_reachable_stiffness(plant: PlantParams, theta, command, dT_ceiling: float
                                ) -> np.ndarray:
    """Return the stiffness the truth can hold [N m/rad] nearest ``command`` at ``theta``."""
    lo, hi = reachable_stiffness(plant, theta, dT_ceiling)
    return np.minimum(np.maximum(np.asarray(command, dtype=float), lo), hi)


def _rms_pct(rel: np.ndarray) -> float:
    return float(100.0 * np.sqrt(np.mean(rel**2)))


def _stiffness_metrics(log: RunLog, mask: np.ndarray) -> dict:
    """Stiffness error and, when the run logged it, its infeasible and tracking parts."""
    cmd = log.stiffness_cmd
    has_cmd = mask & np.isfinite(cmd) & (cmd > 0)
    if not np.any(has_cmd):
        return {'stiffness_error_pct': None}
    out = {'stiffness_error_pct': _rms_pct((log.stiffness[has_cmd] - cmd[has_cmd])
                                           / cmd[has_cmd])}
    if log.stiffness_reachable is not None:
        sel = has_cmd & np.isfinite(log.stiffness_reachable)
        near, c = log.stiffness_reachable[sel], cmd[sel]
        out['stiffness_infeasible_pct'] = _rms_pct((near - c) / c) if c.size else None
        out['stiffness_tracking_error_pct'] = (_rms_pct((log.stiffness[sel] - near) / c)
                                               if c.size else None)
        # samples whose angle no rise within the ceiling holds (left out of both parts)
        out['stiffness_unholdable_samples'] = int(np.sum(has_cmd & ~sel))
    return out


def missing_samples(t: np.ndarray) -> int:
    """
    Return how many sample times are missing between the first and the last of ``t`` [s].

    The period is the median step between two samples; a recording that fell behind (a bag
    whose recorder could not keep up) has gaps of several periods, each counted as the periods
    it spans less one. Stamps that jitter about the period (a device's millisecond clock: 39,
    40 and 41 ms at 25 Hz) miss nothing.
    """
    steps = np.diff(np.asarray(t, dtype=float))
    steps = steps[steps > 0.0]
    if not steps.size:
        return 0
    periods = np.round(steps / float(np.median(steps)))
    return int(np.sum(np.maximum(periods - 1.0, 0.0)))


def compute_metrics(log: RunLog) -> dict:
    """Compute the keys of issue 3's metrics.json for one run."""
    mask = log.window_mask()
    err = np.degrees(log.theta - log.theta_ref)[mask]
    temps = np.concatenate([log.T1, log.T2])
    st = log.solve_time_s[np.isfinite(log.solve_time_s)] * 1e3
    dt = float(np.median(np.diff(log.t))) if log.t.size > 1 else 0.0
    return {
        'max_abs_error_deg': float(np.max(np.abs(err))) if err.size else float('nan'),
        'rms_error_deg': float(np.sqrt(np.mean(err**2))) if err.size else float('nan'),
        'max_temperature_c': float(np.max(temps)) if temps.size else float('nan'),
        'temperature_limit_violations': int(np.sum(np.maximum(log.T1, log.T2) > log.T_max)),
        **_stiffness_metrics(log, mask),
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
        'samples': int(log.t.size),
        'samples_missing': missing_samples(log.t),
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
