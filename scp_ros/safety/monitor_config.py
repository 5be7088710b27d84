"""What the plausibility monitor assumes about a healthy rig (built from ``safety.*``)."""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Mapping


@dataclass(frozen=True)
class MonitorConfig:
    """Everything the monitor assumes (the safety layer builds it from ``safety.*``)."""

    Ts: float                  # s, sample period
    C_th: float                # J/degC
    lam: float                 # W/degC
    T_amb: float               # degC
    T_amb_tolerance: float     # degC, how well the ambient is known
    tolerance: float           # relative, on C_th, lambda and R
    convection_beta: float     # 1/degC, extra cooling allowed on top of lambda (1 + tol)
    noise: float               # degC, IR noise sigma bound
    noise_k: float             # allowance in sigmas
    lag_max: float             # s, the slowest lag a healthy sensor has
    sensor_lag: float          # s, the lag the bound corrects the anchor reading for
    window: float              # s, oldest envelope anchor
    anchor_spacing: float      # s between envelope anchors
    stuck_samples: int
    stuck_band: float          # degC
    idle_band: float           # degC
    bound_samples: int
    ceiling_window: float      # s, the identified ceiling holds from anchors this young
    # mechanical model for the angle check
    c: float
    k: float
    r: float
    kappa: float
    mech_tau: float            # s, b/k: theta follows the temperature difference with this lag
    mech_tolerance: float      # relative, on c, k and kappa
    bundle_mismatch: float     # relative, c of one bundle against the other
    angle_tolerance: float     # rad
    angle_window: float        # s
    twin_tolerance: float      # relative: two bundles under the same power rise alike
    twin_min_rise: float       # degC: the twin check compares rises from this size on

    @classmethod
    def from_values(cls, v: Mapping[str, Any]) -> 'MonitorConfig':
        return cls(
            Ts=1.0 / v['sample_rate'], C_th=v['safety.C_th'], lam=v['safety.lambda'],
            T_amb=v['safety.T_amb'], T_amb_tolerance=v['safety.T_amb_tolerance'],
            tolerance=v['safety.model_tolerance'],
            convection_beta=v['safety.convection_beta'], noise=v['safety.ir_noise'],
            noise_k=v['safety.noise_k'], lag_max=v['safety.sensor_lag_max'],
            sensor_lag=v['safety.sensor_lag'],
            window=v['safety.envelope_window'], anchor_spacing=v['safety.anchor_spacing'],
            stuck_samples=v['safety.stuck_samples'], stuck_band=v['safety.stuck_band'],
            idle_band=v['safety.idle_band'], bound_samples=v['safety.bound_samples'],
            ceiling_window=v['safety.ceiling_window'],
            c=v['model.c'], k=v['model.k'], r=v['model.r'], kappa=v['model.kappa'],
            mech_tau=v['model.b'] / v['model.k'], mech_tolerance=v['safety.angle_gain_tolerance'],
            bundle_mismatch=v['safety.bundle_mismatch'],
            angle_tolerance=math.radians(v['safety.angle_tolerance']),
            angle_window=v['safety.angle_window'], twin_tolerance=v['safety.twin_tolerance'],
            twin_min_rise=v['safety.twin_min_rise'])
