"""
``mpc_controller``: one :meth:`scp_ros.control.controller.JointController.step` per sample.

A sample is a ``joint_states`` message plus both temperatures with the same header stamp (any
arrival order); if they do not come within ``mpc_controller.pairing_wait`` the newest ones are
used. Each step publishes exactly one ``pwm_cmd`` and one ``controller/state``. Setpoints:
``setpoint/angle``, ``setpoint/stiffness``, ``setpoint/temperature_offset`` (std_msgs/Float64),
``setpoint/trajectory`` (the angle's preview) and ``setpoint/schedule`` (a time-tagged stiffness or
T_s schedule, :class:`scp_ros.layouts.Schedule`, so lockstep runs repeat). Stale sensor data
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
from .messages import schedule_from_message
from .node_parameters import SchemaParameters
from .qos import COMMAND_QOS, STREAM_PUB_QOS, StreamSubscription
from .runtime import ManagedNode
from .step_timing import StepTiming
from ..control.controller import JointController
from ..control.controller_state import step_state, zero_heating_state
from ..control.controller_status import status_values
from ..control.joint_sample import JointSample
from ..control.sample_clock import SampleClock
from ..control.sample_pairing import SamplePairing
from ..layouts import ControllerState, Duties, SCHEDULE_QUANTITIES, SCHEDULE_TOPIC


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
        self.pairing = SamplePairing()     # holds the newest sample: (theta, thetadot, rx)
        self.last_joint_rx = None
        self.newest_joint_ns: int | None = None    # stamp of the newest joint_states sample [ns]
        self.last_step_end = None
        self.estimator_resets = (0, 0)
        self.sample_clock = SampleClock(self.Ts, v['mpc_controller.max_sample_gap'])
        self.have_setpoint = False
        self.last_scalar: dict[str, float] = {}
        self.counters = {'steps': 0, 'deadline_misses': 0, 'unpaired_samples': 0,
                         'stale_zero_commands': 0, 'rejected_setpoints': 0, 'invalid_samples': 0,
                         'fallbacks': 0, 'time_jumps': 0, 'other_joint_messages': 0,
                         'inactive_samples': 0}
        self.last = {'status': 'waiting for samples'}
        self.timing = StepTiming()
        self.error = ''
        self.stale = False
        self.pub_cmd = self.create_publisher(Float64MultiArray, Duties.TOPIC, STREAM_PUB_QOS)
        self.pub_state = self.create_publisher(Float64MultiArray, ControllerState.TOPIC,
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
        self.create_subscription(Float64MultiArray, SCHEDULE_TOPIC, self._on_schedule,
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
        # its time lets the controller extrapolate a stream (mpc.reference_prediction): the
        # sample it belongs to, i.e. the newest joint_states stamp, or the clock if that is later
        # (in lockstep the clock may not advance between two setpoints; samples do)
        t = max(self.get_clock().now().nanoseconds, self.newest_joint_ns or 0) * 1e-9
        try:
            self.controller.set_angle(theta, t)
        except ValueError as exc:
            self._reject(f'setpoint/angle rejected: {exc}; previous setpoint kept')
            return
        self.have_setpoint = True
        if self.last_scalar.get('angle') != theta:      # repeated setpoints are not news
            self.get_logger().info(f'angle setpoint {math.degrees(theta):.3f} deg')
        self.last_scalar['angle'] = theta

    def _on_scalar(self, kind: str, value: float) -> None:
        if self._unconfigured(f'setpoint/{kind}'):
            return
        try:   # a scalar replaces the trajectory's schedule
            warning = (self.controller.set_stiffness(value) if kind == 'stiffness'
                       else self.controller.set_temperature_offset(value))
        except ValueError as exc:
            self._reject(f'setpoint/{kind} {value!r} rejected: {exc}; previous setpoint kept')
            return
        if warning:
            self.get_logger().warn(warning, throttle_duration_sec=5.0)
        if self.last_scalar.get(kind) != value:
            self.get_logger().info(f'{kind} setpoint {value:g}'
                                   + (f' ({warning})' if warning else ''))
        self.last_scalar[kind] = value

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
            schedules = [n for n in names
                         if n in {f'{self.joint_name}/{k}' for k in SCHEDULE_QUANTITIES}]
            if schedules:
                raise ValueError(f'column {schedules[0]!r}: a stiffness or T_s schedule goes on '
                                 f'{SCHEDULE_TOPIC}, not in the trajectory')
            angles = cols[:, names.index(self.joint_name)]
            if not np.all(np.isfinite(angles)):
                raise ValueError(f"non-finite positions in column '{self.joint_name}'")
            # checked (times increasing, angles within +-pi); each step takes its horizon's
            # window of it, exactly as the offline runner does
            self.controller.set_trajectory(times, angles)
        except ValueError as exc:
            self._reject(f'setpoint/trajectory rejected: {exc}; previous setpoint kept')
            return
        self.have_setpoint = True

    def _on_schedule(self, msg: Float64MultiArray) -> None:
        if self._unconfigured(SCHEDULE_TOPIC):
            return
        try:
            self.controller.set_schedule(schedule_from_message(msg))
        except ValueError as exc:   # a LayoutError is one
            self._reject(f'{exc}; schedule rejected, previous setpoint kept')

    # -- samples -------------------------------------------------------------------------------
    def _on_temperature(self, i: int, msg: Temperature) -> None:
        self.pairing.add(i, _ns(msg.header.stamp), msg.temperature)
        if self.pairing.ready():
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
        if self.pairing.pending is not None:    # the previous one never got its temperatures
            self._step_pending()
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
        self.pairing.hold(ns, (theta, thetadot, rx))
        self.newest_joint_ns = ns   # after a time jump too: the stamp the next setpoints belong to
        if self.pairing.ready():
            self._step_pending()
        else:
            self.pairing_timer.reset()

    def _time_jump(self, why: str, ns: int) -> None:
        """
        Handle a break of the joint_states clock: nothing paired across it belongs together.

        Temperatures stamped after this sample (the old clock) are dropped, the estimators reset.
        """
        self.counters['time_jumps'] += 1
        self.pairing.drop_after(ns)
        self.controller.reset()
        self.error = f'joint_states {why}: pairing buffers and estimators reset'
        self.get_logger().warn(self.error, throttle_duration_sec=1.0)

    def _pairing_expired(self) -> None:
        self.pairing_timer.cancel()
        if self.pairing.pending is not None:
            self._step_pending()

    def _step_pending(self) -> None:
        ns, (theta, thetadot, rx), T1, T2, paired, stale_temps = self.pairing.take(
            self.params['mpc_controller.sensor_timeout'])
        self.pairing_timer.cancel()
        t = ns * 1e-9
        if not paired:
            self.counters['unpaired_samples'] += 1
        if stale_temps:
            self.stale = True
            self.error = ('temperatures missing or older than '
                          f"{self.params['mpc_controller.sensor_timeout']} s: zero heating")
            self.get_logger().error(self.error, throttle_duration_sec=1.0)
            self._publish_zero(t)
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
            self._publish(res.duty, res.status, step_state(t, res, self.controller))
            self.timing.solved(res.solve_time_s)
            if res.status == 'fallback':
                self.counters['fallbacks'] += 1
            if res.status == 'invalid_input':
                self.counters['invalid_samples'] += 1
        self.counters['steps'] += 1
        self.last_step_end = time.monotonic()
        if self.timing.stepped(self.last_step_end - rx,
                               self.params['mpc_controller.deadline_fraction'] * self.Ts):
            self.counters['deadline_misses'] += 1
        self.diagnostics.after_sample()

    def _publish(self, duty, status: str, state: ControllerState) -> None:
        """Publish ``pwm_cmd`` and then ``controller/state`` of one step (status its name)."""
        self.last['status'] = status
        # the command first: it is what the loop waits for
        self.msg_cmd.data = Duties(float(duty[0]), float(duty[1])).to_array()
        self.pub_cmd.publish(self.msg_cmd)
        self.msg_state.data = state.to_array()
        self.pub_state.publish(self.msg_state)

    def _publish_zero(self, t: float) -> None:
        """Publish zero heating for time ``t`` [s] (nothing trusted to control with)."""
        self._publish(np.zeros(2), 'invalid_input', zero_heating_state(t, self.controller))

    def _check_stale(self) -> None:
        """
        Send zero heating when no joint_states came for sensor_timeout after the last command.

        Wall clock only: in sim time a lockstep plant holds still until answered (its own timeout
        covers a dead loop), and an extra command would answer the wrong sample.
        """
        if (self.sim_time or self.last_joint_rx is None or self.pairing.pending is not None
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
            self._publish_zero(t)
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
        values = {'lifecycle_state': self.lifecycle_state, 'solver_status': self.last['status'],
                  **self.timing.values(), 'sensor_watchdog': 'tripped' if self.stale else 'ok',
                  'have_setpoint': self.have_setpoint, 'ready': self.ready(), **c,
                  **self.guard_values(), **status_values(ctl)}
        publish_diagnostics(self, self.pub_diag, [diagnostic_status(self, level, message, values)])

    def fault_output(self) -> None:
        """
        Drop the sample in hand, reset the estimators and send a zero pwm_cmd.

        Called after an exception or a lifecycle deactivate/cleanup; the estimators' last pair
        was never completed.
        """
        self.pairing.pending = None
        self.pairing_timer.cancel()
        if self.controller is not None:
            self.controller.reset()
        ns = self.newest_joint_ns
        self._publish_zero((self.get_clock().now().nanoseconds if ns is None else ns) * 1e-9)

    def safe_stop(self) -> None:
        """Zero heating as the last command."""
        try:
            t = self.get_clock().now().nanoseconds * 1e-9
            self._publish_zero(t)
        except Exception:  # noqa: BLE001 - context may already be gone
            pass


def main(args=None) -> int:
    from .runtime import run
    return run(MpcController, args)


if __name__ == '__main__':
    raise SystemExit(main())
