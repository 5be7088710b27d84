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
themselves and the fallback stay in Python. With DAQP's C route
(:mod:`~scp_ros.control.daqp_direct`) :func:`step_direct` runs the rest too: the solve, its
check (:func:`~scp_ros.control.mpc.violation`, :func:`~scp_ros.control.mpc.refusal`) and the
first move (:func:`take_plan`), so a step is one compiled call; with any other backend the solve
is the backend's Python and :func:`take_plan` follows it.
"""
from __future__ import annotations

import math

from numba import types
from numba.experimental import structref
import numpy as np

from . import model as mdl
from .daqp_direct import solve_bound, SOLVE_TIME_WORD
from .feasibility import first_move_pair, keep_headroom, sum_bounds
from .kappa_estimator import _fit_sample, _STD
from .mpc import qp_data, refusal, violation
from .sum_target import stiffness_command_at, sum_target_into
from .tde import BEYOND_BOUND, record_input, tde_step
from .temperature_observer import observe_pair
from ..compiled import compiled, entry_point

# the step's settings, one float array (JointController._read_values fills it)
(T_AMB, KAPPA_MODEL, USE_TDE, KAPPA_ON, LOAD_AWARE, K_PAPER, M0, M1, G_SS, DT_MAX, HEADROOM, C_TH,
 LAM, TS, T_MAX, MARGIN, P_HW, TOLERANCE, DT_CEILING, V_SUPPLY, R_BUNDLE, SOLVER_TOLERANCE,
 R_PULLEY, K_SPRING) = range(24)
N_SETTINGS = 24
# the input held since the last sample: powers [W] and 1.0 when they were given (the observer's)
HELD_P1, HELD_P2, HELD_GIVEN = range(3)

_power_of_duty = compiled('float64(float64, float64, float64)')(mdl.power_of_duty)
_duty_of_power = compiled('float64(float64, float64, float64)')(mdl.duty_of_power)
# the flags of the answer's first entry
OBSERVER_RESTARTED, TDE_RESET = 1, 2
# what a step found, one float array: before_qp's answer, then the solve's (step_direct)
(FLAGS, DT1, DT2, KAPPA, LO0, HI0, WANTED0, HELD0, OVER1, OVER2, EXIT_FLAG, REFUSED,
 VIOLATION) = range(13)
N_FOUND = 13
# what needs the controller's Python after a step (attention()'s bits): restarts, an angle out
# of reach, the sum target clipped, a bundle at T_max - margin, no accepted solution
ESTIMATORS, ANGLE, CLIPPED, HOT, FAILED = 1, 2, 4, 8, 16


@compiled('UniTuple(float64, 10)(float64[::1], float64, float64, float64, float64, '
          'float64[::1], float64[::1], float64[::1], '
          'float64[:, ::1], float64[::1], boolean[::1], float64[::1], float64[::1], float64[::1], '
          'float64[::1], float64[::1], '
          'float64[::1], float64[::1], float64[:, ::1], float64[::1], float64[::1], float64[::1], '
          'float64[::1], '
          'boolean, float64, float64, float64[::1], float64[:, ::1], float64[::1], float64[::1], '
          'float64[::1], float64[:, ::1], float64[::1], float64[::1])')
def before_qp(c, theta, thetadot, T1, T2,
              obs_s, obs_c, held,
              AB, xu, has, alpha, bound, one_step, raw, d,
              ks, kk, k_sums, info0, info0_tiny, prior_term, params,
              by_stiffness, stiffness_term, T_s, theta_ref, targets, bu, bl, u_prev, M, z, fh):
    """
    Run the step up to the QP for the sample ``(theta, thetadot, T1, T2)`` [rad, rad/s, degC].

    Writes the TDE estimate ``d`` (held over the horizon), the sum target into ``targets`` (rows:
    at the kappa mapped with, at the model's, the least and largest the bundles hold, the clipped
    target [degC above ambient]), the first move's bounds into the stacked bounds ``bu``, ``bl``
    [W] (their first entries) and the QP's data (``fh``, the rows' right side after the moves in
    ``bu``). ``c``: the settings (the constants above), ``held`` the input held since the last
    sample (:data:`HELD_P1` ...), ``u_prev`` the input the QP's power-change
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
    if observe_pair(obs_s, obs_c, rise1, rise2, held[HELD_P1], held[HELD_P2], d1, d2,
                    held[HELD_GIVEN] == 0.0):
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


