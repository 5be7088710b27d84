"""
A simulated rig with an injectable IR sensor fault.

The truth plant of scp_ros.sim.rig with one reading replaced by a faulty one from an onset
time on. Used by the safety layer's property
test and by the wall-clock test rig process (test/fault_rig_node.py).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
import math
import random

from scp_ros.config.loader import load_config
from scp_ros.layouts import DeviceSample, GroundTruth
from scp_ros.sim.rig import SimulatedRig

KINDS = ('none', 'stuck', 'frozen', 'scaled', 'lagged', 'falling')


@dataclass(frozen=True)
class SensorFault:
    """
    A fault ``kind`` on sensor ``bundle`` (1 or 2) from ``onset`` s on, with ``value``.

    stuck: the reading [degC]; frozen: the noise sigma [degC] the held reading keeps (0: none);
    scaled: gain on the rise above ambient; lagged: first-order lag [s] of the reading behind
    the true temperature (the sensor's own noise stays); falling: rate [degC/s] subtracted from
    the reading; none: unused.
    """

    kind: str = 'none'
    bundle: int = 2
    onset: float = 0.0
    value: float = 0.0


class FaultySensor:
    """Turns the healthy reading into the faulty one, sample by sample."""

    def __init__(self, fault: SensorFault, T_amb: float, Ts: float, noise: float, seed: int = 0):
        if fault.kind not in KINDS:
            raise ValueError(f'unknown sensor fault {fault.kind!r}; one of {", ".join(KINDS)}')
        self.fault = fault
        self.T_amb = T_amb
        self.Ts = Ts
        self.noise = noise
        self.rng = random.Random(seed)
        self.held: float | None = None

    def read(self, t: float, y: float, T_true: float) -> float:
        """Return the reading at ``t`` [s] for the healthy ``y`` and the true ``T_true`` [degC]."""
        f = self.fault
        if f.kind == 'none' or t < f.onset:
            return y
        if f.kind == 'stuck':
            return f.value
        if f.kind == 'frozen':
            if self.held is None:
                self.held = y
            return self.held + (f.value * self.rng.gauss(0.0, 1.0) if f.value else 0.0)
        if f.kind == 'scaled':
            return self.T_amb + f.value * (y - self.T_amb)
        if f.kind == 'lagged':
            if self.held is None:
                self.held = T_true
            self.held += (1.0 - math.exp(-self.Ts / f.value)) * (T_true - self.held)
            return self.held + self.noise * self.rng.gauss(0.0, 1.0)
        return y - f.value * (t - f.onset)   # falling


def truth_config(scale: dict[str, float] | None = None, mismatch: dict[str, float] | None = None,
                 noise: float = 0.15, seed: int = 0, lag: float | None = None):
    """
    Return the default config with the truth plant's factors replaced (model.* untouched).

    ``lag`` [s]: the healthy IR sensors' first-order lag (None: the params file's).
    """
    over = {'plant.seed': seed, 'plant.ir.noise_sigma_c': noise}
    if lag is not None:
        over['plant.ir.lag_s'] = lag
    for p, x in (scale or {}).items():
        over[f'plant.scale.{p}'] = x
    for p in ('C_th', 'lambda', 'R', 'c'):
        over[f'plant.mismatch.{p}'] = (mismatch or {}).get(p, 1.0)
    return load_config(overrides=over)


class FaultRig:
    """
    SimulatedRig whose frame carries the faulty reading.

    ``true_max`` tracks the hottest true bundle temperature.
    """

    def __init__(self, config, fault: SensorFault = SensorFault()):
        self.rig = SimulatedRig(config)
        v = config.values
        self.sensor = FaultySensor(fault, v['model.T_amb'], self.rig.Ts,
                                   v['plant.ir.noise_sigma_c'], v['plant.seed'])
        self.bundle = fault.bundle
        self.true_max = -math.inf

    def frame(self) -> list[float]:
        f = DeviceSample.from_array(self.rig.frame())
        truth = GroundTruth.from_array(self.rig.ground_truth())
        ir = f'ir_{self.bundle}'
        T = (truth.T1, truth.T2)[self.bundle - 1]
        f = replace(f, **{ir: self.sensor.read(f.t, getattr(f, ir), T)})
        self.true_max = max(self.true_max, truth.T1, truth.T2)
        return f.to_array()

    def apply(self, duty) -> None:
        self.rig.apply(duty)
        truth = GroundTruth.from_array(self.rig.ground_truth())
        self.true_max = max(self.true_max, truth.T1, truth.T2)
