"""
A simulated characterisation bench for one SCP bundle (and the joint).

It runs the paper's protocols (section II) and writes the CSV files that
:mod:`scp_ros.identification` reads. Its ``bench.*`` section is part of the
schema every node loads, so scipy's ODE solver and root finder are imported only where a test
runs (they cost a node about 24 MB).

The bench's bundle is the config's ``model`` (``kappa`` from ``plant.kappa``) with the force law
of the truth plant, ``F = b xdot + k x + k3 x^3 + c dT + kappa dT x`` (``x``: elongation from the
unstretched length, ``dT``: degC above ambient), plus a small cubic ``k3`` (``bench.cubic``) so
the paper's third-order force-strain fit has something to find. Thermal part:
``C_th dT' = P - lambda dT``, linear (the truth plant's rising convection is left out so the
round trip has one known answer). Sensors: IR thermometer as ``plant.ir.*`` (lag, noise,
resolution), load cell and displacement sensor with white noise (``bench.*``), all seeded.

Tests: ``thermal`` (power steps with fans), ``isometric`` (fixed length, power steps),
``isothermal`` (strain ramps 0-30 % of the bundle length at 0.2/0.4/1 mm/s at four held
temperatures, +-2 degC), ``dynamic`` (a 1.9 kg load lifted under power steps) and ``joint``
(:class:`scp_ros.sim.rig.SimulatedRig` under a duty sequence).
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
import math
from pathlib import Path
from typing import Any, Mapping, Sequence, TYPE_CHECKING

import numpy as np

from ..config.spec import Spec
from ..hardware.calibration import Calibration
from ..units import GRAVITY

if TYPE_CHECKING:
    from ..config.loader import JointConfig

BENCH = [
    Spec('bench.rate_hz', float, 10.0, 'sample rate of the simulated characterisation bench',
         'Hz', 1.0, 1000.0),
    Spec('bench.length_m', float, 0.105, 'unstretched bundle length (strain reference)', 'm',
         1e-3, 10.0),
    Spec('bench.cubic', float, 1.3e4,
         'cubic force-strain term k3 of the bench bundle (F += k3 x^3)', 'N/m^3', -1e9, 1e9),
    Spec('bench.load_kg', float, 1.9, 'mass lifted in the dynamic test', 'kg', 1e-3, 100.0),
    Spec('bench.isometric_strain', float, 0.02, 'fixed strain of the isometric test', '',
         0.0, 1.0),
    Spec('bench.temperature_variation_c', float, 2.0,
         'peak variation of a held temperature (isothermal)', 'degC', 0.0, 20.0),
    Spec('bench.force_noise_n', float, 0.01, 'load-cell noise (standard deviation)', 'N',
         0.0, 100.0),
    Spec('bench.displacement_noise_m', float, 5e-6,
         'displacement-sensor noise (standard deviation)', 'm', 0.0, 1.0),
    Spec('bench.ambient_noise_c', float, 0.05, 'room-thermometer noise of the ambient_c column',
         'degC', 0.0, 10.0),
]

TESTS = ('thermal', 'isometric', 'isothermal', 'dynamic', 'dynamic_load', 'joint')
ISOTHERMAL_RATES = (0.2e-3, 0.4e-3, 1.0e-3)      # m/s, the paper's elongation rates
ISOTHERMAL_LEVELS = (5.0, 20.0, 35.0, 50.0)       # degC above ambient
MAX_STRAIN = 0.30
THERMAL_STEPS = ((20, 0.0), (60, 8.0), (60, 0.0), (60, 16.0), (60, 0.0), (60, 24.0), (60, 0.0),
                 (60, 32.0), (80, 0.0))            # (duration s, power W)
ISOMETRIC_STEPS = ((20, 0.0), (50, 8.0), (50, 16.0), (50, 24.0), (50, 16.0), (50, 8.0), (60, 0.0))
DYNAMIC_STEPS = ((25, 0.0), (50, 10.0), (50, 0.0), (50, 20.0), (50, 0.0), (50, 30.0), (60, 0.0))
LOAD_STEPS = ((25, 1.9), (15, 0.5), (15, 1.9), (15, 0.5), (15, 1.9))   # (duration s, load kg)
JOINT_DUTIES = ((10, 0.0, 0.0), (40, 0.0, 0.6), (40, 0.6, 0.0), (40, 0.3, 0.3), (40, 0.0, 0.3),
                (40, 0.45, 0.15), (40, 0.0, 0.0))  # (duration s, share of max duty 1, 2)


@dataclass(frozen=True)
class BenchBundle:
    """The bench's truth (SI, degC) and its sensors."""

    C_th: float
    lam: float
    b: float
    k: float
    k3: float
    c: float
    kappa: float
    T_amb: float
    length: float
    rate_hz: float
    load_kg: float
    isometric_strain: float
    temperature_variation: float
    ir_lag: float
    ir_sigma: float
    ir_resolution: float
    force_sigma: float
    displacement_sigma: float
    ambient_sigma: float

    @classmethod
    def from_config(cls, cfg: JointConfig) -> 'BenchBundle':
        v, m = cfg.values, cfg.model
        return cls(C_th=m.C_th, lam=m.lam, b=m.b, k=m.k, k3=v['bench.cubic'], c=m.c,
                   kappa=v['plant.kappa'],
                   T_amb=m.T_amb, length=v['bench.length_m'], rate_hz=v['bench.rate_hz'],
                   load_kg=v['bench.load_kg'], isometric_strain=v['bench.isometric_strain'],
                   temperature_variation=v['bench.temperature_variation_c'],
                   ir_lag=v['plant.ir.lag_s'], ir_sigma=v['plant.ir.noise_sigma_c'],
                   ir_resolution=v['plant.ir.resolution_c'], force_sigma=v['bench.force_noise_n'],
                   displacement_sigma=v['bench.displacement_noise_m'],
                   ambient_sigma=v['bench.ambient_noise_c'])

    def truth(self) -> dict[str, float]:
        """Return the values an identification should recover (``model`` key names)."""
        return {'C_th': self.C_th, 'lambda': self.lam, 'b': self.b, 'k': self.k,
                'kappa': self.kappa,
                'c': self.c, 'T_amb': self.T_amb}

    def force(self, x, xdot, dT):
        return self.b * xdot + self.k * x + self.k3 * x**3 + self.c * dT + self.kappa * dT * x


