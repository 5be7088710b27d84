"""
Online estimate of the stiffening coefficient ``kappa`` [N/(m degC)] from the torque balance.

The estimate is for the stiffness -> temperature-sum map only.

The truth has ``J thetaddot = r (c2 dT2 - c1 dT1) - r^2 (2 k + kappa S) theta - 2 b r^2 thetadot
+ tau`` with ``S = dT1 + dT2``, ``D = dT2 - dT1`` and a slowly varying load ``tau`` (gravity,
pretension). The mechanical poles are fast (0.5 s) next to the thermal ones (12 s), so with
``J thetaddot`` neglected the torque the linear model cannot explain, per ``r^2``,

    y = c D / r - 2 k theta - 2 b thetadot                      (model's c, k, b)
      = kappa (S theta) + beta S + gamma D + tau_0               (truth)

      + 2 (b_true - b) thetadot                                  (a damping off the model's)

is linear in four unknowns: ``kappa``, ``beta = -(c2 - c1) / (2 r)`` (bundles that differ in
``c`` push with ``(c2 - c1) S / 2``), ``gamma = (c - (c1 + c2) / 2) / r`` (a common ``c`` off the
model's) and the load ``tau_0 = -tau / r^2``, and a fifth, the damping error ``2 (b_true - b)``.
The estimator is the regularised least-squares fit of ``y`` on ``[S theta, S, D, 1, thetadot]``
with exponential forgetting (``mpc.kappa_memory``): weighted sums of the regressor products plus
a Gaussian prior that does not fade (``kappa`` around ``model.kappa`` with
``mpc.kappa_prior_std``, ``beta`` and ``gamma`` around 0 with ``mpc.kappa_mismatch_std`` times
``c / r``, the damping error around 0 with ``mpc.kappa_damping_std`` times ``2 b``, the load
free). ``y`` and the regressors are low-pass filtered alike (IR and encoder noise; the velocity
is the filtered angle's exact derivative, so the filter commutes with the linear relation). The
velocity regressor is 0 while the joint is at rest (filtered speed below 0.005 rad/s): there the
filtered velocity is encoder noise that ``y`` carries as well, and fitting it would pull the
damping error towards ``-b`` (errors in the regressor).

What the data can tell: at one constant angle ``S theta``, ``S`` and ``D`` all move together
with the temperature sum, so only the torque ``(kappa theta + beta) S`` is seen: ``kappa`` and
the bundle mismatch cannot be told apart, and the prior splits it (with the defaults a share
``theta^2 sigma_kappa^2 / (theta^2 sigma_kappa^2 + sigma_beta^2)`` goes to ``kappa``). Once the
angle changes as well (a start-up ramp, angle steps, a sine), the four terms separate and the fit
is the truth's. The posterior standard deviation of ``kappa`` says which case holds.

The damping matters where the angle moves fast, and at one held angle (``stiffness_hold``) the
start-up ramp is the only such data: with ``b`` taken as exact (``mpc.kappa_damping_std`` 0) a
truth with 30 % more damping read as kappa 0.44 for a true 3 (12 % stiffness error); fitted, the
ramp's kappa is as uncertain as ``b`` makes it (posterior standard deviation about 1.4 there)
and lands at 2.2 for 3, 3.7 for 5.

Safety of use: the estimate moves only while the data excite it: its posterior standard
deviation is at most ``mpc.kappa_max_std`` (the prior alone is wider, so without data it is
frozen). The value handed to the controller is clipped to ``[mpc.kappa_min, mpc.kappa_max]`` (an
estimate outside is reported as at the bound) and moves at most ``mpc.kappa_rate_limit`` per
second. It enters only the stiffness -> sum map, never the MPC's prediction model, and the sum
target stays clamped to what the bundles can hold, so it cannot destabilise the angle loop.

A ``c`` common to both bundles but off by a factor, or a ``k`` off the model's, are not in the
stiffness map; the fit measures torque in the model's units of ``c``. Angles and temperatures
alone fix forces only up to one common factor (``c``, ``k``, ``b``, ``kappa`` and the load may
all be scaled together), so the absolute stiffness rests on the model's ``c``. A spring error
fitted as a sixth term (regressor ``theta``, prior 10 % of ``k``) was tried: at one angle it is
the load's twin, and over the spread of truth plants it made the stiffness error no better and
the angle error up to 3x worse (docs/experiments.md), so it is not in.
"""
from __future__ import annotations

