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

from dataclasses import dataclass
import math

import numpy as np
from scipy.linalg import lapack

from .model import ModelParams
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

# filtered angular velocity [rad/s] above which the joint moves (an encoder count, 0.003 rad,
# through the 2 s filter gives 0.0015 rad/s at rest; the start-up ramp about 0.017 rad/s)
_MOVING = 0.005
_LOAD_PRIOR_STD = 1e4     # N/m (load torque per r^2): effectively free
# residuals are never taken as smaller than this temperature's torque
_NOISE_FLOOR = 0.01       # degC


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


class KappaEstimator:
    """
    Regularised forgetting least-squares fit of ``y = [S theta, S, D, 1] p`` per sample.

    See the module docstring; ``p = [kappa, beta, gamma, tau_0]``.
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
        self._lag = 1.0 / -math.expm1(-self.Ts / s.sensor_lag) - 1.0 if s.sensor_lag > 0.0 else 0.0
        self._a = min(self.Ts / s.filter_s, 1.0)
        self._w = math.exp(-self.Ts / s.memory_s)
        self._mean0, self._info0 = self._prior()
        self._info0_tiny = self._info0 * 1e-9
        self._prior_term = self._info0 * self._mean0
        self._var_floor = (_NOISE_FLOOR * m.c / m.r) ** 2
        self._two_k, self._two_b = 2.0 * m.k, 2.0 * m.b      # exact: powers of two
        self._rate_step = s.rate_limit * self.Ts
        self._eye = np.eye(self._n_params)
        # the solves' matrices, refilled per sample, and views of their diagonals
        self._H_reg = np.empty((self._n_params, self._n_params))
        self._info = np.empty((self._n_params, self._n_params))
        self._H_reg_diagonal = self._H_reg.reshape(-1)[::self._n_params + 1]
        self._info_diagonal = self._info.reshape(-1)[::self._n_params + 1]
        # [phi; y] of the sample and its outer product, refilled per sample (as a column and a
        # row: the product is one broadcast multiply)
        self._phi_y = np.empty(self._n_params + 1)
        self._phi_column, self._phi_row = self._phi_y[:, None], self._phi_y[None, :]
        self._outer = np.empty((self._n_params + 1, self._n_params + 1))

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
        self.value = min(max(m.kappa, self.settings.kappa_min), self.settings.kappa_max)
        self.fit = float('nan')          # latest posterior mean of kappa (unbounded)
        self.std = float('inf')          # its posterior standard deviation
        n = self._n_params
        self.params = np.full(n, np.nan)  # [kappa, beta, gamma, tau_0, ...] of the latest fit
        self.excited = False
        self.at_bound = False
        self._filt: tuple[float, ...] | None = None   # theta - theta_0, S theta, S, D, 1 filtered
        self._theta0 = 0.0
        # forgetting sums of [phi; y] [phi; y]^T: of phi phi^T (H), phi y (g, its last row) and
        # y^2, updated as one matrix
        self._sums = np.zeros((n + 1, n + 1))
        self._H, self._g = self._sums[:n, :n], self._sums[n, :n]
        self._n = 0.0                    # ... of 1
        self._last_reading: tuple[float, float] | None = None

    def set_settings(self, settings: KappaSettings) -> None:
        self.settings = settings
        self._constants()
        self.value = min(max(self.value, settings.kappa_min), settings.kappa_max)

    def update(self, theta: float, dT1: float, dT2: float) -> float:
        """
        Feed one sample (angle [rad], temperature rises above ambient [degC]).

        Return the kappa the stiffness map should use now.
        """
        m, s = self.model, self.settings
        last = self._last_reading
        if last is None:
            last = (dT1, dT2)
        lag = self._lag
        self._last_reading = (dT1, dT2)
        dT1, dT2 = dT1 + lag * (dT1 - last[0]), dT2 + lag * (dT2 - last[1])
        S, D = dT1 + dT2, dT2 - dT1
        if self._filt is None:    # every signal, the constant too, is taken as 0 before the start
            self._filt = (0.0, 0.0, 0.0, 0.0, 0.0)
            self._theta0 = theta  # ... but the angle as its first value: no step, no velocity
        rel_f, sth_f, S_f, D_f, one_f = self._filt
        a = self._a
        rel = theta - self._theta0
        thetadot_f = (rel - rel_f) / s.filter_s   # derivative of the filtered angle
        rel_f += a * (rel - rel_f)
        sth_f += a * (S * theta - sth_f)
        S_f += a * (S - S_f)
        D_f += a * (D - D_f)
        one_f += a * (1.0 - one_f)
        self._filt = (rel_f, sth_f, S_f, D_f, one_f)
        th_f = rel_f + self._theta0 * one_f
        y = m.c * D_f / m.r - self._two_k * th_f - self._two_b * thetadot_f
        if s.damping_std > 0.0:
            # the damping error's regressor; at rest the filtered velocity is encoder noise that
            # y carries too (it would pull the fit towards -model.b), so it counts as 0 there
            self._phi_y[:] = (sth_f, S_f, D_f, one_f,
                              thetadot_f if abs(thetadot_f) > _MOVING else 0.0, y)
        else:
            self._phi_y[:] = (sth_f, S_f, D_f, one_f, y)
        w = self._w
        # the forgetting sums in place: the same products as w * H + phi phi^T, w g + phi y and
        # w yy + y^2, no new arrays
        sums = self._sums
        sums *= w
        sums += np.multiply(self._phi_column, self._phi_row, out=self._outer)
        self._n = w * self._n + 1.0
        self._solve()
        if self.excited:
            fit = self.fit
            target = min(max(fit, s.kappa_min), s.kappa_max)
            self.at_bound = target != fit
            step = self._rate_step
            self.value += min(max(target - self.value, -step), step)
        return self.value

    def _solve(self) -> None:
        """
        Solve for the posterior of ``p`` from the sums and the prior.

        The residual variance per sample sets the data's weight; a filtered sample counts as
        ``Ts / (2 filter_s)`` of an independent one.
        """
        H, g, n = self._H, self._g, self._n
        # residual variance of the data-only least-squares fit (the prior barely moves it)
        # (H + diag(v) without building diag(v): the same sums on the diagonal, H elsewhere)
        np.copyto(self._H_reg, H)
        self._H_reg_diagonal += self._info0_tiny * max(n, 1.0)
        p_ls = _solve(self._H_reg, g)
        yy = float(self._sums[-1, -1])
        ss = max(yy - 2.0 * p_ls.dot(g) + p_ls.dot(H).dot(p_ls), 0.0)
        n_eff = max(n * self.Ts / (2.0 * self.settings.filter_s), 1.0)
        var = max(ss / max(n - p_ls.shape[0], 1.0), self._var_floor)
        scale = n_eff / (n * var)              # weight of one (filtered) sample
        info = np.multiply(H, scale, out=self._info)
        self._info_diagonal += self._info0
        cov = _solve(info, self._eye)
        p = cov.dot(scale * g + self._prior_term)
        self.params = p
        self.fit = float(p[0])
        self.std = math.sqrt(max(float(cov[0, 0]), 0.0))
        self.excited = self.std <= self.settings.max_std


def _solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """
    Solve ``A x = b`` with LAPACK's dgesv (``b = I``: the inverse).

    The routine numpy.linalg.solve / inv use, without their wrappers' cost (~10 us a call on
    a 4 x 4 system, most of this estimator's time); a singular ``A`` raises LinAlgError as
    they do.
    """
    _, _, x, info = lapack.dgesv(A, b)
    if info != 0:
        raise np.linalg.LinAlgError(f'singular matrix (dgesv info {info})')
    return x