# --- sensor models (the bench's own, fine-step) -------------------------------------------------

def ir_reading(t_fine: np.ndarray, T_fine: np.ndarray, every: int, bench: BenchBundle,
               rng: np.random.Generator) -> np.ndarray:
    """
    Return the IR readings at every ``every``-th fine sample.

    The reading is a continuous first-order lag (trapezoidal input on the fine grid), then white
    noise and resolution.
    """
    y = np.empty_like(T_fine)
    y[0] = T_fine[0]
    if bench.ir_lag > 0:
        h = np.diff(t_fine)
        a = np.exp(-h / bench.ir_lag)
        for i in range(1, T_fine.size):
            y[i] = a[i - 1] * y[i - 1] + (1 - a[i - 1]) * 0.5 * (T_fine[i] + T_fine[i - 1])
    else:
        y[:] = T_fine
    out = y[::every] + bench.ir_sigma * rng.standard_normal(y[::every].size)
    if bench.ir_resolution > 0:
        out = np.round(out / bench.ir_resolution) * bench.ir_resolution
    return out


def power_profile(steps: Sequence[tuple[float, float]], t: np.ndarray) -> np.ndarray:
    """Power [W] held at each time ``t`` for ``(duration, power)`` steps."""
    edges = np.cumsum([0.0] + [d for d, _ in steps])
    idx = np.clip(np.searchsorted(edges, t, side='right') - 1, 0, len(steps) - 1)
    return np.array([p for _, p in steps])[idx]