import math

import numpy as np

from .cholesky import solve_symmetric
from .kappa_settings import KappaSettings
from .model import ModelParams
from ..compiled import assign_in_place, compiled

# filtered angular velocity [rad/s] above which the joint moves (an encoder count, 0.003 rad,
# through the 2 s filter gives 0.0015 rad/s at rest; the start-up ramp about 0.017 rad/s)
_MOVING = 0.005
_LOAD_PRIOR_STD = 1e4     # N/m (load torque per r^2): effectively free
# residuals are never taken as smaller than this temperature's torque
_NOISE_FLOOR = 0.01       # degC


# the estimator's state, one float array the compiled update works in
(_VALUE, _FIT, _STD, _EXCITED, _AT_BOUND, _STARTED, _THETA0, _REL_F, _STH_F, _S_F, _D_F, _ONE_F,
 _N, _HAS_LAST, _LAST1, _LAST2) = range(16)
# the per-sample constants of the settings, in the order :func:`_fit_sample` reads them
(_LAG, _A, _W, _FILTER_S, _C, _R, _TWO_K, _TWO_B, _DAMPING, _TS, _VAR_FLOOR, _MAX_STD, _K_MIN,
 _K_MAX, _RATE_STEP) = range(15)


class KappaEstimator:
    """
    Regularised forgetting least-squares fit of ``y = [S theta, S, D, 1] p`` per sample.

    See the module docstring; ``p = [kappa, beta, gamma, tau_0]``. The per-sample work is one
    compiled call (:func:`_fit_sample`) on the state arrays kept here.
    """

    def __init__(self, model: ModelParams, Ts: float, settings: KappaSettings):
        self.model = model
        self.Ts = float(Ts)
        self.settings = settings
        self._constants()
        self.reset()

    @property
    def _n_params(self) -> int:
        """Return the number of fitted terms: the four of the module docstring, the damping."""
        return 4 + (self.settings.damping_std > 0.0)

    def _constants(self) -> None:
        """Per-sample factors of the settings, computed once (the same floats every sample)."""
        m, s = self.model, self.settings
        # a first-order lag read every Ts: f_k = f_{k-1} + g (T_k - f_{k-1}), g = 1 - e^{-Ts/lag}
        lag = 1.0 / -math.expm1(-self.Ts / s.sensor_lag) - 1.0 if s.sensor_lag > 0.0 else 0.0
        assign_in_place(self, '_k', [
            lag, min(self.Ts / s.filter_s, 1.0), math.exp(-self.Ts / s.memory_s), s.filter_s,
            m.c, m.r, 2.0 * m.k, 2.0 * m.b, float(s.damping_std > 0.0), self.Ts,
            (_NOISE_FLOOR * m.c / m.r) ** 2, s.max_std, s.kappa_min, s.kappa_max,
            s.rate_limit * self.Ts])
        mean0, info0 = self._prior()
        assign_in_place(self, '_info0', info0)
        assign_in_place(self, '_info0_tiny', info0 * 1e-9)
        assign_in_place(self, '_prior_term', info0 * mean0)

    def _prior(self) -> tuple[np.ndarray, np.ndarray]:
        """Prior mean and information (inverse variance, diagonal) of ``p``."""
        m, s = self.model, self.settings
        mis = s.mismatch_std * m.c / m.r
        mean = np.zeros(self._n_params)
        mean[0] = m.kappa
        std = [s.prior_std, mis, mis, _LOAD_PRIOR_STD]
        if s.damping_std > 0.0:
            std.append(2.0 * m.b * s.damping_std)
        return mean, 1.0 / np.array(std) ** 2

    def reset(self) -> None:
        """Back to the model's kappa with no data (also after a gap in the samples)."""
        m = self.model
        n = self._n_params
        s = np.zeros(16)
        s[_VALUE] = min(max(m.kappa, self.settings.kappa_min), self.settings.kappa_max)
        s[_FIT] = math.nan                # latest posterior mean of kappa (unbounded)
        s[_STD] = math.inf                # its posterior standard deviation
        assign_in_place(self, '_s', s)
        # [kappa, beta, gamma, tau_0, ...] of the latest fit
        assign_in_place(self, 'params', np.full(n, np.nan))
        # forgetting sums of [phi; y] [phi; y]^T: of phi phi^T, phi y (its last row) and y^2
        assign_in_place(self, '_sums', np.zeros((n + 1, n + 1)))

    value = property(lambda self: float(self._s[_VALUE]),
                     lambda self, v: self._s.__setitem__(_VALUE, v),
                     doc='the kappa [N/(m degC)] the stiffness map uses now')
    fit = property(lambda self: float(self._s[_FIT]),
                   doc='the latest posterior mean of kappa (unbounded; nan before a fit)')
    std = property(lambda self: float(self._s[_STD]),
                   doc='its posterior standard deviation (inf before a fit)')
    excited = property(lambda self: bool(self._s[_EXCITED]),
                       doc='the data excite the estimate: std at most mpc.kappa_max_std')
    at_bound = property(lambda self: bool(self._s[_AT_BOUND]),
                        doc='the fit is outside [mpc.kappa_min, mpc.kappa_max]')

    def set_settings(self, settings: KappaSettings) -> None:
        self.settings = settings
        self._constants()
        self.value = min(max(self.value, settings.kappa_min), settings.kappa_max)

    def update(self, theta: float, dT1: float, dT2: float) -> float:
        """
        Feed one sample (angle [rad], temperature rises above ambient [degC]).

        Return the kappa the stiffness map should use now.
        """
        return _fit_sample(self._s, self._k, self._sums, self._info0, self._info0_tiny,
                           self._prior_term, self.params, theta, dT1, dT2)


