"""
``mpc_controller``: one :meth:`scp_ros.control.controller.JointController.step` per sample.

A sample is a ``joint_states`` message plus both temperatures with the same header stamp (any
arrival order); if they do not come within ``mpc_controller.pairing_wait`` the newest ones are
used. Each step publishes exactly one ``pwm_cmd`` and one ``controller/state``. Setpoints:
``setpoint/angle``, ``setpoint/stiffness``, ``setpoint/temperature_offset`` (std_msgs/Float64)
and ``setpoint/trajectory`` (preview; an extra column ``<joint>/temperature_offset`` or
``<joint>/stiffness`` carries a time-tagged schedule so lockstep runs repeat). Stale sensor data
gives zero heating and ERROR diagnostics until fresh data returns. Dynamic ``mpc.*`` parameters
can be changed with ``ros2 param set``.

A ``joint_states`` stamp that is not after the previous one or jumps more than
``mpc_controller.max_sample_gap`` periods ahead (a device reboot, lost samples, a second source)
resets the pairing buffers and the controller's estimators, with a WARN; a temperature stream
going back restarts its buffer. An exception in any callback gives a zero ``pwm_cmd``, ERROR
on /diagnostics and the node carries on (:class:`~scp_ros.nodes.runtime.GuardedNode`, 'recover').
"""
from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from .diagnostics import (diagnostic_status, ERROR, OK, PacedDiagnostics, publish_diagnostics,
                          ReadyReporter, WARN)
from .node_parameters import SchemaParameters
from .qos import COMMAND_QOS, STREAM_PUB_QOS, StreamSubscription
from .runtime import ManagedNode
from ..control.controller import JointController, STATUS_CODES
from ..control.joint_sample import JointSample
from ..control.sample_clock import SampleClock