def held_power(steps: Sequence[tuple[float, float]], t: np.ndarray,
               fine: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Return the power as the bench applies it, at the samples ``t`` and on a finer grid.

    The power is set at each sample time (as a DAQ does) and held to the next; the finer grid
    has ``fine`` times as many points.
    """
    P = power_profile(steps, t)
    return P, np.append(np.repeat(P[:-1], fine), P[-1])


def thermal_truth(t: np.ndarray, power: np.ndarray, bench: BenchBundle) -> np.ndarray:
    """Exact ``dT`` [degC above ambient] for power held between the samples of ``t``."""
    dT = np.zeros_like(t)
    tau = bench.C_th / bench.lam
    for i in range(1, t.size):
        a = math.exp(-(t[i] - t[i - 1]) / tau)
        dT[i] = a * dT[i - 1] + (1 - a) * power[i - 1] / bench.lam
    return dT


def _grids(duration: float, bench: BenchBundle, fine: int = 5) -> tuple[np.ndarray, np.ndarray]:
    n = int(round(duration * bench.rate_hz))
    t = np.arange(n) / bench.rate_hz
    t_fine = np.arange((n - 1) * fine + 1) / (bench.rate_hz * fine)
    return t, t_fine


# --- the protocols -----------------------------------------------------------------------------

def run_thermal(bench: BenchBundle, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Power steps with fans: heating to about 49 degC above ambient and cooling in between."""
    fine = 5
    t, tf = _grids(sum(d for d, _ in THERMAL_STEPS), bench, fine)
    P, Pf = held_power(THERMAL_STEPS, t, fine)
    Tf = bench.T_amb + thermal_truth(tf, Pf, bench)
    return {'time_s': t, 'power_w': P, 'temperature_c': ir_reading(tf, Tf, fine, bench, rng),
            'ambient_c': bench.T_amb + bench.ambient_sigma * rng.standard_normal(t.size)}


def run_isometric(bench: BenchBundle, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """
    Run the isometric test: fixed length (``bench.isometric_strain``), power staircase.

    The power steps up and down; force and temperature are recorded.
    """
    fine = 5
    t, tf = _grids(sum(d for d, _ in ISOMETRIC_STEPS), bench, fine)
    P, Pf = held_power(ISOMETRIC_STEPS, t, fine)
    dTf = thermal_truth(tf, Pf, bench)
    x = bench.isometric_strain * bench.length
    F = bench.force(x, 0.0, dTf[::fine]) + bench.force_sigma * rng.standard_normal(t.size)
    return {'time_s': t, 'power_w': P,
            'temperature_c': ir_reading(tf, bench.T_amb + dTf, fine, bench, rng),
            'force_n': F, 'displacement_m': np.full(t.size, x)}


def _ramp_positions(rate: float, x_max: float, hold: float, h: float) -> np.ndarray:
    """Stage position for one ramp 0 -> x_max -> 0 at ``rate`` with ``hold`` s at each end."""
    up = np.arange(0.0, x_max / rate, h) * rate
    return np.concatenate([np.zeros(int(hold / h)), up, np.full(int(hold / h), x_max), up[::-1]])


def run_isothermal(bench: BenchBundle, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """
    Run the isothermal test: strain ramps 0-30 % at 0.2, 0.4 and 1 mm/s per held temperature.

    Each temperature is held within +-2 degC, with 30 s transitions at zero strain between the
    temperatures.
    """
    h = 1.0 / bench.rate_hz
    x_max = MAX_STRAIN * bench.length
    xs, Ts = [], []
    previous = None
    for level in ISOTHERMAL_LEVELS:
        T_level = bench.T_amb + level
        if previous is not None:
            n = int(30.0 / h)
            xs.append(np.zeros(n))
            Ts.append(np.linspace(previous, T_level, n))
        x = np.concatenate([_ramp_positions(r, x_max, 5.0, h) for r in ISOTHERMAL_RATES])
        xs.append(x)
        n = x.size
        tt = np.arange(n) * h
        ph = rng.uniform(0, 2 * math.pi, 2)
        var = bench.temperature_variation * (0.6 * np.sin(2 * math.pi * tt / 47.0 + ph[0])
                                             + 0.4 * np.sin(2 * math.pi * tt / 113.0 + ph[1]))
        Ts.append(T_level + var)
        previous = T_level
    x = np.concatenate(xs)
    T = np.concatenate(Ts)
    t = np.arange(x.size) * h
    xdot = np.gradient(x, h)
    F = bench.force(x, xdot, T - bench.T_amb) + bench.force_sigma * rng.standard_normal(t.size)
    T_ir = T + bench.ir_sigma * rng.standard_normal(t.size)
    if bench.ir_resolution > 0:
        T_ir = np.round(T_ir / bench.ir_resolution) * bench.ir_resolution
    x_read = x + bench.displacement_sigma * rng.standard_normal(t.size)
    return {'time_s': t, 'displacement_m': x_read, 'force_n': F, 'temperature_c': T_ir}


def run_dynamic(bench: BenchBundle, rng: np.random.Generator,
                load_steps: Sequence[tuple[float, float]] = ()) -> dict[str, np.ndarray]:
    """
    Run the dynamic test: the bundle lifts ``bench.load_kg`` under power steps.

    The motion is ``m xddot = m g - F(x, xdot, dT)`` from rest at the unheated equilibrium, one ODE
    solve per stretch of constant power and load (LSODA, which switches to a stiff method for the
    fast pole near -b/m), ``dT`` exact within each. ``load_steps`` ``(duration s, load kg)`` come
    first, unheated (a mass hung on or taken off at rest: the velocity carries over), then the
    power steps with ``bench.load_kg``.
    """
    fine = 5
    pre = sum(d for d, _ in load_steps)
    power_steps = (((pre, 0.0),) if pre else ()) + DYNAMIC_STEPS
    t, tf = _grids(sum(d for d, _ in power_steps), bench, fine)
    P, Pf = held_power(power_steps, t, fine)
    load_edges = np.cumsum([0.0] + [d for d, _ in load_steps])
    load = power_profile(tuple(load_steps) + ((math.inf, bench.load_kg),), t)
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq
    x_eq = brentq(lambda x: bench.force(x, 0.0, 0.0) - load[0] * GRAVITY, 0.0, 10.0)
    tau = bench.C_th / bench.lam
    changes = {int(i) for i in np.flatnonzero(np.diff(P)) + 1}
    changes |= {int(np.searchsorted(t, e - 1e-9)) for e in load_edges[1:]}
    starts = np.array(sorted({0, *changes} - {t.size}))
    stops = np.append(starts[1:], t.size - 1)
    state = np.array([x_eq, 0.0])
    dT0 = 0.0
    x = np.empty(t.size)
    x[0] = x_eq
    for i0, i1 in zip(starts, stops):
        t_start, dT_inf, m = t[i0], P[i0] / bench.lam, load[i0]

        def rhs(tt, s, dT0=dT0, t_start=t_start, dT_inf=dT_inf, m=m):
            dTt = dT_inf + (dT0 - dT_inf) * math.exp(-(tt - t_start) / tau)
            return [s[1], GRAVITY - bench.force(s[0], s[1], dTt) / m]

        sol = solve_ivp(rhs, (t_start, t[i1]), state, method='LSODA', t_eval=t[i0:i1 + 1],
                        rtol=1e-8, atol=[1e-11, 1e-9])
        x[i0:i1 + 1] = sol.y[0]
        state = sol.y[:, -1]
        dT0 = dT_inf + (dT0 - dT_inf) * math.exp(-(t[i1] - t_start) / tau)
    Tf = bench.T_amb + thermal_truth(tf, Pf, bench)
    return {'time_s': t, 'power_w': P, 'temperature_c': ir_reading(tf, Tf, fine, bench, rng),
            'displacement_m': x + bench.displacement_sigma * rng.standard_normal(t.size),
            'load_kg': load,
            'ambient_c': bench.T_amb + bench.ambient_sigma * rng.standard_normal(t.size)}


def run_dynamic_load(bench: BenchBundle, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """
    Run ``dynamic`` after load steps 1.9 <-> 0.5 kg (:data:`LOAD_STEPS`).

    The hanging load changes, as it does in a lab's dynamic test with weights.
    """
    return run_dynamic(bench, rng, LOAD_STEPS)


def run_joint(cfg: JointConfig) -> dict[str, np.ndarray]:
    """:class:`SimulatedRig` (truth plant + DAQ) under a duty sequence; angle from the encoder."""
    from ..control.model import max_duty
    from ..sim.rig import SimulatedRig
    rig = SimulatedRig(cfg)
    cal = Calibration(counts_per_rev=cfg.values['plant.encoder_counts_per_rev'])
    duty_max = max_duty(cfg.model)
    edges = np.cumsum([0.0] + [d for d, _, _ in JOINT_DUTIES])
    n = int(round(edges[-1] / rig.Ts))
    rows = np.empty((n, 6))
    for i in range(n):
        t, counts, T1, T2 = rig.frame()
        j = min(int(np.searchsorted(edges, t + 1e-9, side='right') - 1), len(JOINT_DUTIES) - 1)
        _, s1, s2 = JOINT_DUTIES[j]
        rig.apply((s1 * duty_max, s2 * duty_max))
        d1, d2 = rig.applied_duty
        rows[i] = (t, d1, d2, T1, T2, cal.angle(counts))
    names = ('time_s', 'duty_1', 'duty_2', 'temperature_1_c', 'temperature_2_c', 'theta_rad')
    return {name: rows[:, k] for k, name in enumerate(names)}


def write_csv(path: Path, columns: Mapping[str, np.ndarray]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    data = np.column_stack([columns[n] for n in names])
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in data:
            w.writerow([f'{v:.10g}' for v in row])
    return path


def characterize(cfg: JointConfig, tests: Sequence[str], out: Path, seed: int) -> dict[str, Any]:
    """
    Run ``tests`` on the bench of ``cfg`` and write ``<out>/<test>.csv``.

    Return the files and the truth they should identify.
    """
    bench = BenchBundle.from_config(cfg)
    files = {}
    for i, test in enumerate(tests):
        if test not in TESTS:
            raise ValueError(f'unknown test {test!r}; expected one of {", ".join(TESTS)} or all')
        rng = np.random.default_rng([seed, i])
        if test == 'joint':
            columns = run_joint(cfg.with_values(plant__seed=seed))
        else:
            columns = {'thermal': run_thermal, 'isometric': run_isometric,
                       'isothermal': run_isothermal,
                       'dynamic': run_dynamic, 'dynamic_load': run_dynamic_load}[test](bench, rng)
        files[test] = str(write_csv(out / f'{test}.csv', columns))
    from ..control.model import angle_gain
    truth = {**bench.truth(), 'k3': bench.k3, 'angle_gain': angle_gain(cfg.model),
             'tau_m': cfg.model.b / cfg.model.k, 'tau_th': cfg.model.C_th / cfg.model.lam,
             'nominal_joint': cfg.values['plant.nominal']}
    return {'files': files, 'truth': truth, 'seed': seed}
