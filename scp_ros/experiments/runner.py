"""
The paper's experiments offline, on exactly the graph's data path, one sample at a time.

Each sample goes through:

    frame = rig.frame()                      # plant_sim: DAQ frame of the true state
    sample = processor.process(frame)        # sensor_bridge: calibration + velocity estimate
    (the profile as trajectory + schedule)   # setpoint node, once (scalars: one per sample)
    result = controller.step(sample)         # mpc_controller: its reference windows the profile
    duty = safety(result.duty)               # sensor_bridge: the same SafetyLayer
    rig.apply(duty)                          # plant_sim: hold duty for one sample

``tde_ablation`` adds the paper's disturbance
(:func:`scp_ros.experiments.profiles.paper_disturbance`) to the plant state after each sample, in
the model's state units (rad, rad/s, degC, degC per sample), and runs with and without TDE.
"""
from __future__ import annotations

from dataclasses import dataclass
import sys
from typing import Callable

import numpy as np

from .metrics import compute_metrics, RunLog, tde_ablation_metrics
from .profiles import named_profile, paper_disturbance, Profile, StallingScalars
from ..config.loader import JointConfig
from ..control.controller import JointController
from ..control.controller_state import step_state
from ..hardware.bridge import SampleProcessor
from ..layouts import Schedule
from ..safety.layer import SafetyLayer
from ..sim.rig import SimulatedRig

EXPERIMENTS = ('stiffness_hold', 'angle_steps', 'composite_sine', 'tde_ablation')


@dataclass
class RunResult:
    log: RunLog
    metrics: dict
    warnings: list[str]


class ProfileSetpoints:
    """
    What the ``setpoint`` node publishes for a profile, handed to a controller.

    The profile on the sample grid over ``length`` s and one horizon more, as the node's
    ``setpoint/trajectory`` carries it: the angle as a trajectory and T_s / stiffness as a
    schedule. With ``scalars`` (``setpoint --as-scalars``) the angle goes in as one scalar setpoint
    per sample instead (:meth:`apply`), or as a :class:`StallingScalars` stream delivers them;
    the schedule stays.
    """

    def __init__(self, profile: Profile, controller: JointController, Ts: float, length: float,
                 scalars: bool | StallingScalars = False):
        self.profile = profile
        self.controller = controller
        self.scalars = scalars
        times = Ts * np.arange(int(round(length / Ts)) + controller.N + 1)
        kind = ('stiffness' if profile.stiffness is not None else
                'temperature_offset' if profile.temperature_offset is not None else None)
        schedule = None if kind is None else Schedule(kind, times, getattr(profile, kind)(times))
        if scalars:
            if schedule is not None:
                controller.set_schedule(schedule)
        else:
            controller.set_trajectory(times, profile.angle(times), schedule)

    def apply(self, t: float) -> None:
        """Give the controller the setpoints of the sample at ``t`` [s] (scalars only)."""
        if isinstance(self.scalars, StallingScalars):
            for tag, value in self.scalars.deliver(t, float(self.profile.angle(t))):
                self.controller.set_angle(value, tag)
        elif self.scalars:
            self.controller.set_angle(float(self.profile.angle(t)), t)


def run_profile(config: JointConfig, profile: Profile, *, disturbance: Callable | None = None,
                duration: float | None = None, progress: bool = False, label: str | None = None,
                scalars: bool | StallingScalars = False) -> RunResult:
    """
    Run ``profile`` in closed loop on the simulated rig (the graph's data path, see module doc).

    ``scalars``: the angle goes in as one scalar setpoint per sample instead of a preview (a
    :class:`StallingScalars`: as that stream delivers them).
    """
    rig = SimulatedRig(config)
    processor = SampleProcessor.from_values(config.values)
    controller = JointController(config.values)
    safety = SafetyLayer(config.values)
    length = profile.duration if duration is None else min(duration, profile.duration)
    setpoints = ProfileSetpoints(profile, controller, rig.Ts, length, scalars)
    n = int(round(length / rig.Ts))
    truth_rows, state_rows = [], []   # sim/ground_truth and controller/state, one per sample
    duty_log = np.zeros((n, 2))
    warnings: list[str] = []
    name = label or profile.name
    for k in range(n):
        truth = rig.ground_truth()
        sample = processor.process(rig.frame())
        t = sample.t
        setpoints.apply(t)
        res = controller.step(sample)
        warnings.extend(f't={t:.2f}s: {x}' for x in res.warnings)
        safety.observe(sample.T1, sample.T2, t, sample.theta)
        rejected = safety.command([float(res.duty[0]), float(res.duty[1])], t)
        if rejected:
            warnings.append(f't={t:.2f}s: safety rejected command: {rejected}')
        duty = np.asarray(safety.output(t), dtype=float)
        warnings.extend(f't={t:.2f}s: safety: {x}' for x in safety.pop_warnings())
        rig.apply(duty)
        if disturbance is not None:
            rig.plant.x = rig.plant.x + disturbance(t)
        truth_rows.append(truth)
        state_rows.append(step_state(t, res, controller).to_array())
        duty_log[k] = duty
        if progress and (k + 1) % max(1, n // 10) == 0:
            print(f'  {name}: {100 * (k + 1) // n:3d}% (t = {t:.0f} s)', file=sys.stderr,
                  flush=True)
    log = RunLog.from_rows(truth_rows, state_rows, config.values, name=name, profile=profile,
                           duty=duty_log, plant=config.plant)
    return RunResult(log, compute_metrics(log), warnings)


def run_experiment(name: str, config: JointConfig, *, duration: float | None = None,
                   progress: bool = False, scalars: bool | StallingScalars = False) -> dict:
    """
    Run one named experiment; return ``{'metrics': ..., 'runs': {label: RunResult}}``.

    ``scalars``: angle setpoints as scalars (see :func:`run_profile`).
    """
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment '{name}'; one of {', '.join(EXPERIMENTS)}, all")
    profile = named_profile(name)

    def one(cfg: JointConfig, label: str, disturbance=None) -> RunResult:
        return run_profile(cfg, profile, disturbance=disturbance, duration=duration,
                           progress=progress, label=label, scalars=scalars)

    if name != 'tde_ablation':
        r = one(config, name)
        return {'metrics': r.metrics, 'runs': {name: r}}
    with_tde = one(config.with_values(mpc__tde=True), 'tde_ablation', paper_disturbance)
    without = one(config.with_values(mpc__tde=False), 'tde_ablation_without_tde',
                  paper_disturbance)
    return {'metrics': tde_ablation_metrics(with_tde.metrics, without.metrics),
            'runs': {'with_tde': with_tde, 'without_tde': without}}
