"""
One control step of the joint: sample + setpoints -> duties.

The step is MPC + TDE + thermal limits + fallback. Plain Python; the ``mpc_controller`` node
and the offline runner both call it.

Per sample: the measured temperatures pass a model-based observer (gain 1: unchanged), the state
``[theta, thetadot, dT1, dT2]`` updates the TDE (eq. 11), the references are previewed over the
horizon, the first move is bounded by eq. 10 on the observed temperatures (never below the reading
minus ``mpc.observer_reading_tolerance``; a raw reading above T_max cuts that bundle's heating at
once) and every move by ``[0, max_power]``, the QP of :mod:`scp_ros.control.mpc` is solved, and the
first power is converted to duty. The TDE and observer estimates are bounded by what the physics
allows (:mod:`scp_ros.control.estimator_bounds`): beyond it that estimator resets and the step says
so in its warnings (``tde_resets`` / ``observer_resets`` count). A failed or inaccurate solve falls
back to the previous plan shifted by one sample and clipped to the current bounds (zero heating if
there is none); bad numbers in the sample give zero heating. Nothing here raises during
:meth:`JointController.step`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Mapping, Sequence

import numpy as np

from . import model as mdl
from .estimator_bounds import observer_bound, tde_bounds
from .joint_sample import JointSample
from .kappa_estimator import KAPPA, KappaEstimator, KappaSettings
from .model import MODEL, ModelParams
from .mpc import CondensedMPC, MPC, Weights
from .reference_predictor import PREDICTION, ReferencePredictor
from .tde import TimeDelayEstimator
from .temperature_observer import TemperatureObserver
from .thermal_limits import power_bounds_pair
from ..config.spec import check_against, COMMON, defaults_of

# the sections the controller reads: the top level, model.* and mpc.* (with kappa and prediction)
CONTROLLER_SPECS = {s.name: s for s in (*COMMON, *MODEL, *MPC, *KAPPA, *PREDICTION)}

STATUS_CODES = {'ok': 0, 'fallback': 1, 'invalid_input': 2}


@dataclass
class StepResult:
    """
    What one step decided (see CONTRACTS.md).

    Duty in [0, 1], power [W], status 'ok' / 'fallback' / 'invalid_input', solve time [s], sum
    target [degC above ambient], stiffness command [N m/rad], angle setpoint [rad], warnings to
    log.
    """

    duty: np.ndarray
    power: np.ndarray
    status: str
    solve_time_s: float
    temperature_sum_target: float
    stiffness_command: float
    theta_reference: float
    warnings: list[str] = field(default_factory=list)
    kappa: float = float('nan')          # N/(m degC) the stiffness map used (model.kappa when off)
    kappa_std: float = float('nan')      # its standard deviation (inf: no fit yet)


class _Reference:
    """Angle reference: a constant or a trajectory (linear interpolation, held at the ends)."""

    def __init__(self):
        self.times = np.array([0.0])
        self.values = np.array([0.0])

    def set_constant(self, theta: float) -> None:
        self.times = np.array([0.0])
        self.values = np.array([float(theta)])

    def set_trajectory(self, times: np.ndarray, values: np.ndarray) -> None:
        self.times = times
        self.values = values

    def __call__(self, t) -> np.ndarray:
        return np.interp(t, self.times, self.values)


def _finite(x: float, what: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f'{what}: {x!r} is not a number') from None
    if not math.isfinite(v):
        raise ValueError(f'{what}: {x!r} is not finite')
    return v


class JointController:
    """MPC + TDE position-stiffness controller (see the module docstring)."""

    def __init__(self, values: Mapping[str, Any]):
        v = {**defaults_of(CONTROLLER_SPECS.values()), **dict(values)}
        self.values = v
        self.model = ModelParams.from_values(v)
        self.Ts = 1.0 / float(v['sample_rate'])
        self.dm = mdl.DiscreteModel.from_params(self.model, self.Ts)
        self.N = int(v['mpc.N_p'])
        self.p_max = mdl.max_power(self.model)
        self.K = mdl.paper_K(self.model)
        self.mpc = CondensedMPC(self.dm, self.N, self._weights(v), v['mpc.solver'],
                                v['mpc.horizon_temperature_limit'], v['mpc.solver_tolerance'])
        self.solver = self.mpc.backend.name
        M = np.linalg.inv(np.eye(4) - self.dm.A)
        self._m_mech = M[0, :2].copy()
        self._no_disturbance = np.zeros(4)
        self._g_ss = float(M[0, 3] / M[3, 3])
        self.tde = TimeDelayEstimator(self.dm.A, self.dm.B, self._alphas(v))
        self.observer = TemperatureObserver(np.diag(self.dm.A)[2:], np.diag(self.dm.B[2:]),
                                            v['mpc.temperature_observer_gain'])
        self._set_estimator_bounds()
        self.reference = _Reference()
        self.kappa_estimator = KappaEstimator(self.model, self.Ts, KappaSettings.from_values(v))
        self.predictor = ReferencePredictor.from_values(v)
        self._predicting = False    # scalar setpoints with their times: preview extrapolated
        self._limited: tuple[float, ModelParams, float] | None = None
        self._preview_offsets = self.Ts * np.arange(self.N + 1)   # now, then the horizon
        self._lb0 = np.zeros(2 * self.N)
        self._ub0 = np.full(2 * self.N, self.p_max)
        self._stiffness: float | None = None
        self._T_s: float = 0.0
        self.fallback_count = 0
        self.step_count = 0
        self.invalid_count = 0
        self.reset()

    # --- parameters ---------------------------------------------------------------------------
    @staticmethod
    def _weights(v: Mapping[str, Any]) -> Weights:
        return Weights(v['mpc.weight_theta'], v['mpc.weight_sum'], v['mpc.weight_u'],
                       v['mpc.weight_du'])

    @staticmethod
    def _alphas(v: Mapping[str, Any]) -> np.ndarray:
        a, a_T = v['mpc.tde_filter_alpha'], v['mpc.tde_filter_alpha_thermal']
        return np.array([a, a, a_T, a_T])

    def update(self, changed: Mapping[str, Any]) -> None:
        """
        Apply changed dynamic ``mpc.*`` values from the next step on.

        Unknown, out-of-range or structural (read-only) names raise ParamError/ValueError before
        anything changes.
        """
        checked = check_against(CONTROLLER_SPECS, changed, 'JointController.update')
        fixed = sorted(n for n in checked if not CONTROLLER_SPECS[n].dynamic)
        if fixed:
            raise ValueError(f"parameter '{fixed[0]}' is read-only at run time")
        self.values.update(checked)
        v = self.values
        self.mpc.set_weights(self._weights(v))
        self.mpc.set_horizon_temperature_limit(v['mpc.horizon_temperature_limit'])
        self.mpc.tolerance = v['mpc.solver_tolerance']
        self.tde.set_alpha(self._alphas(v))
        self.observer.set_gain(v['mpc.temperature_observer_gain'])
        self.kappa_estimator.set_settings(KappaSettings.from_values(v))
        self.predictor.configure(v['mpc.reference_history'], v['mpc.reference_max_acceleration'],
                                 v['mpc.reference_step'], v['mpc.reference_stale'])
        if not v['mpc.reference_prediction']:
            self._stop_predicting()
        self._set_estimator_bounds()

    def _set_estimator_bounds(self) -> None:
        tol = self.values['mpc.observer_reading_tolerance']
        self.tde.set_bound(tde_bounds(self.dm, tol))
        self.observer.bound = observer_bound(self.dm, self.observer.gain, tol)

    @property
    def tde_resets(self) -> int:
        """Out-of-bounds TDE estimates so far (each reset the estimator)."""
        return self.tde.resets

    @property
    def observer_resets(self) -> int:
        """Out-of-bounds observer estimates so far (each restarted it from the readings)."""
        return self.observer.resets

    @property
    def margin(self) -> float:
        return float(self.values['mpc.temperature_margin'])

    @property
    def _limited_model(self) -> ModelParams:
        """
        Return the model with ``T_max - margin``.

        It is cached per margin: the step uses it every sample.
        """
        margin = self.margin
        if self._limited is None or self._limited[0] != margin:
            lim = self.model.replace(T_max=max(self.model.T_max - margin, self.model.T_amb + 1e-6))
            self._limited = (margin, lim, mdl.max_temperature_rise(lim))
        return self._limited[1]

    @property
    def _dT_max(self) -> float:
        """Largest temperature rise [degC] a bundle may have below ``T_max - margin``."""
        self._limited_model  # noqa: B018 - refreshes the cache
        return self._limited[2]

    # --- setpoints ----------------------------------------------------------------------------
    def set_angle(self, theta: float, t: float | None = None) -> None:
        """
        Set a scalar angle setpoint [rad].

        With its arrival time ``t`` [s] and ``mpc.reference_prediction`` the preview is
        extrapolated from the recent setpoints (:mod:`scp_ros.control.reference_predictor`);
        otherwise it is held flat.
        """
        theta = _finite(theta, 'angle setpoint [rad]')
        self.reference.set_constant(theta)
        if t is not None and self.values['mpc.reference_prediction']:
            self.predictor.add(_finite(t, 'angle setpoint time [s]'), theta)
            self._predicting = True
        else:
            self._stop_predicting()

    @property
    def predicting(self) -> bool:
        """Tell whether the preview is extrapolated from scalar setpoints now."""
        return self._predicting

    def _stop_predicting(self) -> None:
        if self._predicting:
            self.predictor.reset()
        self._predicting = False

    def _preview(self, times: np.ndarray) -> np.ndarray:
        """Return the angle reference [rad] at ``times``: extrapolated scalars or the reference."""
        if self._predicting:
            return self.predictor.predict(times)
        return self.reference(times)

    def set_trajectory(self, times: Sequence[float], positions: Sequence[float],
                       validate: bool = True) -> None:
        """
        Set the angle reference [rad] at ``times`` [s] (linear in between, held at the ends).

        ``validate=False`` skips the checks for data the caller built from an already validated
        trajectory (the node's per-step horizon window).
        """
        t = np.asarray(times, dtype=float)
        p = np.asarray(positions, dtype=float)
        self._stop_predicting()
        if not validate:
            self.reference.set_trajectory(t, p)
            return
        if t.ndim != 1 or p.shape != t.shape or t.size == 0:
            raise ValueError(f'trajectory: times ({t.shape}) and positions ({p.shape}) must be '
                             'non-empty 1-D sequences of equal length')
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise ValueError('trajectory: times and positions must be finite')
        if np.any(np.diff(t) <= 0.0):
            raise ValueError('trajectory: times must be strictly increasing')
        self.reference.set_trajectory(t, p)

    def _theta_for_range(self) -> float:
        return float(np.max(np.abs(self.reference.values)))

    def set_stiffness(self, stiffness: float) -> str | None:
        """Joint stiffness setpoint [N m/rad] -> temperature-sum target via the model."""
        k = _finite(stiffness, 'stiffness setpoint [N m/rad]')
        if k <= 0.0:
            raise ValueError(f'stiffness setpoint [N m/rad]: {k!r} must be positive')
        if self.model.kappa == 0.0:
            raise ValueError('stiffness setpoint: model.kappa is 0, so the temperature sum does '
                             'not set the joint stiffness; use a temperature offset (T_s) instead')
        fr = mdl.feasible_range(self._limited_model, self._theta_for_range())
        warning = None
        if math.isfinite(fr.stiffness_min) and not (fr.stiffness_min <= k <= fr.stiffness_max):
            k_c = min(max(k, fr.stiffness_min), fr.stiffness_max)
            warning = (f'stiffness setpoint {k:.4g} N m/rad is outside the reachable range '
                       f'[{fr.stiffness_min:.4g}, {fr.stiffness_max:.4g}] N m/rad at '
                       f'{math.degrees(self._theta_for_range()):.2f} deg within T_max - margin = '
                       f'{self._limited_model.T_max:.1f} degC; clamped to {k_c:.4g} N m/rad')
            k = k_c
        self._stiffness = k
        return warning

    def set_temperature_offset(self, T_s: float) -> str | None:
        """Set the paper's ``T_s`` [degC]: sum target ``K |theta_d| + T_s``."""
        T_s = _finite(T_s, 'temperature offset T_s [degC]')
        fr = mdl.feasible_range(self._limited_model, self._theta_for_range())
        warning = None
        hi = fr.sum_max - fr.sum_min if math.isfinite(fr.sum_max) else 0.0
        if not (0.0 <= T_s <= hi):
            T_c = min(max(T_s, 0.0), max(hi, 0.0))
            warning = (f'temperature offset T_s = {T_s:.3g} degC is outside the reachable range '
                       f'[0, {hi:.3g}] degC at {math.degrees(self._theta_for_range()):.2f} deg '
                       f'within T_max - margin = {self._limited_model.T_max:.1f} degC; clamped to '
                       f'{T_c:.3g} degC')
            T_s = T_c
        self._T_s = T_s
        self._stiffness = None
        return warning

    @property
    def kappa(self) -> float:
        """
        Return the stiffening [N/(m degC)] the stiffness map uses.

        It is the online estimate when ``mpc.kappa_estimation`` and ``model.kappa`` > 0 (the
        estimator's physical range is positive), else ``model.kappa``.
        """
        if self.values['mpc.kappa_estimation'] and self.model.kappa > 0.0:
            return self.kappa_estimator.value
        return self.model.kappa

    def sum_target(self, theta_ref: np.ndarray, kappa: float | None = None) -> np.ndarray:
        """
        Temperature-sum target [degC above ambient] at each preview angle.

        The stiffening is ``kappa`` (default :attr:`kappa`). A ``T_s`` stands for the stiffness the
        model gives its sum; with a kappa estimate the sum is rescaled so that stiffness is
        reached: ``S' = S model.kappa / kappa``.
        """
        kappa = self.kappa if kappa is None else kappa
        if self._stiffness is not None:
            s = np.full(np.shape(theta_ref), mdl.temperature_sum_for_stiffness(
                self.model.replace(kappa=kappa), self._stiffness))
        else:
            s = (self.K * np.abs(theta_ref) + self._T_s) * (self.model.kappa / kappa)
        return s

    def _kappa_headroom(self, theta_ref: np.ndarray, s: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """
        Keep a sum the kappa estimate raised below the most the bundles hold, with headroom.

        Such a sum stays ``mpc.kappa_sum_headroom`` below the most the bundles hold (``hi``), so
        the angle loop keeps room to heat one bundle while the other cools; the model's target
        itself is untouched.
        """
        if self.kappa == self.model.kappa:
            return s
        s_model = self.sum_target(theta_ref, self.model.kappa)
        cap = np.maximum(s_model, hi - float(self.values['mpc.kappa_sum_headroom']))
        return np.where(s > s_model, np.minimum(s, cap), s)

    def stiffness_command(self, theta_ref: float) -> float:
        if self._stiffness is not None:
            return self._stiffness
        return mdl.joint_stiffness(self.model, self.K * abs(theta_ref) + self._T_s)

    # --- running ------------------------------------------------------------------------------
    def reset(self) -> None:
        self.tde.reset()
        self.observer.reset()
        self._observer_input = None
        self.u_prev = np.zeros(2)
        self.plan: np.ndarray | None = None
        self._sum_clamped = False
        self._sum_warned_at = -math.inf
        self._sum_warned_held = (math.nan, math.nan)   # command, kappa the last warning had
        self._hot_warned_at = -math.inf
        self._angle_warned_at = -math.inf

    def _zero(self, status: str, t: float, warnings: list[str]) -> StepResult:
        theta_ref = float(self.reference(t)) if math.isfinite(t) else float('nan')
        self.u_prev = np.zeros(2)
        self.plan = None
        self.tde.invalidate()
        self._observer_input = None
        return StepResult(np.zeros(2), np.zeros(2), status, 0.0, float('nan'), float('nan'),
                          theta_ref, warnings)

    def step(self, sample: JointSample) -> StepResult:
        """One control step for ``sample``; never raises for bad numbers."""
        self.step_count += 1
        try:
            vals = [float(sample.t), float(sample.theta), float(sample.thetadot),
                    float(sample.T1), float(sample.T2)]
        except (TypeError, ValueError, AttributeError) as exc:
            self.invalid_count += 1
            return self._zero('invalid_input', float('nan'), [f'sample is not usable: {exc}'])
        isfinite = math.isfinite
        if not (isfinite(vals[0]) and isfinite(vals[1]) and isfinite(vals[2]) and isfinite(vals[3])
                and isfinite(vals[4])):
            self.invalid_count += 1
            return self._zero('invalid_input', vals[0] if math.isfinite(vals[0]) else float('nan'),
                              [f'sample has non-finite values {vals}: zero heating'])
        try:
            return self._step(*vals)
        except Exception as exc:  # noqa: BLE001 - a control loop must get an answer every sample
            self.fallback_count += 1
            return self._zero('fallback', vals[0], [f'control step failed ({type(exc).__name__}: '
                                                    f'{exc}); zero heating'])

    def _step(self, t: float, theta: float, thetadot: float, T1: float, T2: float) -> StepResult:
        m = self.model
        v = self.values
        use_tde = v['mpc.tde']
        warnings: list[str] = []
        d_T = self.tde.estimate[2:] if use_tde else None
        observer_resets, tde_resets = self.observer.resets, self.tde.resets
        dT = self.observer.update((T1 - m.T_amb, T2 - m.T_amb), self._observer_input, d_T)
        dT1, dT2 = float(dT[0]), float(dT[1])
        x = np.array([theta, thetadot, dT1, dT2])
        self.kappa_estimator.update(theta, T1 - m.T_amb, T2 - m.T_amb)

        estimate = self.tde.update(x)  # kept up to date even when off, so it can be switched on
        if self.observer.resets != observer_resets:
            warnings.append(f't={t:.3f} s: {self.observer.reset_reason}')
        if self.tde.resets != tde_resets:
            warnings.append(f't={t:.3f} s: {self.tde.reset_reason}')
        d = estimate if use_tde else self._no_disturbance

        refs = self._preview(t + self._preview_offsets)
        theta_now, theta_ref = float(refs[0]), refs[1:]
        sum_ref = self._clamped_sum(t, theta_ref, d, warnings)

        # eq. 10 on the observed temperatures, never below the reading minus a noise tolerance;
        # a raw reading above T_max itself cuts that bundle's heating at once
        tol = v['mpc.observer_reading_tolerance']
        margin = self.margin
        lower, upper, over = power_bounds_pair(m, self.Ts, max(m.T_amb + dT1, T1 - tol),
                                               max(m.T_amb + dT2, T2 - tol), margin)
        readings = (T1, T2)
        for i in (0, 1):
            if readings[i] > m.T_max:
                lower[i] = upper[i] = 0.0
                over[i] = True
        if (over[0] or over[1]) and t - self._hot_warned_at >= 5.0:
            hot = ', '.join(f'bundle {i + 1} reading {readings[i]:.2f} degC (observed '
                            f'{m.T_amb + dT[i]:.2f} degC)' for i in range(2) if over[i])
            warnings.append(f'{hot} at or above T_max - margin ({m.T_max - margin:.1f} degC): '
                            'heating cut back to hold (repeats at most every 5 s)')
            self._hot_warned_at = t
        lb = self._lb0.copy()
        ub = self._ub0.copy()
        lb[0], lb[1] = lower
        ub[0], ub[1] = upper
        dT_ceiling = m.T_max - margin - m.T_amb

        sol = self.mpc.solve(x, d, theta_ref, sum_ref, self.u_prev, lb, ub, dT_ceiling)
        if sol.ok:
            plan = np.minimum(np.maximum(sol.u, lb), ub)
            status = 'ok'
        else:
            self.fallback_count += 1
            warnings.append(f'QP failed ({sol.message}); safe fallback input')
            if self.plan is not None:
                plan = np.concatenate([self.plan[2:], self.plan[-2:]])
            else:
                plan = np.zeros(2 * self.N)
            plan = np.minimum(np.maximum(plan, lb), ub)
            status = 'fallback'
        # power -> duty in [0, 1] -> the power that duty really gives
        duty = np.minimum(np.maximum(mdl.duty_from_power(m, plan[:2]), 0.0), 1.0)
        power = mdl.power_from_duty(m, duty)
        self.plan = plan
        self.u_prev = power
        self.tde.applied(power)
        self._observer_input = power
        return StepResult(duty, power, status, sol.solve_time_s, float(sum_ref[0]),
                          float(self.stiffness_command(theta_now)), theta_now, warnings,
                          self.kappa, self.kappa_estimator.std)

    def temperature_difference_needed(self, theta_ref: np.ndarray, d: np.ndarray) -> np.ndarray:
        """
        ``dT2 - dT1`` [degC] that holds each previewed angle at the model's steady state.

        The disturbance ``d`` is held: ``theta = M[0,:2] d[:2] + g (dT2 - dT1)``,
        ``M = (I - A_d)^-1``.
        """
        m0, m1 = self._m_mech
        return (theta_ref - (m0 * float(d[0]) + m1 * float(d[1]))) / self._g_ss

    def _clamped_sum(self, t: float, theta_ref: np.ndarray, d: np.ndarray,
                     warnings: list[str]) -> np.ndarray:
        """
        Sum target clipped to what the bundles can hold at each preview angle.

        It is at least the temperature difference the angle needs (with the estimated load when
        ``mpc.load_aware_sum``), at most ``2 dT_max`` minus it. Warns when the next sample's target
        starts being clamped (at most every 10 s).
        """
        s = self.sum_target(theta_ref)
        dT_max = self._dT_max
        if self.values['mpc.load_aware_sum'] and self.values['mpc.tde']:
            D = np.abs(self.temperature_difference_needed(theta_ref, d))
        else:
            D = np.abs(theta_ref) * self.K
        if D[0] > dT_max and t - self._angle_warned_at >= 10.0:
            warnings.append(f'angle setpoint {math.degrees(theta_ref[0]):.2f} deg needs a '
                            f'temperature difference of {D[0]:.1f} degC (with the estimated '
                            f'load), more than the {dT_max:.1f} degC a bundle may rise below '
                            'T_max - margin: not reachable, the joint is held as close as the '
                            'limits allow')
            self._angle_warned_at = t
        lo, hi = D, np.maximum(2.0 * dT_max - D, D)
        s = self._kappa_headroom(theta_ref, s, hi)
        clipped = np.minimum(np.maximum(s, lo), hi)
        is_clamped = abs(float(clipped[0]) - float(s[0])) > 1e-9
        if is_clamped and t - self._sum_warned_at >= 10.0:
            k_lo, k_hi, k_held = (mdl.joint_stiffness(self.model.replace(kappa=self.kappa), x)
                                  for x in (lo[0], hi[0], clipped[0]))
            k_cmd = self.stiffness_command(theta_ref[0])
            last_cmd, last_kappa = self._sum_warned_held
            # again on a new command, or once the kappa estimate moved by 5 %
            if not (self._sum_clamped and k_cmd == last_cmd
                    and abs(self.kappa - last_kappa) <= 0.05 * abs(last_kappa)):
                warnings.append(
                    f'temperature-sum target {s[0]:.2f} degC is outside what the bundles can '
                    f'hold at the previewed angle ([{lo[0]:.2f}, {hi[0]:.2f}] degC, with the '
                    f'estimated load); clamped to {clipped[0]:.2f} degC: the stiffness command '
                    f'{k_cmd:.4g} N m/rad is not reachable (with '
                    f'kappa {self.kappa:.3g} N/(m degC) the joint holds [{k_lo:.4g}, '
                    f'{k_hi:.4g}] N m/rad here); holding the nearest, {k_held:.4g} N m/rad '
                    '(repeats on a new command or kappa, at most every 10 s)')
                self._sum_warned_at = t
                self._sum_warned_held = (k_cmd, self.kappa)
        self._sum_clamped = is_clamped
        return clipped
