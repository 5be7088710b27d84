"""
The paper's experiments offline, on exactly the graph's data path, one sample at a time.

Each sample goes through:

    frame = rig.frame()                      # plant_sim: DAQ frame of the true state
    sample = processor.process(frame)        # sensor_bridge: calibration + velocity estimate
    controller setpoints from the profile    # setpoint node: trajectory preview + T_s/stiffness
    result = controller.step(sample)         # mpc_controller
    duty = safety(result.duty)               # sensor_bridge safety layer (optional here)
    rig.apply(duty)                          # plant_sim: hold duty for one sample

``tde_ablation`` adds the paper's disturbance
(:func:`scp_ros.experiments.profiles.paper_disturbance`) to the plant state after each sample, in
the model's state units (rad, rad/s, degC, degC per sample), and runs with and without TDE.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import sys
from typing import Any, Callable

import numpy as np

from .metrics import compute_metrics, nearest_reachable_stiffness, RunLog
from .profiles import named_profile, paper_disturbance, Profile, StallingScalars
from ..config.loader import JointConfig
from ..control.controller import JointController
from ..hardware.bridge import SampleProcessor
from ..sim.rig import SimulatedRig

EXPERIMENTS = ('stiffness_hold', 'angle_steps', 'composite_sine', 'tde_ablation')


@dataclass
class RunResult:
    log: RunLog
    metrics: dict
    warnings: list[str]


class _ProfileSetpoints:
    """What the ``setpoint`` node would publish for a profile, applied to a controller."""

    def __init__(self, profile: Profile, controller: JointController, Ts: float,
                 scalars: bool | StallingScalars = False):
        self.profile = profile
        # the angle as one scalar per sample (setpoint --as-scalars), or from a stalling stream
        self.scalars = scalars
        self.controller = controller
        self.Ts = Ts
        self.n_preview = controller.N + 1
        self._last: tuple[str, float] | None = None

    def apply(self, t: float) -> str | None:
        p, c = self.profile, self.controller
        if isinstance(self.scalars, StallingScalars):
            for tag, value in self.scalars.deliver(t, float(p.angle(t))):
                c.set_angle(value, tag)
        elif self.scalars:
            c.set_angle(float(p.angle(t)), t)
        else:
            times = t + self.Ts * np.arange(self.n_preview)
            c.set_trajectory(times, np.asarray(p.angle(times), dtype=float), validate=False)
        if p.stiffness is not None:
            key = ('stiffness', float(p.stiffness(t)))
        elif p.temperature_offset is not None:
            key = ('T_s', float(p.temperature_offset(t)))
        else:
            return None
        if key == self._last:
            return None
        self._last = key
        if key[0] == 'stiffness':
            return c.set_stiffness(key[1])
        return c.set_temperature_offset(key[1])


def make_safety(config: JointConfig):
    """Return the bridge's safety layer if this tree has one (scp_ros.safety), else None."""
    try:
        from ..safety.layer import SafetyLayer  # noqa: PLC0415 - optional module of another issue
    except ImportError:
        return None
    return SafetyLayer(config.values)


