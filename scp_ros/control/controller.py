"""
One control step of the joint: sample + setpoints -> duties.

The step is MPC + TDE + thermal limits + fallback; the ``mpc_controller`` node and the offline
runner both call it. Its per-sample arithmetic is compiled (:mod:`scp_ros.control.step_core`):
with DAQP's C route the whole step after the reference window is one compiled call; this class
keeps the setpoints, the warnings and the fallback.

Per sample: the measured temperatures pass a model-based observer (gain 1: unchanged), the state
``[theta, thetadot, dT1, dT2]`` updates the TDE (eq. 11), the reference gives the angles over the
horizon at the sample's time and the schedule's T_s / stiffness (:mod:`scp_ros.control.reference`;
setpoints are checked by :mod:`scp_ros.control.setpoints`), the sum target is clipped to what the
bundles can hold (:mod:`scp_ros.control.feasibility`), the first move is bounded by eq. 10 on the
observed temperatures (never below the reading minus ``mpc.observer_reading_tolerance``; a raw
reading above T_max cuts that bundle's heating at once) and every move by ``[0, max_power]``, the
QP of :mod:`scp_ros.control.mpc` is solved, and the first power is converted to duty. The TDE and
observer estimates are bounded by what the physics allows
(:mod:`scp_ros.control.estimator_bounds`): beyond it that estimator resets and the step says so
in its warnings (``tde_resets`` / ``observer_resets`` count). A failed or inaccurate solve falls
back to the previous plan shifted by one sample and clipped to the current bounds (zero heating if
there is none); bad numbers in the sample give zero heating. Nothing here raises during
:meth:`JointController.step`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import Any, Mapping, Sequence

import numpy as np

from . import model as mdl, setpoints, step_core as core
from .estimator_bounds import observer_bound, tde_bounds
from .feasibility import MarginLimits, sum_clamp_warning, SumLimits
from .joint_sample import JointSample
from .kappa_estimator import KappaEstimator
from .kappa_settings import KAPPA, KappaSettings
from .model import MODEL, ModelParams
from .mpc import CondensedMPC, Weights
from .mpc_settings import MPC
from .reference import Reference
from .reference_predictor import PREDICTION, ReferencePredictor
from .setpoints import Trajectory
from .sum_target import SumTarget
from .tde import TimeDelayEstimator
from .temperature_observer import TemperatureObserver
from .warning_throttle import ClampWarningThrottle, WarningThrottle
from ..config.spec import check_against, COMMON, defaults_of
from ..layouts import Schedule

# the sections the controller reads: the top level, model.* and mpc.* (with kappa and prediction)
CONTROLLER_SPECS = {s.name: s for s in (*COMMON, *MODEL, *MPC, *KAPPA, *PREDICTION)}

STATUS_CODES = {'ok': 0, 'fallback': 1, 'invalid_input': 2}


@dataclass
class StepResult:
    """
    What one step decided (mpc_controller publishes it as ``pwm_cmd`` and ``controller/state``).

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
        self.sum_limits = SumLimits(self.dm, self.K)
        self.tde = TimeDelayEstimator(self.dm.A, self.dm.B, self._alphas(v))
        self.observer = TemperatureObserver(np.diag(self.dm.A)[2:], np.diag(self.dm.B[2:]),
                                            v['mpc.temperature_observer_gain'])
        self._set_estimator_bounds()
        self.kappa_estimator = KappaEstimator(self.model, self.Ts, KappaSettings.from_values(v))
        self.predictor = ReferencePredictor.from_values(v)
        self.reference = Reference(self.Ts * np.arange(self.N + 1), self.predictor)
        self.target = SumTarget(self.model, self.K)
        self.limits = MarginLimits(self.model)
        # the QP's bounds (the MPC's arrays): only the first move's change per sample
        self.mpc.lb[:], self.mpc.ub[:] = 0.0, self.p_max
        # the compiled step's settings and its per-sample arrays over the horizon (the sum
        # target, at the model's kappa, its bounds, the clipped target)
        self._core = np.zeros(core.N_SETTINGS)
        self._sums = np.zeros((5, self.N))
        # the plan the step writes (self.plan is it, a fallback's own array, or None), the input
        # held since the last sample (core.HELD_*) and the QP's previous input [W]
        self._plan = np.zeros(2 * self.N)
        self._held = np.zeros(3)
        self._found = np.zeros(core.N_FOUND)      # what the latest step found (core.FLAGS ...)
        self.u_prev = np.zeros(2)
        self._throttles = {'hot': WarningThrottle(5.0), 'angle': WarningThrottle(10.0),
                           'sum': ClampWarningThrottle(10.0, 0.05)}
        self._read_values()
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
            self.reference.stop_predicting()
        self._set_estimator_bounds()
        self._read_values()

    def _read_values(self) -> None:
        """
        Take the figures the step uses from ``values`` (on construction and every update).

        Read once here, not per step: margin [degC], the limited model and its ``dT_max``
        [degC], the horizon ceiling [degC above ambient] and the switches.
        """
        v, m = self.values, self.model
        self.margin = float(v['mpc.temperature_margin'])
        self._limited_model, self._dT_max = self.limits.at(self.margin)
        self._dT_ceiling = m.T_max - self.margin - m.T_amb
        self._use_tde = v['mpc.tde']
        self._load_aware = v['mpc.load_aware_sum'] and v['mpc.tde']
        self._kappa_on = v['mpc.kappa_estimation'] and m.kappa > 0.0
        self._kappa_headroom = float(v['mpc.kappa_sum_headroom'])
        self._reading_tolerance = v['mpc.observer_reading_tolerance']
        c = self._core
        c[core.T_AMB], c[core.KAPPA_MODEL], c[core.K_PAPER] = m.T_amb, m.kappa, self.K
        c[core.USE_TDE], c[core.KAPPA_ON] = self._use_tde, self._kappa_on
        c[core.LOAD_AWARE] = self._load_aware
        c[core.M0], c[core.M1] = self.sum_limits.m_mech
        c[core.G_SS], c[core.DT_MAX], c[core.HEADROOM] = (self.sum_limits.g_ss, self._dT_max,
                                                          self._kappa_headroom)
        c[core.C_TH], c[core.LAM], c[core.TS], c[core.T_MAX] = m.C_th, m.lam, self.Ts, m.T_max
        c[core.MARGIN], c[core.P_HW] = self.margin, mdl.max_power(m)
        c[core.TOLERANCE], c[core.DT_CEILING] = self._reading_tolerance, self._dT_ceiling
        c[core.V_SUPPLY], c[core.R_BUNDLE] = m.V_supply, m.R
        c[core.R_PULLEY], c[core.K_SPRING] = m.r, m.k
        c[core.SOLVER_TOLERANCE] = self.mpc.tolerance
        self._bind_state()

    def _step_arrays(self) -> tuple[np.ndarray, ...]:
        """Return the arrays the step works on, as :data:`step_core.STATE_FIELDS` lists them."""
        observer, tde, est, mpc = self.observer, self.tde, self.kappa_estimator, self.mpc
        return (self._core, observer.state, observer.constants, self._held, tde.AB, tde.xu,
                tde.has, tde.alpha, tde._bound, tde.one_step, tde.raw, tde.estimate, est._s,
                est._k, est._sums, est._info0, est._info0_tiny, est._prior_term, est.params,
                self._sums, mpc.bu, mpc.bl, self.u_prev, mpc._M, mpc._z, mpc._fh)

    def _bind_state(self) -> None:
        """
        Build the compiled step's references to the arrays (:class:`step_core.StepState`).

        After anything that may replace one of them: construction and every :meth:`update`
        (both end in :meth:`_read_values`) and a new backend (the step checks that). None (the
        step then takes the Python route) unless the backend has a DAQP workspace bound to
        this MPC's own arrays. The objects keep their arrays in place otherwise.
        """
        mpc = self.mpc
        direct = getattr(mpc.backend, 'direct', None)
        bound = (direct is not None and direct.f is mpc.f and direct.bu is mpc.bu
                 and direct.bl is mpc.bl and direct.x.shape == mpc.lb.shape)
        # the new state before the old workspace can go: the old one stays whole if this fails
        state = (core.StepState(*self._step_arrays(), direct.handle, direct.result, direct.x,
                                mpc.G_transposed, self._plan, self._found) if bound else None)
        self._state, self._state_direct = state, direct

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

    # --- setpoints ----------------------------------------------------------------------------
    def set_angle(self, theta: float, t: float | None = None) -> None:
        """
        Set a scalar angle setpoint [rad]; it replaces a trajectory.

        With its arrival time ``t`` [s] and ``mpc.reference_prediction`` the preview is
        extrapolated from the recent setpoints (:mod:`scp_ros.control.reference_predictor`);
        otherwise it is held flat.
        """
        theta = setpoints.angle(theta)
        if t is not None and self.values['mpc.reference_prediction']:
            self.reference.set_angle(theta, setpoints.finite(t, 'angle setpoint time [s]'))
        else:
            self.reference.set_angle(theta)

    @property
    def predicting(self) -> bool:
        """Tell whether the preview is extrapolated from scalar setpoints now."""
        return self.reference.predicting

    def set_trajectory(self, times: Sequence[float], positions: Sequence[float],
                       schedule: Schedule | None = None) -> None:
        """
        Follow the angles ``positions`` [rad] at absolute ``times`` [s], and ``schedule``.

        Each step takes the window of its sample time over the horizon
        (:class:`~scp_ros.control.reference.Reference`). A bad trajectory or schedule raises
        ValueError and nothing changes; without ``schedule`` the current T_s / stiffness stays.
        """
        trajectory = Trajectory(times, positions)
        if schedule is not None:
            self.target.check(schedule.kind)
        self.reference.set_trajectory(trajectory)
        if schedule is not None:
            self.reference.schedule = schedule

    def set_schedule(self, schedule: Schedule) -> None:
        """Follow ``schedule`` (T_s or stiffness at absolute times) from the next step on."""
        self.target.check(schedule.kind)
        self.reference.schedule = schedule

    def set_stiffness(self, stiffness: float) -> str | None:
        """
        Set a joint stiffness setpoint [N m/rad]; it replaces a schedule.

        The model maps it to the temperature-sum target. Beyond the reachable range it is
        clamped; the warning saying so is returned.
        """
        k = setpoints.stiffness(stiffness)
        self.target.check('stiffness')
        self.reference.schedule = None
        return self.target.take('stiffness', k, self._limited_model, self.reference.largest_angle)

    def set_temperature_offset(self, T_s: float) -> str | None:
        """Set the paper's ``T_s`` [degC] (sum target ``K |theta_d| + T_s``); as set_stiffness."""
        T_s = setpoints.finite(T_s, 'temperature offset T_s [degC]')
        self.reference.schedule = None
        return self.target.take('temperature_offset', T_s, self._limited_model,
                                self.reference.largest_angle)

    @property
    def kappa(self) -> float:
        """
        Return the stiffening [N/(m degC)] the stiffness map uses.

        It is the online estimate when ``mpc.kappa_estimation`` and ``model.kappa`` > 0 (the
        estimator's physical range is positive), else ``model.kappa``.
        """
        return self.kappa_estimator.value if self._kappa_on else self.model.kappa

    def sum_target(self, theta_ref: np.ndarray, kappa: float | None = None) -> np.ndarray:
        """Return the sum target [degC] at each angle; stiffening ``kappa`` (default kappa)."""
        return self.target.at(theta_ref, self.kappa if kappa is None else kappa)

    # --- running ------------------------------------------------------------------------------
    def reset(self) -> None:
        self.tde.reset()
        self.observer.reset()
        self._held[:] = 0.0
        self.u_prev[:] = 0.0
        self.plan: np.ndarray | None = None
        self._sum_clamped = False
        for throttle in self._throttles.values():
            throttle.reset()

    def _zero(self, status: str, t: float, warnings: list[str]) -> StepResult:
        theta_ref = self.reference.setpoint_at(t) if math.isfinite(t) else float('nan')
        self.u_prev[:] = 0.0
        self.plan = None
        self.tde.invalidate()
        self._held[core.HELD_GIVEN] = 0.0
        return StepResult(np.zeros(2), np.zeros(2), status, 0.0, float('nan'), float('nan'),
                          theta_ref, warnings)

    def step(self, sample: JointSample) -> StepResult:
        """One control step for ``sample``; never raises for bad numbers."""
        self.step_count += 1
        try:
            t, theta, thetadot = float(sample.t), float(sample.theta), float(sample.thetadot)
            T1, T2 = float(sample.T1), float(sample.T2)
        except (TypeError, ValueError, AttributeError) as exc:
            self.invalid_count += 1
            return self._zero('invalid_input', float('nan'), [f'sample is not usable: {exc}'])
        isfinite = math.isfinite
        if not (isfinite(t) and isfinite(theta) and isfinite(thetadot) and isfinite(T1)
                and isfinite(T2)):
            self.invalid_count += 1
            return self._zero('invalid_input', t if isfinite(t) else float('nan'),
                              [f'sample has non-finite values {[t, theta, thetadot, T1, T2]}: '
                               'zero heating'])
        try:
            return self._step(t, theta, thetadot, T1, T2)
        except Exception as exc:  # noqa: BLE001 - a control loop must get an answer every sample
            self.fallback_count += 1
            return self._zero('fallback', t, [f'control step failed ({type(exc).__name__}: '
                                              f'{exc}); zero heating'])

    def _step(self, t: float, theta: float, thetadot: float, T1: float, T2: float) -> StepResult:
        reference = self.reference
        refs, scheduled = reference.sample(t)   # the schedule's clamp looks at this window
        warnings: list[str] = []
        schedule = reference.schedule
        if schedule is not None and self.target.taken != (schedule.kind, scheduled):
            warning = self.target.take(schedule.kind, scheduled, self._limited_model,
                                       reference.largest_angle, self._dT_max)
            if warning:
                warnings.append(warning)
        tde, est, mpc, target = self.tde, self.kappa_estimator, self.mpc, self.target
        found, failure = self._found, None
        if getattr(mpc.backend, 'direct', None) is not self._state_direct:
            self._bind_state()
        if self._state is not None:     # one compiled call: the step, DAQP's solve, the move
            stiffness = math.nan if target.stiffness is None else target.stiffness
            (attention, kappa, held, duty1, duty2, power1, power2, solve_time, command,
             kappa_std, theta_now) = core.step_direct_call(
                self._state, theta, thetadot, T1, T2, stiffness, target.stiffness_term,
                target.T_s, refs)
            if attention and int(attention) & core.FAILED:
                failure = (f'daqp exit flag {int(found[core.EXIT_FLAG])}'
                           if found[core.REFUSED] < 0.0 else
                           mpc.refusal_message(int(found[core.REFUSED]), found[core.VIOLATION]))
            else:
                self.plan = self._plan
        else:
            arrays = self._step_arrays()   # before_qp's order (step_core.STATE_FIELDS)
            found[:core.EXIT_FLAG] = core.before_qp(
                arrays[0], theta, thetadot, T1, T2, *arrays[1:19], target.stiffness is not None,
                target.stiffness_term, target.T_s, refs[1:], *arrays[19:])
            sol = mpc.solve_prepared()
            solve_time, kappa, held = sol.solve_time_s, found[core.KAPPA], found[core.HELD0]
            theta_now, kappa_std = float(refs[0]), est.std
            command = float(target.stiffness_command(theta_now))
            found[core.REFUSED] = 0.0 if sol.ok else -1.0
            if sol.ok:
                plan = self._plan
                core.clip_into(np.ascontiguousarray(sol.u, dtype=float), mpc.lb, mpc.ub, plan)
                self.plan = plan
                duty1, duty2, power1, power2 = core.take_plan(self._core, plan, self.u_prev,
                                                              tde.xu, tde.has, self._held)
            else:
                failure = sol.message
            attention = core.attention(found, self._dT_max)
        if attention:
            bits = int(attention)
            # a clipped sum that was clipped before says nothing while its throttle is quiet
            if not (bits == core.CLIPPED and self._sum_clamped
                    and self._throttles['sum'].quiet(t)):
                self._found_warnings(bits, t, T1, T2, refs[1:], warnings)
        else:
            self._sum_clamped = False
        if failure is None:
            status = 'ok'
        else:
            status = 'fallback'
            self.plan = self._fallback_plan(failure, warnings)
            duty1, duty2, power1, power2 = core.take_plan(self._core, self.plan, self.u_prev,
                                                          tde.xu, tde.has, self._held)
        return StepResult(np.array((duty1, duty2)), np.array((power1, power2)), status,
                          solve_time, held, command, theta_now, warnings, kappa, kappa_std)

    def _found_warnings(self, bits: int, t: float, T1: float, T2: float, theta_ref: np.ndarray,
                        warnings: list[str]) -> None:
        """Say what the step found (``self._found``, :func:`step_core.attention`'s ``bits``)."""
        found, T_amb = self._found.tolist(), self.model.T_amb
        if bits & core.ESTIMATORS:
            self._estimator_warnings(int(found[core.FLAGS]), t, T1 - T_amb, T2 - T_amb, warnings)
        if bits & (core.ANGLE | core.CLIPPED) or self._sum_clamped:
            self._sum_warnings(t, theta_ref, found[core.KAPPA], found[core.LO0], found[core.HI0],
                               found[core.WANTED0], found[core.HELD0], warnings)
        if bits & core.HOT and self._throttles['hot'].due(t):
            self._warn_hot([found[core.OVER1] != 0.0, found[core.OVER2] != 0.0], (T1, T2),
                           (found[core.DT1], found[core.DT2]), warnings)

    def _estimator_warnings(self, flags: int, t: float, rise1: float, rise2: float,
                            warnings: list[str]) -> None:
        """Count and say the restarts :func:`step_core.before_qp` made (its ``flags``)."""
        if flags & core.OBSERVER_RESTARTED:
            self.observer.restarted(rise1, rise2)
            warnings.append(f't={t:.3f} s: {self.observer.reset_reason}')
        if flags & core.TDE_RESET:
            self.tde.beyond_bound()
            warnings.append(f't={t:.3f} s: {self.tde.reset_reason}')

    def _warn_hot(self, over: list[bool], readings: tuple[float, float],
                  observed: tuple[float, float], warnings: list[str]) -> None:
        """Say which bundle's reading [degC] (observed rise [degC]) is at ``T_max - margin``."""
        m = self.model
        hot = ', '.join(f'bundle {i + 1} reading {readings[i]:.2f} degC (observed '
                        f'{m.T_amb + observed[i]:.2f} degC)' for i in range(2) if over[i])
        warnings.append(f'{hot} at or above T_max - margin ({m.T_max - self.margin:.1f} degC): '
                        'heating cut back to hold (repeats at most every 5 s)')

    def _fallback_plan(self, message: str, warnings: list[str]) -> np.ndarray:
        """Return the previous plan shifted by one sample in the bounds (none: zero heating)."""
        self.fallback_count += 1
        warnings.append(f'QP failed ({message}); safe fallback input')
        if self.plan is not None:
            plan = np.concatenate([self.plan[2:], self.plan[-2:]])
        else:
            plan = np.zeros(2 * self.N)
        core.clip_into(plan, self.mpc.lb, self.mpc.ub, plan)
        return plan

    def _sum_warnings(self, t: float, theta_ref: np.ndarray, kappa: float, lo0: float,
                      hi0: float, wanted: float, held: float, warnings: list[str]) -> None:
        """
        Say when the next sample's angle or sum target is out of what the bundles can hold.

        ``lo0``, ``hi0`` [degC]: the sums the bundles can hold at the next previewed angle,
        ``wanted`` the target there and ``held`` what it was clipped to. Warns when the target
        starts being clamped, in N m/rad too, and again while it stays clamped on a new stiffness
        command or a 5 % kappa change (at most every 10 s); an angle that needs more than a
        bundle may rise, at most every 10 s.
        """
        dT_max = self._dT_max
        if lo0 > dT_max and self._throttles['angle'].due(t):
            warnings.append(f'angle setpoint {math.degrees(theta_ref[0]):.2f} deg needs a '
                            f'temperature difference of {lo0:.1f} degC (with the estimated '
                            f'load), more than the {dT_max:.1f} degC a bundle may rise below '
                            'T_max - margin: not reachable, the joint is held as close as the '
                            'limits allow')
        is_clamped = abs(held - wanted) > 1e-9
        if is_clamped and not self._throttles['sum'].quiet(t):
            k_cmd = self.target.stiffness_command(theta_ref[0])
            if self._throttles['sum'].due(t, self._sum_clamped, k_cmd, kappa):
                warnings.append(sum_clamp_warning(self.model, kappa, wanted, (lo0, hi0), held,
                                                  k_cmd))
        self._sum_clamped = is_clamped
