"""
One joint of the ``mpc_controller`` node: its controller, sample pairing, setpoints and counters.

Plain Python (no ROS). The node owns one :class:`JointLoop` per joint, hands it the joint's part
of each ``joint_states`` sample, its two temperatures and its setpoints, and publishes the rows
the loops return as one ``pwm_cmd`` and one ``controller/state``. Stale temperatures, an invalid
sample or a missing row of one joint give that joint's row zero heating only; the others step.

``prefix`` is the joint's topic prefix (``'wrist/'``; empty for a single-joint graph), so errors
name the topic the bad input came on. ``logger`` is anything with ``info``/``warn``/``error``
taking ``throttle_duration_sec`` (an rclpy logger, one per joint so throttling is per joint);
``on_error`` receives every error text (the node shows the newest on /diagnostics).
"""
from __future__ import annotations

import math
from typing import Any, Callable, Mapping

import numpy as np

from .controller import JointController
from .controller_state import step_state, zero_heating_state
from .joint_sample import JointSample
from .sample_pairing import SamplePairing
from .setpoints import Trajectory
from ..layouts import ControllerState, Duties, Schedule

# what each joint counts (the node adds its own and shows the sums)
JOINT_COUNTERS = ('unpaired_samples', 'stale_zero_commands', 'rejected_setpoints',
                  'invalid_samples', 'fallbacks')
ZERO = Duties(0.0, 0.0)
OK, WARN, ERROR = 0, 1, 2      # the levels of diagnostic_msgs/DiagnosticStatus


def warm_up(values: Mapping[str, Any]) -> None:
    """One step on a throw-away controller, so the first real step meets its deadline."""
    scratch = JointController(values)
    T = scratch.values['model.T_amb']
    scratch.set_temperature_offset(10.0)
    scratch.step(JointSample(0.0, 0.0, 0.0, T, T))