@compiled('void(float64[::1], float64[::1], float64[:, ::1], float64[::1], float64[::1], '
          'float64[::1], float64[::1])')
def _posterior(s, k, sums, info0, info0_tiny, prior_term, params):
    """
    Solve for the posterior of ``p`` from the sums and the prior, into ``params`` and ``s``.

    The residual variance per sample sets the data's weight; a filtered sample counts as
    ``Ts / (2 filter_s)`` of an independent one. Both systems are symmetric
    (:func:`~scp_ros.control.cholesky.solve_symmetric`); a singular one raises LinAlgError.
    """
    n, count = params.shape[0], s[_N]
    finite = True
    for i in range(n + 1):
        for j in range(n + 1):
            finite = finite and math.isfinite(sums[i, j])
    if not finite:
        # an overflowing reading (|T| ~ 1e154 and up) poisons the sums: no fit from then on,
        # the value frozen (LAPACK's answer was nan too), the step goes on
        params[:] = math.nan
        s[_FIT], s[_STD], s[_EXCITED] = math.nan, math.nan, 0.0
        return
    # residual variance of the data-only least-squares fit (the prior barely moves it):
    # H p = g with H = sums[:n, :n], g = sums[n, :n]
    H_reg, p_ls = np.empty((n, n)), np.empty((1, n))
    for i in range(n):
        for j in range(n):
            H_reg[i, j] = sums[i, j]
        H_reg[i, i] += info0_tiny[i] * max(count, 1.0)
        p_ls[0, i] = sums[n, i]
    solve_symmetric(H_reg, p_ls)
    pg = pHp = 0.0
    for i in range(n):
        pg += p_ls[0, i] * sums[n, i]
        for j in range(n):
            pHp += p_ls[0, i] * sums[i, j] * p_ls[0, j]
    ss = max(sums[n, n] - 2.0 * pg + pHp, 0.0)
    n_eff = max(count * k[_TS] / (2.0 * k[_FILTER_S]), 1.0)
    var = max(ss / max(count - n, 1.0), k[_VAR_FLOOR])
    scale = n_eff / (count * var)              # weight of one (filtered) sample
    # the posterior information H scale + info0: its mean and, through e_0, the variance of
    # kappa (the first entry of its inverse), one solve with both right-hand sides (rows)
    info, rhs = np.empty((n, n)), np.zeros((2, n))
    for i in range(n):
        for j in range(n):
            info[i, j] = sums[i, j] * scale
        info[i, i] += info0[i]
        rhs[0, i] = scale * sums[n, i] + prior_term[i]
    rhs[1, 0] = 1.0
    solve_symmetric(info, rhs)
    params[:] = rhs[0]
    s[_FIT] = params[0]
    s[_STD] = math.sqrt(max(rhs[1, 0], 0.0))
    s[_EXCITED] = 1.0 if s[_STD] <= k[_MAX_STD] else 0.0


