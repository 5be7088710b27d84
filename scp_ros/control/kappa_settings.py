"""
The ``mpc.kappa_*`` parameters of the online kappa estimate and their values as one object.

Apart from :mod:`scp_ros.control.kappa_estimator` so that reading a params file does not load
the compiled fit (the schema and every node read these).
"""
from __future__ import annotations

from dataclasses import dataclass

from ..config.spec import POSITIVE, Spec

KAPPA = [
    Spec('mpc.kappa_estimation', bool, True, 'estimate the stiffening kappa online and map the '
         'stiffness (or the T_s stiffness it stands for) to the temperature sum with the estimate',
         dynamic=True),
    Spec('mpc.kappa_min', float, 0.3, 'smallest kappa the estimate may take (physical range); '
         'positive: the stiffness map divides by it', 'N/(m degC)', POSITIVE, 1e4),
    Spec('mpc.kappa_max', float, 15.0, 'largest kappa the estimate may take (physical range)',
         'N/(m degC)', POSITIVE, 1e4),
    Spec('mpc.kappa_memory', float, 600.0, "time constant of the fit's exponential forgetting",
         's', 1.0, 1e6),
    Spec('mpc.kappa_filter', float, 2.0, "time constant of the low-pass on the fit's data",
         's', 0.01, 1e3),
    Spec('mpc.kappa_sensor_lag', float, 0.1, 'first-order lag of the temperature readings that '
         'the fit undoes (inverse of the sampled lag); during fast heating a lag shows as a '
         'torque',
         's', 0.0, 10.0),
    Spec('mpc.kappa_prior_std', float, 3.0, 'prior standard deviation of kappa around '
         'model.kappa (above mpc.kappa_max_std: without data the estimate is frozen)',
         'N/(m degC)', POSITIVE, 1e4),
    Spec('mpc.kappa_mismatch_std', float, 0.05, "prior standard deviation of the bundles' "
         'force-per-degC c, relative to model.c (both their difference and their mean)', '',
         POSITIVE, 10.0),
    Spec('mpc.kappa_damping_std', float, 0.3, 'prior standard deviation of the damping b '
         'relative to model.b: its error is fitted with kappa from the samples where the joint '
         'moves, so a wrong model.b is not taken for stiffening (0: model.b taken as exact)', '',
         0.0, 10.0),
    Spec('mpc.kappa_max_std', float, 1.5, 'posterior standard deviation above which the data do '
         'not excite the estimate: it is frozen', 'N/(m degC)', POSITIVE, 1e4),
    Spec('mpc.kappa_rate_limit', float, 0.5, 'fastest change of the kappa the map uses',
         'N/(m degC s)', POSITIVE, 1e4),
    Spec('mpc.kappa_sum_headroom', float, 20.0, 'temperature sum the estimate may not take from '
         "the most the bundles can hold at the previewed angle (the angle loop's room to move: "
         "a bundle cools in tens of seconds); it never lowers the model's own target", 'degC',
         0.0, 1e3, dynamic=True),
]


@dataclass(frozen=True)
class KappaSettings:
    """The ``mpc.kappa_*`` values (see :data:`KAPPA` for meaning and units)."""

    enabled: bool
    kappa_min: float
    kappa_max: float
    memory_s: float
    filter_s: float
    sensor_lag: float
    prior_std: float
    mismatch_std: float
    damping_std: float
    max_std: float
    rate_limit: float

    @classmethod
    def from_values(cls, v) -> 'KappaSettings':
        s = cls(bool(v['mpc.kappa_estimation']), float(v['mpc.kappa_min']),
                float(v['mpc.kappa_max']),
                float(v['mpc.kappa_memory']), float(v['mpc.kappa_filter']),
                float(v['mpc.kappa_sensor_lag']), float(v['mpc.kappa_prior_std']),
                float(v['mpc.kappa_mismatch_std']), float(v['mpc.kappa_damping_std']),
                float(v['mpc.kappa_max_std']), float(v['mpc.kappa_rate_limit']))
        if not s.kappa_min < s.kappa_max:
            raise ValueError(f'mpc.kappa_min ({s.kappa_min:g}) must be below mpc.kappa_max '
                             f'({s.kappa_max:g})')
        return s