@compiled('void(float64[::1], float64[::1], float64[::1], float64[::1])')
def clip_into(u, lb, ub, plan):
    """Write ``u`` clipped to ``[lb, ub]`` (a bound where they tie) into ``plan``."""
    for i in range(u.shape[0]):
        plan[i] = min(max(u[i], lb[i]), ub[i])


@compiled('UniTuple(float64, 4)(float64[::1], float64[::1], float64[::1], float64[::1], '
          'boolean[::1], float64[::1])')
def take_plan(c, plan, u_prev, xu, has, held):
    """
    Apply the plan's first move: duties in [0, 1] and the powers they really give [W].

    The powers become the QP's previous input ``u_prev``, the TDE's recorded input (``xu``,
    ``has``) and the observer's held input ``held``. Returns ``(duty1, duty2, power1, power2)``.
    """
    V, R = c[V_SUPPLY], c[R_BUNDLE]
    duty1 = min(1.0, max(0.0, _duty_of_power(plan[0], V, R)))
    duty2 = min(1.0, max(0.0, _duty_of_power(plan[1], V, R)))
    power1, power2 = _power_of_duty(duty1, V, R), _power_of_duty(duty2, V, R)
    u_prev[0], u_prev[1] = power1, power2
    record_input(xu, has, power1, power2)
    held[HELD_P1], held[HELD_P2], held[HELD_GIVEN] = power1, power2, 1.0
    return duty1, duty2, power1, power2


# the arrays of one joint's step, in before_qp's order, then the C route's and the plan
STATE_FIELDS = (
    ('c', types.float64[::1]), ('obs_s', types.float64[::1]), ('obs_c', types.float64[::1]),
    ('held', types.float64[::1]), ('AB', types.float64[:, ::1]), ('xu', types.float64[::1]),
    ('has', types.boolean[::1]), ('alpha', types.float64[::1]), ('bound', types.float64[::1]),
    ('one_step', types.float64[::1]), ('raw', types.float64[::1]), ('d', types.float64[::1]),
    ('ks', types.float64[::1]), ('kk', types.float64[::1]), ('k_sums', types.float64[:, ::1]),
    ('info0', types.float64[::1]), ('info0_tiny', types.float64[::1]),
    ('prior_term', types.float64[::1]), ('params', types.float64[::1]),
    ('targets', types.float64[:, ::1]), ('bu', types.float64[::1]), ('bl', types.float64[::1]),
    ('u_prev', types.float64[::1]), ('M', types.float64[:, ::1]), ('z', types.float64[::1]),
    ('fh', types.float64[::1]), ('handle', types.int64[::1]), ('result', types.float64[::1]),
    ('x', types.float64[::1]), ('Gt', types.float64[:, ::1]), ('plan', types.float64[::1]),
    ('found', types.float64[::1]),
)


@structref.register
class StepStateType(types.StructRef):
    """numba's type of :class:`StepState`."""


class StepState(structref.StructRefProxy):
    """
    References to the arrays :func:`step_direct` works on (:data:`STATE_FIELDS`), one argument.

    It holds the arrays themselves, not copies: the controller builds it again whenever one of
    its objects may have replaced an array (``JointController._bind_state``).
    """


structref.define_proxy(StepState, StepStateType, [name for name, _ in STATE_FIELDS])
STATE_TYPE = StepStateType(list(STATE_FIELDS))


