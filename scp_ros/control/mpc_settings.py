"""
The ``mpc.*`` parameters of the MPC (paper eq. 7-8) and its TDE / observer, and the solvers.

Apart from :mod:`scp_ros.control.mpc` so that reading a params file does not load the compiled
step (the schema and every node read these).
"""
from __future__ import annotations

from ..config.spec import Spec

SOLVERS = ('daqp', 'osqp_direct', 'qpsolvers_daqp', 'qpsolvers_osqp', 'quadprog', 'proxqp')

MPC = [
    Spec('mpc.N_p', int, 20, 'prediction horizon in samples (paper: 20)', '', 1, 500),
    Spec('mpc.solver', str, 'daqp', 'QP solver: daqp (direct API), osqp_direct (persistent '
         'osqp.OSQP, warm-started) or a qpsolvers backend', choices=SOLVERS),
    Spec('mpc.weight_theta', float, 1.0e7, 'weight on angle error over the horizon', '1/rad^2',
         0.0, 1e12, dynamic=True),
    Spec('mpc.weight_sum', float, 3.0, 'weight on temperature-sum error over the horizon',
         '1/degC^2', 0.0, 1e12, dynamic=True),
    Spec('mpc.weight_u', float, 1.0e-4, "weight on heating power (the paper's mu)", '1/W^2',
         0.0, 1e12, dynamic=True),
    Spec('mpc.weight_du', float, 1.0, 'weight on power changes between samples', '1/W^2',
         0.0, 1e12, dynamic=True),
    Spec('mpc.temperature_margin', float, 1.0, 'eq. 10 and the horizon rows use T_max minus this',
         'degC', 0.0, 100.0, dynamic=True),
    Spec('mpc.horizon_temperature_limit', bool, True, 'add predicted-temperature ceiling rows '
         'over the whole horizon (besides eq. 10 on the first move)', dynamic=True),
    Spec('mpc.tde', bool, True, 'time delay estimation (eq. 11) on or off', dynamic=True),
    Spec('mpc.tde_filter_alpha', float, 0.1, 'low-pass gain per sample on the mechanical TDE '
         "estimate (angle, velocity; 1 = the paper's raw estimate)", '', 1e-6, 1.0, dynamic=True),
    Spec('mpc.tde_filter_alpha_thermal', float, 0.05, 'low-pass gain per sample on the thermal '
         'TDE estimate (both temperatures; 1 = raw)', '', 1e-6, 1.0, dynamic=True),
    Spec('mpc.temperature_observer_gain', float, 0.1, 'gain of the model-based temperature '
         'observer on the IR readings (1 = use the readings as they are)', '', 1e-6, 1.0,
         dynamic=True),
    Spec('mpc.observer_reading_tolerance', float, 0.5, 'eq. 10 uses the observed temperature but '
         'never less than the reading minus this (about 3 sigma of the IR noise)', 'degC', 0.0,
         100.0, dynamic=True),
    Spec('mpc.load_aware_sum', bool, True, 'raise the temperature-sum target to the least sum '
         'that holds the previewed angle against the load the TDE estimates (else only the '
         'unloaded K|theta_d|)', dynamic=True),
    Spec('mpc.solver_tolerance', float, 1e-6, 'accepted constraint violation of a solution before '
         'it counts as inaccurate (in W)', 'W', 1e-12, 10.0, dynamic=True),
]