class JointLoop:
    """One joint's controller and bookkeeping (module docstring)."""

    def __init__(self, name: str, prefix: str, logger: Any,
                 on_error: Callable[[str], None] = lambda text: None):
        self.name = name
        self.prefix = prefix
        self.log = logger
        self.on_error = on_error
        self.controller: JointController | None = None   # built by configure
        self.pairing = SamplePairing()          # holds the joint's sample: (theta, thetadot)
        self.invalid = ''                       # why the held sample has no usable row
        self.counters = dict.fromkeys(JOINT_COUNTERS, 0)
        self.estimator_resets = (0, 0)
        self.status = 'waiting for samples'
        self.error = ''
        self.stale = False
        self.have_setpoint = False
        self.last_scalar: dict[str, float] = {}

    def configure(self, values: Mapping[str, Any]) -> None:
        """Build the controller from this joint's values (and a warm-up step)."""
        self.controller = JointController(values)
        route = getattr(self.controller.mpc.backend, 'route', '')
        if route.startswith('Python API'):      # the same solver, 4-8 us more per step
            self.log.warning(f'{self.name}: DAQP is called through its {route}')
        warm_up(values)
        self.have_setpoint = False

    def cleanup(self) -> None:
        self.controller = None

    def _error(self, text: str) -> None:
        self.error = text
        self.on_error(f'{self.name}: {text}' if self.prefix else text)

    def reject(self, text: str) -> None:
        """Refuse a setpoint by name: counted, logged, shown on /diagnostics."""
        self.counters['rejected_setpoints'] += 1
        self._error(text)
        self.log.error(text)

    # -- setpoints -----------------------------------------------------------------------------
    def set_angle(self, theta: float, t: float) -> None:
        """Take a scalar angle [rad] arriving at sample time ``t`` [s]; a bad one is refused."""
        try:
            self.controller.set_angle(theta, t)
        except ValueError as exc:
            self.reject(f'{self.prefix}setpoint/angle rejected: {exc}; previous setpoint kept')
            return
        self.have_setpoint = True
        if self.last_scalar.get('angle') != theta:      # repeated setpoints are not news
            self.log.info(f'{self.prefix}angle setpoint {math.degrees(theta):.3f} deg')
        self.last_scalar['angle'] = theta

    def set_scalar(self, kind: str, value: float) -> None:
        """Take a scalar ``stiffness`` [N m/rad] or ``temperature_offset`` [degC]."""
        try:   # a scalar replaces the trajectory's schedule
            warning = (self.controller.set_stiffness(value) if kind == 'stiffness'
                       else self.controller.set_temperature_offset(value))
        except ValueError as exc:
            self.reject(f'{self.prefix}setpoint/{kind} {value!r} rejected: {exc}; previous '
                        'setpoint kept')
            return
        if warning:
            self.log.warn(warning, throttle_duration_sec=5.0)
        if self.last_scalar.get(kind) != value:
            self.log.info(f'{self.prefix}{kind} setpoint {value:g}'
                          + (f' ({warning})' if warning else ''))
        self.last_scalar[kind] = value

    def check_trajectory(self, times: np.ndarray, angles: np.ndarray) -> None:
        """Raise ValueError naming this joint's column when its angles cannot be followed."""
        if not np.all(np.isfinite(angles)):
            raise ValueError(f"non-finite positions in column '{self.name}'")
        Trajectory(times, angles)

    def set_trajectory(self, times: np.ndarray, angles: np.ndarray) -> None:
        """Follow ``angles`` [rad] at absolute ``times`` [s] (checked by check_trajectory)."""
        self.controller.set_trajectory(times, angles)
        self.have_setpoint = True

    def set_schedule(self, schedule: Schedule, topic: str) -> None:
        """Follow a stiffness or T_s schedule; a bad one is refused naming ``topic``."""
        try:
            self.controller.set_schedule(schedule)
        except ValueError as exc:
            self.reject(f'{topic}: {exc}; schedule rejected, previous setpoint kept')

    # -- samples -------------------------------------------------------------------------------
    def hold(self, ns: int, theta: float | None, thetadot: float | None,
             invalid: str = '') -> None:
        """
        Hold the joint's part of the sample stamped ``ns`` until its temperatures are in.

        ``invalid`` says why there is none (its row will be zero heating).
        """
        self.invalid = invalid
        self.pairing.hold(ns, (theta, thetadot))

    def ready(self) -> bool:
        """Tell whether the held sample can be stepped (its temperatures in, or it is invalid)."""
        return self.pairing.pending is not None and (bool(self.invalid) or self.pairing.ready())

    def step(self, timeout_s: float) -> tuple[Duties, ControllerState, float]:
        """
        Step the held sample: its duties, state and solve time [s].

        Temperatures missing or older than ``timeout_s`` [s], or an invalid sample, give zero
        heating for this joint.
        """
        ns, (theta, thetadot), T1, T2, paired, stale = self.pairing.take(timeout_s)
        t = ns * 1e-9
        if self.invalid:
            self.counters['invalid_samples'] += 1
            self._error(self.invalid)
            self.log.error(self.invalid, throttle_duration_sec=1.0)
            self.invalid = ''
            self.status = 'invalid_input'
            return ZERO, zero_heating_state(t, self.controller), 0.0
        if not paired:
            self.counters['unpaired_samples'] += 1
        if stale:
            self.mark_stale(f'temperatures missing or older than {timeout_s} s: zero heating')
            return ZERO, zero_heating_state(t, self.controller), 0.0
        if self.stale:
            self.log.info(f'{self.prefix}fresh sensor data again: control resumed')
        self.stale = False
        c = self.controller
        res = c.step(JointSample(t, theta, thetadot, T1, T2))
        for w in res.warnings:
            self.log.warn(w, throttle_duration_sec=5.0)
        resets = (c.tde_resets, c.observer_resets)
        if resets != self.estimator_resets:
            self.estimator_resets = resets
            self._error(f'estimate beyond what the physics allows at t = {t:.3f} s: TDE reset '
                        f'{resets[0]}x, observer restarted {resets[1]}x so far (see the log)')
        if res.status == 'fallback':
            self.counters['fallbacks'] += 1
        if res.status == 'invalid_input':
            self.counters['invalid_samples'] += 1
            self._error('; '.join(res.warnings) or 'invalid sample: zero heating')
        self.status = res.status
        return (Duties(float(res.duty[0]), float(res.duty[1])), step_state(t, res, c),
                res.solve_time_s)

    def mark_stale(self, why: str, again: bool = True) -> None:
        """
        Count a zero command for stale data (``why``), shown as ERROR.

        Logged (throttled) each time, or with ``again`` False only when the joint was not stale.
        """
        if again or not self.stale:
            self._error(why)
            self.log.error(f'{self.prefix}{why}', throttle_duration_sec=1.0)
        self.stale = True
        self.counters['stale_zero_commands'] += 1
        self.status = 'invalid_input'

    def zero(self, t: float) -> tuple[Duties, ControllerState]:
        """Return a zero-heating row at ``t`` [s] (the node's stop or fault, not a step)."""
        return ZERO, zero_heating_state(t, self.controller)

    def reset(self) -> None:
        """Drop the sample in hand and reset the estimators (after a fault or a lifecycle stop)."""
        self.pairing.pending = None
        self.invalid = ''
        if self.controller is not None:
            self.controller.reset()

    def time_jump(self, ns: int) -> None:
        """Forget temperatures after ``ns`` and reset the estimators (the sample clock broke)."""
        self.pairing.drop_after(ns)
        self.controller.reset()

    def health(self) -> tuple[int, str]:
        """
        Return the joint's diagnostic level (0 OK, 1 WARN, 2 ERROR) and message.

        ERROR while its data are stale or its newest sample was invalid; WARN for fallbacks,
        refused setpoints and estimator resets (counted since the start).
        """
        c = self.controller
        if c is None:
            return WARN, 'not configured'
        if self.stale or self.status == 'invalid_input':      # until a good sample comes
            return ERROR, self.error
        if self.status == 'waiting for samples':
            return WARN, 'waiting for joint_states'
        if (self.counters['fallbacks'] or self.counters['rejected_setpoints'] or c.tde_resets
                or c.observer_resets):
            return WARN, self.error or f'last step: {self.status}'
        return OK, f'last step: {self.status}'