@compiled('float64(float64[::1], float64[::1], float64[:, ::1], float64[::1], float64[::1], '
          'float64[::1], float64[::1], float64, float64, float64)')
def _fit_sample(s, k, sums, info0, info0_tiny, prior_term, params, theta, dT1, dT2):
    """
    One sample of :class:`KappaEstimator` on its state ``s`` and sums; the kappa to use.

    The reading lag undone, the data low-pass filtered, the forgetting sums updated, then the
    posterior solved (:func:`_posterior`) and the value moved towards it when excited.
    """
    if s[_HAS_LAST] == 0.0:
        s[_LAST1], s[_LAST2], s[_HAS_LAST] = dT1, dT2, 1.0
    lag = k[_LAG]
    last1, last2 = s[_LAST1], s[_LAST2]
    s[_LAST1], s[_LAST2] = dT1, dT2
    dT1, dT2 = dT1 + lag * (dT1 - last1), dT2 + lag * (dT2 - last2)
    S, D = dT1 + dT2, dT2 - dT1
    if s[_STARTED] == 0.0:   # every signal, the constant too, is taken as 0 before the start
        s[_STARTED] = 1.0
        s[_THETA0] = theta   # ... but the angle as its first value: no step, no velocity
    a, filter_s, theta0 = k[_A], k[_FILTER_S], s[_THETA0]
    rel = theta - theta0
    rel_f = s[_REL_F]
    thetadot_f = (rel - rel_f) / filter_s      # derivative of the filtered angle
    rel_f += a * (rel - rel_f)
    sth_f = s[_STH_F] + a * (S * theta - s[_STH_F])
    S_f = s[_S_F] + a * (S - s[_S_F])
    D_f = s[_D_F] + a * (D - s[_D_F])
    one_f = s[_ONE_F] + a * (1.0 - s[_ONE_F])
    s[_REL_F], s[_STH_F], s[_S_F], s[_D_F], s[_ONE_F] = rel_f, sth_f, S_f, D_f, one_f
    th_f = rel_f + theta0 * one_f
    y = k[_C] * D_f / k[_R] - k[_TWO_K] * th_f - k[_TWO_B] * thetadot_f
    n = params.shape[0]
    phi_y = np.empty(n + 1)
    phi_y[0], phi_y[1], phi_y[2], phi_y[3] = sth_f, S_f, D_f, one_f
    if k[_DAMPING] != 0.0:
        # the damping error's regressor; at rest the filtered velocity is encoder noise that
        # y carries too (it would pull the fit towards -model.b), so it counts as 0 there
        phi_y[4] = thetadot_f if abs(thetadot_f) > _MOVING else 0.0
    phi_y[n] = y
    w = k[_W]
    for i in range(n + 1):
        for j in range(n + 1):
            sums[i, j] = sums[i, j] * w + phi_y[i] * phi_y[j]
    s[_N] = w * s[_N] + 1.0
    _posterior(s, k, sums, info0, info0_tiny, prior_term, params)
    if s[_EXCITED] != 0.0:
        fit = s[_FIT]
        target = min(max(fit, k[_K_MIN]), k[_K_MAX])
        s[_AT_BOUND] = 1.0 if target != fit else 0.0
        step = k[_RATE_STEP]
        s[_VALUE] += min(max(target - s[_VALUE], -step), step)
    return s[_VALUE]