def run_profile(config: JointConfig, profile: Profile, *, disturbance: Callable | None = None,
                safety: Any = None, duration: float | None = None, progress: bool = False,
                label: str | None = None, scalars: bool | StallingScalars = False
                ) -> RunResult:
    """
    Run ``profile`` in closed loop on the simulated rig (the graph's data path, see module doc).

    ``scalars``: the angle goes in as one scalar setpoint per sample instead of a preview (a
    :class:`StallingScalars`: as that stream delivers them).
    """
    rig = SimulatedRig(config)
    processor = SampleProcessor.from_values(config.values)
    controller = JointController(config.values)
    setpoints = _ProfileSetpoints(profile, controller, rig.Ts, scalars)
    m = controller.model
    length = profile.duration if duration is None else min(duration, profile.duration)
    n = int(round(length / rig.Ts))
    rows = np.full((n, 11), np.nan)
    kappa_log = np.full(n, np.nan)
    duty_log = np.zeros((n, 2))
    power_log = np.zeros((n, 2))
    warnings: list[str] = []
    name = label or profile.name
    for k in range(n):
        frame = rig.frame()
        truth = rig.ground_truth()
        t = float(frame[0])
        sample = processor.process(frame)
        w = setpoints.apply(t)
        if w:
            warnings.append(f't={t:.2f}s: {w}')
        res = controller.step(sample)
        warnings.extend(f't={t:.2f}s: {x}' for x in res.warnings)
        duty = res.duty
        if safety is not None:
            safety.observe(sample.T1, sample.T2, t, sample.theta)
            rejected = safety.command([float(duty[0]), float(duty[1])], t)
            if rejected:
                warnings.append(f't={t:.2f}s: safety rejected command: {rejected}')
            duty = np.asarray(safety.output(t), dtype=float)
            warnings.extend(f't={t:.2f}s: safety: {x}' for x in safety.pop_warnings())
        rig.apply(duty)
        if disturbance is not None:
            rig.plant.x = rig.plant.x + disturbance(t)
        rows[k] = [t, truth[1], res.theta_reference, truth[3], truth[4],
                   res.temperature_sum_target,
                   truth[5], res.stiffness_command, res.solve_time_s, 0, 0]
        duty_log[k] = duty
        kappa_log[k] = res.kappa
        power_log[k] = res.power
        if progress and (k + 1) % max(1, n // 10) == 0:
            print(f'  {name}: {100 * (k + 1) // n:3d}% (t = {t:.0f} s)', file=sys.stderr,
                  flush=True)
    windows = [(a, b) for a, b in profile.steady_windows() if a < length]
    windows = [(a, min(b, length)) for a, b in windows]
    # what the truth can hold nearest each command, within the controller's own ceiling
    reachable = nearest_reachable_stiffness(config.plant, rows[:, 2], rows[:, 7],
                                            m.T_max - controller.margin - m.T_amb)
    log = RunLog(t=rows[:, 0], theta=rows[:, 1], theta_ref=rows[:, 2], T1=rows[:, 3],
                 T2=rows[:, 4],
                 T_sum_target=rows[:, 5], stiffness=rows[:, 6], stiffness_cmd=rows[:, 7],
                 duty=duty_log, power=power_log, solve_time_s=rows[:, 8], name=name,
                 T_max=m.T_max, T_amb=m.T_amb, steady_windows=windows, solver=controller.solver,
                 tde=bool(config.values['mpc.tde']), seed=int(config.values['plant.seed']),
                 fallback_count=controller.fallback_count, kappa=kappa_log,
                 stiffness_reachable=reachable)
    return RunResult(log, compute_metrics(log), warnings)


def run_experiment(name: str, config: JointConfig, *, safety: bool = False,
                   duration: float | None = None, progress: bool = False,
                   scalars: bool | StallingScalars = False) -> dict:
    """
    Run one named experiment; return ``{'metrics': ..., 'runs': {label: RunResult}}``.

    ``scalars``: angle setpoints as scalars (see :func:`run_profile`).
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment '{name}'; one of {', '.join(EXPERIMENTS)}, all")
    profile = named_profile(name)

    def one(cfg: JointConfig, label: str, disturbance=None) -> RunResult:
        return run_profile(cfg, profile, disturbance=disturbance,
                           safety=make_safety(cfg) if safety else None,
                           duration=duration, progress=progress, label=label, scalars=scalars)

    if name != 'tde_ablation':
        r = one(config, name)
        return {'metrics': r.metrics, 'runs': {name: r}}
    with_tde = one(config.with_values(mpc__tde=True), 'tde_ablation', paper_disturbance)
    without = one(config.with_values(mpc__tde=False), 'tde_ablation_without_tde',
                  paper_disturbance)
    a, b = with_tde.metrics, without.metrics
    ratio = (b['max_abs_error_deg'] / a['max_abs_error_deg'] if a['max_abs_error_deg'] > 0
             else math.inf)
    rms_ratio = b['rms_error_deg'] / a['rms_error_deg'] if a['rms_error_deg'] > 0 else math.inf
    metrics = {'with_tde': a, 'without_tde': b, 'improvement_ratio': ratio,
               'improvement_ratio_kind': 'max_abs_error_deg without TDE / with TDE',
               'rms_improvement_ratio': rms_ratio,
               'disturbance': 'paper: d_k = 0.0005 (1 + 0.01 sin(2 pi 0.01 t)) [1 1 1 1] added to '
                              'the plant state [rad, rad/s, degC, degC] after every sample'}
    for key in ('seed', 'solver', 'duration_s'):
        metrics[key] = a[key]
    return {'metrics': metrics, 'runs': {'with_tde': with_tde, 'without_tde': without}}
