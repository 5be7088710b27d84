"""
The arithmetic of one controller step up to the QP, compiled as one call.

:meth:`scp_ros.control.controller.JointController.step` hands it the sample and the state arrays
of its estimators; it runs, in the step's order, the temperature observer
(:func:`~scp_ros.control.temperature_observer.observe_pair`), the kappa fit
(:mod:`~scp_ros.control.kappa_estimator`), eq. 11 (:func:`~scp_ros.control.tde.tde_step`), the
sum target clipped to what the bundles can hold
(:func:`~scp_ros.control.sum_target.sum_target_into`,
:func:`~scp_ros.control.feasibility.sum_bounds`,
:func:`~scp_ros.control.feasibility.keep_headroom`), eq. 10 on the first move
(:func:`~scp_ros.control.feasibility.first_move_pair`) and the QP's data
(:func:`~scp_ros.control.mpc.qp_data`): each of those is the one implementation of its equation,
which the classes also call. What it found for the warnings comes back as floats; the warnings
themselves, the QP solve and the fallback stay in Python.
"""
from __future__ import annotations

import numpy as np

from .feasibility import first_move_pair, keep_headroom, sum_bounds
from .kappa_estimator import _fit_sample
from .mpc import qp_data
from .sum_target import sum_target_into
from .tde import BEYOND_BOUND, tde_step
from .temperature_observer import observe_pair
from ..compiled import compiled

# the step's settings, one float array (JointController._read_values fills it)
(T_AMB, KAPPA_MODEL, USE_TDE, KAPPA_ON, LOAD_AWARE, K_PAPER, M0, M1, G_SS, DT_MAX, HEADROOM, C_TH,
 LAM, TS, T_MAX, MARGIN, P_HW, TOLERANCE, DT_CEILING) = range(19)
N_SETTINGS = 19
# the flags of the answer's first entry
OBSERVER_RESTARTED, TDE_RESET = 1, 2


@compiled('UniTuple(float64, 10)(float64[::1], float64, float64, float64, float64, '
          'float64[::1], float64[::1], boolean, float64, float64, '
          'float64[:, ::1], float64[::1], boolean[::1], float64[::1], float64[::1], float64[::1], '
          'float64[::1], float64[::1], '
          'float64[::1], float64[::1], float64[:, ::1], float64[::1], float64[::1], float64[::1], '
          'float64[::1], '
          'boolean, float64, float64, float64[::1], float64[:, ::1], float64[::1], float64[::1], '
          'float64[::1], float64[:, ::1], float64[::1], float64[::1])')
def before_qp(c, theta, thetadot, T1, T2,
              obs_s, obs_c, obs_restart, p1, p2,
              AB, xu, has, alpha, bound, one_step, raw, d,
              ks, kk, k_sums, info0, info0_tiny, prior_term, params,
              by_stiffness, stiffness_term, T_s, theta_ref, targets, bu, bl, u_prev, M, z, fh):
    """
    Run the step up to the QP for the sample ``(theta, thetadot, T1, T2)`` [rad, rad/s, degC].

    Writes the TDE estimate ``d`` (held over the horizon), the sum target into ``targets`` (rows:
    at the kappa mapped with, at the model's, the least and largest the bundles hold, the clipped
    target [degC above ambient]), the first move's bounds into the stacked bounds ``bu``, ``bl``
    [W] (their first entries) and the QP's data (``fh``, the rows' right side after the moves in
    ``bu``). ``c``: the settings (the constants above), ``p1``, ``p2`` the powers held
    since the last sample (``obs_restart``: none), ``u_prev`` the input the QP's power-change
    term starts from [W]. Returns ``(flags, dT1, dT2, kappa, lo0, hi0,
    wanted0, held0, over1, over2)``: the restarts (:data:`OBSERVER_RESTARTED`, :data:`TDE_RESET`),
    the observed rises [degC], the kappa mapped with, the next sample's sum bounds, wanted and held
    sums [degC] and which bundle is at ``T_max - margin`` (1.0).
    """
    T_amb = c[T_AMB]
    rise1, rise2 = T1 - T_amb, T2 - T_amb
    flags = 0.0
    use_tde = c[USE_TDE] != 0.0
    d1, d2 = (d[2], d[3]) if use_tde else (0.0, 0.0)
    if observe_pair(obs_s, obs_c, rise1, rise2, p1, p2, d1, d2, obs_restart):
        flags += OBSERVER_RESTARTED
    dT1, dT2 = obs_s[0], obs_s[1]
    x = np.empty(4)
    x[0], x[1], x[2], x[3] = theta, thetadot, dT1, dT2
    fitted = _fit_sample(ks, kk, k_sums, info0, info0_tiny, prior_term, params, theta, rise1,
                         rise2)
    if tde_step(AB, xu, has, x, alpha, bound, one_step, raw, d) == BEYOND_BOUND:
        flags += TDE_RESET
    kappa = fitted if c[KAPPA_ON] != 0.0 else c[KAPPA_MODEL]
    s, s_model, lo, hi, sum_ref = targets[0], targets[1], targets[2], targets[3], targets[4]
    held_d = d if use_tde else np.zeros(4)
    # the sum target, clipped to what the bundles can hold at each previewed angle
    sum_target_into(theta_ref, by_stiffness, stiffness_term, c[K_PAPER], T_s, kappa,
                    c[KAPPA_MODEL], s, s_model)
    sum_bounds(theta_ref, c[LOAD_AWARE] != 0.0, held_d[0], held_d[1], c[M0], c[M1], c[G_SS],
               c[K_PAPER], c[DT_MAX], lo, hi)
    if kappa != c[KAPPA_MODEL]:
        keep_headroom(s, s_model, hi, c[HEADROOM])
    for i in range(sum_ref.shape[0]):
        sum_ref[i] = min(max(s[i], lo[i]), hi[i])
    # eq. 10 on the first move, at the observed temperatures
    lower1, lower2, upper1, upper2, over1, over2 = first_move_pair(
        c[C_TH], c[LAM], c[TS], T_amb, c[T_MAX], c[MARGIN], c[P_HW], c[TOLERANCE],
        T_amb + dT1, T_amb + dT2, T1, T2)
    bl[0], bl[1], bu[0], bu[1] = lower1, lower2, upper1, upper2
    qp_data(M, z, x, held_d, theta_ref, sum_ref, u_prev, c[DT_CEILING], fh,
            bu[2 * theta_ref.shape[0]:])     # the rows' right side: empty without the rows
    return flags, dT1, dT2, kappa, lo[0], hi[0], s[0], sum_ref[0], over1, over2