MAX_ANGLE = math.pi  # rad: a setpoint beyond half a turn is a mistake, not a target
SCHEDULE_KINDS = ('temperature_offset', 'stiffness')


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class MpcController(ManagedNode):
    """
    The MPC controller as a lifecycle node.

    Configure builds the controller, only an active one steps and publishes commands,
    deactivating sends one zero command and stops stepping.
    """

    ON_CALLBACK_ERROR = 'recover'   # the loop keeps answering (zero heating), control resumes
    SECTION = 'mpc_controller'

    def __init__(self):
        super().__init__('mpc_controller')
        self.params = SchemaParameters(self, ['', 'model', 'mpc', 'mpc_controller'],
                                       on_change=self._on_params)
        v = self.params.values
        self.controller: JointController | None = None   # built by configure
        self.Ts = 1.0 / v['sample_rate']
        self.sim_time = self.get_parameter('use_sim_time').value
        self.joint_name = v['joint_name']
        self.temps: list[dict[int, float]] = [{}, {}]   # stamp ns -> degC, newest few
        self.newest_temp: list[tuple[int, float] | None] = [None, None]
        # stamp ns, theta, thetadot, rx
        self.pending: tuple[int, float, float, float] | None = None
        self.last_joint_rx = None
        self.newest_joint_ns = 0       # stamp of the newest joint_states sample [ns]
        self.last_step_end = None
        self.last_t: float | None = None   # s, stamp of the newest joint_states sample
        self.estimator_resets = (0, 0)
        self.sample_clock = SampleClock(self.Ts, v['mpc_controller.max_sample_gap'])
        # The newest trajectory (absolute times [s], angles [rad]); each step hands the controller
        # its horizon window of it, exactly as the offline runner does.
        self.trajectory: tuple[np.ndarray, np.ndarray] | None = None
        self.preview_steps = np.zeros(1)
        self.schedule: tuple[str, np.ndarray, np.ndarray] | None = None
        self.schedule_value = None
        self.have_setpoint = False
        self.last_scalar: dict[str, float] = {}
        self.counters = {'steps': 0, 'deadline_misses': 0, 'unpaired_samples': 0,
                         'stale_zero_commands': 0, 'rejected_setpoints': 0, 'invalid_samples': 0,
                         'fallbacks': 0, 'time_jumps': 0, 'other_joint_messages': 0,
                         'inactive_samples': 0}
        self.last = {'status': 'waiting for samples', 'solve_time_s': 0.0, 'max_solve_time_s': 0.0,
                     'step_time_s': 0.0, 'max_step_time_s': 0.0}
        self.error = ''
        self.stale = False
        self.pub_cmd = self.create_publisher(Float64MultiArray, 'pwm_cmd', STREAM_PUB_QOS)
        self.pub_state = self.create_publisher(Float64MultiArray, 'controller/state',
                                               STREAM_PUB_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        self.joint_sub = StreamSubscription(self, JointState, 'joint_states', self._on_joint)
        self.temp_subs = [StreamSubscription(self, Temperature, f'bundle_{i + 1}/temperature',
                                             lambda m, i=i: self._on_temperature(i, m))
                          for i in (0, 1)]
        self.create_subscription(Float64, 'setpoint/angle', self._on_angle, COMMAND_QOS)
        self.create_subscription(Float64, 'setpoint/stiffness',
                                 lambda m: self._on_scalar('stiffness', m.data), COMMAND_QOS)
        self.create_subscription(Float64, 'setpoint/temperature_offset',
                                 lambda m: self._on_scalar('temperature_offset', m.data),
                                 COMMAND_QOS)
        self.create_subscription(JointTrajectory, 'setpoint/trajectory', self._on_trajectory,
                                 COMMAND_QOS)
        self.subs_in = [self.joint_sub, *self.temp_subs]
        self.ready_reporter = ReadyReporter(self, self.ready, self._diagnostics)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        # one-shot: armed by a joint_states sample still waiting for its temperatures
        self.pairing_timer = self.create_timer(max(v['mpc_controller.pairing_wait'], 1e-4),
                                               self._pairing_expired, clock=wall)
        self.pairing_timer.cancel()
        # outgoing messages, filled in place each step (building a message costs more than the
        # step)
        self.msg_cmd = Float64MultiArray()
        self.msg_state = Float64MultiArray()
        self.create_timer(0.05, self._check_stale, clock=wall)
        self.diagnostics = PacedDiagnostics(self, self._diagnostics)

    def configure(self) -> None:
        """Build the controller from the current parameters (and a warm-up step)."""
        v = self.params.values
        self.controller = JointController(v)
        self._warm_up(v)
        self.preview_steps = self.Ts * np.arange(self.controller.N + 1)
        self.trajectory = self.schedule = self.schedule_value = None
        self.have_setpoint = False

    def cleanup(self) -> None:
        self.controller = None

    @staticmethod
    def _warm_up(values) -> None:
        """One step on a throw-away controller, so the first real step meets its deadline."""
        scratch = JointController(values)
        T = values['model.T_amb']
        scratch.set_temperature_offset(10.0)
        scratch.step(JointSample(0.0, 0.0, 0.0, T, T))

    def _on_params(self, changed) -> None:
        mpc = {k: v for k, v in changed.items() if k.startswith('mpc.')}
        if mpc and self.controller is not None:
            self.controller.update(mpc)
            self.get_logger().info(f'parameters changed: {mpc}')

    # -- setpoints -----------------------------------------------------------------------------
    def _unconfigured(self, what: str) -> bool:
        """Return True (and refuse the setpoint by name) while there is no controller to use."""
        if self.controller is not None:
            return False
        self._reject(f'{what} ignored: mpc_controller is {self.lifecycle_state} '
                     '(configure it first)')
        return True

    def _reject(self, text: str) -> None:
        self.counters['rejected_setpoints'] += 1
        self.error = text
        self.get_logger().error(text)

    def _on_angle(self, msg: Float64) -> None:
        if self._unconfigured('setpoint/angle'):
            return
        theta = msg.data
        if not math.isfinite(theta) or abs(theta) > MAX_ANGLE:
            self._reject(f'setpoint/angle {theta!r} rad rejected (must be finite, |angle| <= pi); '
                         'previous setpoint kept')
            return
        # its time lets the controller extrapolate a stream (mpc.reference_prediction): the
        # sample it belongs to, i.e. the newest joint_states stamp, or the clock if that is later
        # (in lockstep the clock may not advance between two setpoints; samples do)
        t = max(self.get_clock().now().nanoseconds, self.newest_joint_ns) * 1e-9
        self.controller.set_angle(theta, t)
        self.trajectory = None
        self.have_setpoint = True
        if self.last_scalar.get('angle') != theta:      # repeated setpoints are not news
            self.get_logger().info(f'angle setpoint {math.degrees(theta):.3f} deg')
        self.last_scalar['angle'] = theta

    def _on_scalar(self, kind: str, value: float) -> None:
        if self._unconfigured(f'setpoint/{kind}'):
            return
        try:
            warning = self._apply_schedule_value(kind, value)
        except ValueError as exc:
            self._reject(f'setpoint/{kind} {value!r} rejected: {exc}; previous setpoint kept')
            return
        self.schedule = None   # a scalar replaces the trajectory's schedule
        if self.last_scalar.get(kind) != value:
            self.get_logger().info(f'{kind} setpoint {value:g}'
                                   + (f' ({warning})' if warning else ''))
        self.last_scalar[kind] = value

    def _apply_schedule_value(self, kind: str, value: float) -> str | None:
        if kind == 'stiffness':
            warning = self.controller.set_stiffness(value)
        else:
            if not math.isfinite(value):
                raise ValueError('not a finite number')
            warning = self.controller.set_temperature_offset(value)
        self.schedule_value = (kind, value)
        if warning:
            self.get_logger().warn(warning, throttle_duration_sec=5.0)
        return warning

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        if self._unconfigured('setpoint/trajectory'):
            return
        try:
            names = list(msg.joint_names)
            if self.joint_name not in names:
                raise ValueError(f"joint_names {names} do not contain '{self.joint_name}'")
            if not msg.points:
                raise ValueError('no points')
            t0 = _ns(msg.header.stamp)
            if t0 == 0:
                t0 = self.get_clock().now().nanoseconds
            # Integer nanoseconds first: every message gives the same float for the same instant.
            times = np.array([(t0 + _ns(p.time_from_start)) * 1e-9 for p in msg.points])
            cols = np.array([list(p.positions) for p in msg.points], dtype=float)
            if cols.shape != (len(msg.points), len(names)):
                raise ValueError(f'every point needs {len(names)} positions')
            if not np.all(np.isfinite(times)):
                raise ValueError('non-finite times')
            if np.any(np.diff(times) <= 0.0):
                raise ValueError('time_from_start must be strictly increasing')
            schedule = None
            for kind in SCHEDULE_KINDS:
                name = f'{self.joint_name}/{kind}'
                if name in names:
                    values = cols[:, names.index(name)]
                    if not np.all(np.isfinite(values)):
                        raise ValueError(f"non-finite values in column '{name}'")
                    if kind == 'stiffness':
                        if not np.all(values > 0.0):
                            raise ValueError(f"column '{name}' must be positive [N m/rad], got "
                                             f'{float(np.min(values))!r}')
                        if self.controller.model.kappa == 0.0:
                            raise ValueError(f"column '{name}': model.kappa is 0, stiffness is "
                                             'not set by the temperature sum')
                    schedule = (kind, times, values)
            angles = cols[:, names.index(self.joint_name)]
            if not np.all(np.isfinite(angles)):
                raise ValueError(f"non-finite positions in column '{self.joint_name}'")
            if np.any(np.abs(angles) > MAX_ANGLE):
                raise ValueError('positions beyond +-pi rad')
        except ValueError as exc:
            self._reject(f'setpoint/trajectory rejected: {exc}; previous setpoint kept')
            return
        self.trajectory = (times, angles)
        if schedule is not None:
            self.schedule = schedule
        self.have_setpoint = True

    # -- samples -------------------------------------------------------------------------------
    def _on_temperature(self, i: int, msg: Temperature) -> None:
        ns = _ns(msg.header.stamp)
        buf = self.temps[i]
        newest = self.newest_temp[i]
        if newest is not None and ns <= newest[0]:
            # one stream from one publisher arrives in order: its clock restarted (a device
            # reboot) or a second source publishes; what the buffer holds is of another clock
            buf.clear()
            self.newest_temp[i] = None
        buf[ns] = msg.temperature
        if len(buf) > 20:
            del buf[min(buf)]
        if self.newest_temp[i] is None or ns >= self.newest_temp[i][0]:
            self.newest_temp[i] = (ns, msg.temperature)
        if self.pending is not None and all(self.pending[0] in b for b in self.temps):
            self._step_pending()

    def _on_joint(self, msg: JointState) -> None:
        names = list(msg.name)
        if self.joint_name not in names:   # a robot-wide joint_states carrying other joints only
            self.counters['other_joint_messages'] += 1
            return
        if not self.active:                # lifecycle: only an active controller steps
            self.counters['inactive_samples'] += 1
            return
        rx = time.monotonic()
        self.last_joint_rx = rx
        if self.pending is not None:          # the previous sample never got its temperatures
            self._step_pending(paired=False)
        try:
            idx = names.index(self.joint_name)
            theta, thetadot = float(msg.position[idx]), float(msg.velocity[idx])
        except IndexError:
            self.counters['invalid_samples'] += 1
            self.error = (f"joint_states without position/velocity of '{self.joint_name}': "
                          f'{msg.name}')
            self.get_logger().error(self.error, throttle_duration_sec=1.0)
            return
        ns = _ns(msg.header.stamp)
        jump = self.sample_clock.check(ns * 1e-9)
        if jump is not None:
            self._time_jump(jump, ns)
        self.last_t = ns * 1e-9
        self.pending = (ns, theta, thetadot, rx)
        self.newest_joint_ns = ns   # after a time jump too: the stamp the next setpoints belong to
        if all(self.pending[0] in b for b in self.temps):
            self._step_pending()
        else:
            self.pairing_timer.reset()

    def _time_jump(self, why: str, ns: int) -> None:
        """
        Handle a break of the joint_states clock: nothing paired across it belongs together.

        Temperatures stamped after this sample (the old clock) are dropped, the estimators reset.
        """
        self.counters['time_jumps'] += 1
        for i, buf in enumerate(self.temps):
            for stamp in [s for s in buf if s > ns]:
                del buf[stamp]
            if self.newest_temp[i] is not None and self.newest_temp[i][0] > ns:
                self.newest_temp[i] = None
        self.controller.reset()
        self.error = f'joint_states {why}: pairing buffers and estimators reset'
        self.get_logger().warn(self.error, throttle_duration_sec=1.0)

    def _pairing_expired(self) -> None:
        self.pairing_timer.cancel()
        if self.pending is not None:
            self._step_pending(paired=False)

    def _step_pending(self, paired: bool = True) -> None:
        ns, theta, thetadot, rx = self.pending
        self.pending = None
        self.pairing_timer.cancel()
        t = ns * 1e-9
        if paired:
            T1, T2 = self.temps[0][ns], self.temps[1][ns]
            stale_temps = False
        else:
            self.counters['unpaired_samples'] += 1
            newest = self.newest_temp
            if newest[0] is None or newest[1] is None:
                T1 = T2 = float('nan')
                stale_temps = True
            else:
                T1, T2 = newest[0][1], newest[1][1]
                age = t - min(newest[0][0], newest[1][0]) * 1e-9
                stale_temps = age > self.params['mpc_controller.sensor_timeout']
        if self.trajectory is not None:
            times = t + self.preview_steps
            self.controller.set_trajectory(times, np.interp(times, *self.trajectory),
                                           validate=False)
        if self.schedule is not None:
            kind, times, values = self.schedule
            value = float(np.interp(t, times, values))
            if self.schedule_value != (kind, value):
                try:
                    self._apply_schedule_value(kind, value)
                except ValueError as exc:
                    self.schedule = None
                    self._reject(f'setpoint/trajectory {kind} {value!r} at t = {t:.3f} s '
                                 f'rejected: {exc}; schedule dropped, previous setpoint kept')
        if stale_temps:
            self.stale = True
            self.error = ('temperatures missing or older than '
                          f"{self.params['mpc_controller.sensor_timeout']} s: zero heating")
            self.get_logger().error(self.error, throttle_duration_sec=1.0)
            self._publish(t, np.zeros(2), np.zeros(2), float('nan'), float('nan'), float('nan'),
                          0.0, 'invalid_input')
            self.counters['stale_zero_commands'] += 1
        else:
            if self.stale:
                self.get_logger().info('fresh sensor data again: control resumed')
            self.stale = False
            res = self.controller.step(JointSample(t, theta, thetadot, T1, T2))
            for w in res.warnings:
                self.get_logger().warn(w, throttle_duration_sec=5.0)
            resets = (self.controller.tde_resets, self.controller.observer_resets)
            if resets != self.estimator_resets:
                self.estimator_resets = resets
                self.error = (f'estimate beyond what the physics allows at t = {t:.3f} s: TDE '
                              f'reset {resets[0]}x, observer restarted {resets[1]}x so far (see '
                              f'the log)')
            self._publish(t, res.duty, res.power, res.theta_reference, res.temperature_sum_target,
                          res.stiffness_command, res.solve_time_s, res.status)
            self.last['solve_time_s'] = res.solve_time_s
            self.last['max_solve_time_s'] = max(self.last['max_solve_time_s'], res.solve_time_s)
            if res.status == 'fallback':
                self.counters['fallbacks'] += 1
            if res.status == 'invalid_input':
                self.counters['invalid_samples'] += 1
        self.counters['steps'] += 1
        end = time.monotonic()
        self.last_step_end = end
        step_time = end - rx
        self.last['step_time_s'] = step_time
        self.last['max_step_time_s'] = max(self.last['max_step_time_s'], step_time)
        if step_time > self.params['mpc_controller.deadline_fraction'] * self.Ts:
            self.counters['deadline_misses'] += 1
        self.diagnostics.after_sample()

    def _publish(self, t, duty, power, theta_ref, sum_target, stiffness_cmd, solve_time,
                 status) -> None:
        self.last['status'] = status
        # the command first: it is what the loop waits for
        self.msg_cmd.data = [float(duty[0]), float(duty[1])]
        self.pub_cmd.publish(self.msg_cmd)
        c = self.controller
        self.msg_state.data = [float(t), float(theta_ref), float(sum_target), float(stiffness_cmd),
                               float(power[0]), float(power[1]), float(solve_time),
                               float(STATUS_CODES[status]), float(c.kappa),
                               float(c.kappa_estimator.std), float(c.kappa_estimator.excited),
                               float(c.predicting)]
        self.pub_state.publish(self.msg_state)

    def _check_stale(self) -> None:
        """
        Send zero heating when no joint_states came for sensor_timeout after the last command.

        Wall clock only: in sim time a lockstep plant holds still until answered (its own timeout
        covers a dead loop), and an extra command would answer the wrong sample.
        """
        if (self.sim_time or self.last_joint_rx is None or self.pending is not None
                or not self.active):
            return
        since = max(self.last_joint_rx, self.last_step_end or 0.0)
        if time.monotonic() - since > self.params['mpc_controller.sensor_timeout']:
            if not self.stale:
                timeout = self.params['mpc_controller.sensor_timeout']
                self.error = f'no joint_states for {timeout} s: zero heating'
                self.get_logger().error(self.error)
            self.stale = True
            self.counters['stale_zero_commands'] += 1
            t = self.get_clock().now().nanoseconds * 1e-9
            self._publish(t, np.zeros(2), np.zeros(2), float('nan'), float('nan'), float('nan'),
                          0.0, 'invalid_input')
            self.last_step_end = time.monotonic()

    def ready(self) -> bool:
        """Sensor inputs and the command output matched, and a setpoint (when waited for)."""
        return (self.active and all(sub.get_publisher_count() > 0 for sub in self.subs_in)
                and self.pub_cmd.get_subscription_count() > 0
                and (self.have_setpoint or not self.params['mpc_controller.wait_for_setpoint']))

    def _diagnostics(self) -> None:
        c = self.counters
        ctl = self.controller
        if ctl is None:
            level, message = WARN, 'not configured'
        elif self.stale:
            level, message = ERROR, self.error
        elif self.last_joint_rx is None:
            level, message = WARN, 'waiting for joint_states'
        elif (c['deadline_misses'] or c['fallbacks'] or c['rejected_setpoints'] or c['time_jumps']
              or ctl.tde_resets or ctl.observer_resets):
            level, message = WARN, self.error or f"last step: {self.last['status']}"
        else:
            level, message = OK, f"last step: {self.last['status']}"
        level, message = self.guard_status(*self.lifecycle_status(level, message))
        values = {'lifecycle_state': self.lifecycle_state,
                  'solver': ctl.solver if ctl else '', 'solver_status': self.last['status'],
                  'solve_time_s': f"{self.last['solve_time_s']:.6f}",
                  'max_solve_time_s': f"{self.last['max_solve_time_s']:.6f}",
                  'step_time_s': f"{self.last['step_time_s']:.6f}",
                  'max_step_time_s': f"{self.last['max_step_time_s']:.6f}",
                  'sensor_watchdog': 'tripped' if self.stale else 'ok',
                  'fallback_count': ctl.fallback_count if ctl else 0,
                  'tde_resets': ctl.tde_resets if ctl else 0,
                  'observer_resets': ctl.observer_resets if ctl else 0,
                  'have_setpoint': self.have_setpoint, 'ready': self.ready(), **c,
                  **self.guard_values(), **self._estimate_diagnostics()}
        publish_diagnostics(self, self.pub_diag, [diagnostic_status(self, level, message, values)])

    def fault_output(self) -> None:
        """
        Drop the sample in hand, reset the estimators and send a zero pwm_cmd.

        Called after an exception or a lifecycle deactivate/cleanup; the estimators' last pair
        was never completed.
        """
        self.pending = None
        self.pairing_timer.cancel()
        if self.controller is not None:
            self.controller.reset()
        t = self.last_t if self.last_t is not None else self.get_clock().now().nanoseconds * 1e-9
        self._publish(t, np.zeros(2), np.zeros(2), float('nan'), float('nan'), float('nan'),
                      0.0, 'invalid_input')

    def _estimate_diagnostics(self) -> dict:
        """
        Return the kappa estimate and scalar-setpoint prediction.

        With them goes the line that keeps the estimate.
        """
        c = self.controller
        e = c.kappa_estimator
        return {'kappa_estimation': bool(self.params['mpc.kappa_estimation']),
                'kappa': f'{c.kappa:.4f}', 'kappa_fit': f'{e.fit:.4f}',
                'kappa_std': f'{e.std:.4f}',
                'kappa_excited': e.excited, 'kappa_at_bound': e.at_bound,
                'kappa_keep': f'model.kappa: {c.kappa:.4f}  (in the params file for the next run)',
                'reference_prediction': c.predicting, 'reference_steps': c.predictor.steps}

    def safe_stop(self) -> None:
        """Zero heating as the last command."""
        try:
            t = self.get_clock().now().nanoseconds * 1e-9
            self._publish(t, np.zeros(2), np.zeros(2), float('nan'), float('nan'), float('nan'),
                          0.0, 'invalid_input')
        except Exception:  # noqa: BLE001 - context may already be gone
            pass


def main(args=None) -> int:
    from .runtime import run
    return run(MpcController, args)


if __name__ == '__main__':
    raise SystemExit(main())