@compiled('float64(float64[::1], float64)')
def attention(found, dT_max):
    """
    Return what of the step ``found`` (:data:`FLAGS` ...) the controller must act on.

    The bits :data:`ESTIMATORS`, :data:`ANGLE` (the next angle needs more than ``dT_max``
    [degC]), :data:`CLIPPED` (the sum target), :data:`HOT`, :data:`FAILED`; 0: nothing.
    """
    bits = 0.0
    if found[FLAGS] != 0.0:
        bits += ESTIMATORS
    if found[LO0] > dT_max:
        bits += ANGLE
    if abs(found[HELD0] - found[WANTED0]) > 1e-9:
        bits += CLIPPED
    if found[OVER1] != 0.0 or found[OVER2] != 0.0:
        bits += HOT
    if found[REFUSED] != 0.0:
        bits += FAILED
    return bits


@compiled(types.UniTuple(types.float64, 11)(
    STATE_TYPE, types.float64, types.float64, types.float64, types.float64, types.float64,
    types.float64, types.float64, types.float64[::1]))
def step_direct(st, theta, thetadot, T1, T2, stiffness, stiffness_term, T_s, refs):
    """
    Run the whole step with DAQP's C route: :func:`before_qp`, the solve, the check, the plan.

    ``st``: the step's arrays (:class:`StepState`); ``st.handle``, ``st.result``, ``st.x`` the
    :class:`~scp_ros.control.daqp_direct.DaqpDirect` bound to ``st.fh``'s linear term, ``st.bu``
    and ``st.bl``, ``st.Gt`` the horizon rows transposed. ``stiffness`` [N m/rad]: the stiffness
    setpoint in force (nan: the temperature offset ``T_s`` is), ``refs`` the angles now and over
    the horizon [rad]. An accepted solution, clipped to the bounds, goes to ``st.plan`` and its
    first move is applied (:func:`take_plan`). What the step found goes to ``st.found``
    (:data:`FLAGS` ...: :func:`before_qp`'s ten figures, DAQP's exit flag, the :func:`refusal`
    code (exit flag not 1: -1) and the largest violation). Returns ``(attention, kappa, held
    sum, duty1, duty2, power1, power2, DAQP's solve time [s], the stiffness the setpoint stands
    for now [N m/rad], kappa's standard deviation, the angle setpoint now [rad])``
    (:func:`attention`); with no accepted solution the duties and powers are nan and nothing is
    applied.
    """
    c, bu, bl, x, found = st.c, st.bu, st.bl, st.x, st.found
    by_stiffness = not math.isnan(stiffness)
    answer = before_qp(
        c, theta, thetadot, T1, T2, st.obs_s, st.obs_c, st.held, st.AB, st.xu, st.has, st.alpha,
        st.bound, st.one_step, st.raw, st.d, st.ks, st.kk, st.k_sums, st.info0, st.info0_tiny,
        st.prior_term, st.params, by_stiffness, stiffness_term, T_s, refs[1:], st.targets, bu,
        bl, st.u_prev, st.M, st.z, st.fh)
    for i in range(10):
        found[i] = answer[i]
    result = st.result
    flag = solve_bound(st.handle, result)
    n = x.shape[0]
    lb, ub, h = bl[:n], bu[:n], bu[n:]
    refused, viol = -1, math.nan
    duty1 = duty2 = power1 = power2 = math.nan
    if flag == 1:
        viol = violation(x, lb, ub, st.Gt, h)
        refused = refusal(viol, c[SOLVER_TOLERANCE], ub)
        if refused == 0:
            plan = st.plan
            clip_into(x, lb, ub, plan)
            duty1, duty2, power1, power2 = take_plan(c, plan, st.u_prev, st.xu, st.has, st.held)
    found[EXIT_FLAG], found[REFUSED], found[VIOLATION] = flag, refused, viol
    command = stiffness_command_at(stiffness, c[K_PAPER], T_s, c[R_PULLEY], c[K_SPRING],
                                   c[KAPPA_MODEL], refs[0])     # at the angle setpoint now
    return (attention(found, c[DT_MAX]), found[KAPPA], found[HELD0], duty1, duty2, power1,
            power2, result[SOLVE_TIME_WORD], command, st.ks[_STD], refs[0])


# the step's per-sample call (its arguments are the controller's own, of the signature above)
step_direct_call = entry_point(step_direct)
