"""
Sensor and actuator models of the emulated DAQ: encoder, IR thermometers and the PWM stage.

The calibration that turns raw readings back into SI values is the bridge's
(:mod:`scp_ros.hardware.calibration`). A DAQ frame is ``[t_s, encoder_counts, ir_1_degC,
ir_2_degC]`` as on ``device/sample``.
"""
from __future__ import annotations

import math

import numpy as np

from .plant_params import PlantParams
from ..layouts import DeviceSample


def quantise_duty(duty, bits: int) -> np.ndarray:
    """
    Duty clipped to [0, 1] and rounded to ``bits`` of PWM resolution (0 bits: unquantised).

    Per element in plain floats: it runs every sample on two duties.
    """
    d = [min(max(float(x), 0.0), 1.0) for x in duty]
    if bits > 0:
        levels = (1 << bits) - 1
        d = [round(x * levels) / levels for x in d]
    return np.array(d)


def encoder_counts(theta: float, counts_per_rev: int, quantise: bool = True) -> float:
    """Incremental encoder reading for ``theta`` [rad] (zero at theta = 0)."""
    counts = theta * counts_per_rev / (2.0 * math.pi)
    return float(math.floor(counts + 0.5)) if quantise else counts


class IRSensor:
    """IR thermometer: first-order lag, white noise and finite resolution; absolute degC."""

    def __init__(self, lag_s: float, noise_sigma: float, resolution: float,
                 rng: np.random.Generator, T_init: float):
        self.lag_s = lag_s
        self.noise_sigma = noise_sigma
        self.resolution = resolution
        self.rng = rng
        self.filtered = T_init

    def read(self, T_true: float, dt: float) -> float:
        """Advance the lag by ``dt`` s towards ``T_true`` and return the reading [degC]."""
        if self.lag_s > 0.0:
            self.filtered += (1.0 - math.exp(-dt / self.lag_s)) * (T_true - self.filtered)
        else:
            self.filtered = T_true
        value = self.filtered
        if self.noise_sigma > 0.0:
            value += self.noise_sigma * self.rng.standard_normal()
        if self.resolution > 0.0:
            value = round(value / self.resolution) * self.resolution
        return value


class EmulatedDAQ:
    """What the rig's DAQ would report for a truth plant: encoder counts and two IR readings."""

    def __init__(self, p: PlantParams, Ts: float):
        self.p = p
        self.Ts = Ts
        self.rng = np.random.default_rng(p.seed)
        self.ir = [IRSensor(p.ir_lag_s, p.ir_noise_sigma_c, p.ir_resolution_c, self.rng, p.T_amb)
                   for _ in range(2)]

    def frame(
        self, t: float, theta: float, T1: float, T2: float, first: bool = False
    ) -> list[float]:
        """Return the ``device/sample`` frame of the true state at time ``t`` (DeviceSample)."""
        dt = 0.0 if first else self.Ts
        counts = encoder_counts(theta, self.p.encoder_counts_per_rev, quantise=not self.p.nominal)
        return DeviceSample(t=t, encoder_counts=counts, ir_1=self.ir[0].read(T1, dt),
                            ir_2=self.ir[1].read(T2, dt)).to_array()

    def actuate(self, duty) -> np.ndarray:
        """Duties the power stage really applies (PWM resolution)."""
        return quantise_duty(duty, self.p.pwm_bits)
