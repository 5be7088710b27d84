"""
The simulator's truth parameters: factors on the nominal model plus what the model leaves out.

``plant.*`` in the params file; :class:`PlantParams` is the typed view the truth plant and the
DAQ models are built from.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import Any, Mapping

from ..config.spec import defaults_of, flag, integer, POSITIVE, real
from ..control.model import MODEL, ModelParams
from ..units import GRAVITY

# Simulator's truth model: factors on the nominal model plus the effects the model leaves out.
PLANT = [
    flag('plant.nominal', False, 'truth plant equals the linear model: every mismatch, load and '
         'sensor imperfection off (for tests)'),
    integer('plant.seed', 0, 0, 2**31 - 1, 'seed of every random source of the simulator'),
    real('plant.kappa', 3.0, 'N/(m degC)', -1e4, 1e4, 'true change of bundle stiffness per degC'),
    real('plant.x0', 0.010, 'm', 0.0, 10.0, 'pretension elongation of each bundle at theta = 0'),
    *[real(f'plant.scale.{p}', 1.0, '', POSITIVE, 100.0,
           f'truth/model factor on {p} (both bundles)')
      for p in ('R', 'C_th', 'lambda', 'b', 'k', 'c', 'J')],
    real('plant.mismatch.C_th', 1.08, '', POSITIVE, 100.0, 'extra factor on C_th of bundle 2'),
    real('plant.mismatch.lambda', 0.90, '', POSITIVE, 100.0, 'extra factor on lambda of bundle 2'),
    real('plant.mismatch.R', 1.05, '', POSITIVE, 100.0, 'extra factor on R of bundle 2'),
    real('plant.mismatch.c', 0.93, '', POSITIVE, 100.0, 'extra factor on c of bundle 2'),
    real('plant.gravity.tip_mass', 0.010, 'kg', 0.0, 100.0, 'point mass at the arm tip'),
    real('plant.gravity.arm_mass', 0.005, 'kg', 0.0, 100.0, 'mass of the uniform arm'),
    real('plant.gravity.arm_length', 0.1, 'm', 0.0, 100.0, 'arm length (theta = 0 is horizontal)'),
    real('plant.convection_beta', 0.002, '1/degC', 0.0, 1.0,
         'convection rises as lambda (1 + beta dT)'),
    integer('plant.encoder_counts_per_rev', 2048, 1, 2**30, 'encoder resolution'),
    real('plant.ir.lag_s', 0.10, 's', 0.0, 100.0, 'first-order lag of the IR temperature sensors'),
    real('plant.ir.noise_sigma_c', 0.15, 'degC', 0.0, 100.0, 'white noise on IR readings'),
    real('plant.ir.resolution_c', 0.02, 'degC', 0.0, 100.0, 'IR reading resolution (0: none)'),
    integer('plant.pwm_bits', 10, 0, 32, 'PWM resolution in bits (0: no quantisation)'),
    real('plant.theta_init', 0.0, 'rad', -math.pi, math.pi, 'initial joint angle'),
]


@dataclass(frozen=True)
class BundleTruth:
    """True parameters of one bundle in the simulator."""

    R: float
    C_th: float
    lam: float
    b: float
    k0: float
    c: float


@dataclass(frozen=True)
class PlantParams:
    """The simulator's truth: per-bundle parameters, load, convection and sensor models."""

    bundles: tuple[BundleTruth, BundleTruth]
    J: float
    r: float
    kappa: float
    x0: float
    gravity_torque: float  # N m at theta = 0 (times cos theta); negative pulls theta down
    convection_beta: float
    T_amb: float
    V_supply: float
    encoder_counts_per_rev: int
    ir_lag_s: float
    ir_noise_sigma_c: float
    ir_resolution_c: float
    pwm_bits: int
    seed: int
    nominal: bool
    theta_init: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any],
                    model: ModelParams | None = None) -> 'PlantParams':
        v = {**defaults_of(MODEL + PLANT), **values}
        m = model or ModelParams.from_values(v)
        nominal = v['plant.nominal']
        s = {p: (1.0 if nominal else v[f'plant.scale.{p}'])
             for p in ('R', 'C_th', 'lambda', 'b', 'k', 'c', 'J')}
        mm = {p: (1.0 if nominal else v[f'plant.mismatch.{p}'])
              for p in ('C_th', 'lambda', 'R', 'c')}
        b1 = BundleTruth(R=m.R * s['R'], C_th=m.C_th * s['C_th'], lam=m.lam * s['lambda'],
                         b=m.b * s['b'], k0=m.k * s['k'], c=m.c * s['c'])
        b2 = dataclasses.replace(b1, R=b1.R * mm['R'], C_th=b1.C_th * mm['C_th'],
                                 lam=b1.lam * mm['lambda'], c=b1.c * mm['c'])
        L = v['plant.gravity.arm_length']
        gravity = -GRAVITY * L * (v['plant.gravity.tip_mass'] + 0.5 * v['plant.gravity.arm_mass'])
        return cls(
            bundles=(b1, b2), J=m.J * s['J'], r=m.r,
            kappa=0.0 if nominal else v['plant.kappa'], x0=v['plant.x0'],
            gravity_torque=0.0 if nominal else gravity,
            convection_beta=0.0 if nominal else v['plant.convection_beta'],
            T_amb=m.T_amb, V_supply=m.V_supply,
            encoder_counts_per_rev=v['plant.encoder_counts_per_rev'],
            ir_lag_s=0.0 if nominal else v['plant.ir.lag_s'],
            ir_noise_sigma_c=0.0 if nominal else v['plant.ir.noise_sigma_c'],
            ir_resolution_c=0.0 if nominal else v['plant.ir.resolution_c'],
            pwm_bits=0 if nominal else v['plant.pwm_bits'],
            seed=v['plant.seed'], nominal=nominal, theta_init=v['plant.theta_init'],
        )
