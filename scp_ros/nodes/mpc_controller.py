"""
``mpc_controller``: one :class:`~scp_ros.control.joint_loop.JointLoop` step per joint per sample.

A sample is a ``joint_states`` message plus both temperatures of every joint with the same header
stamp (any arrival order); if they do not come within ``mpc_controller.pairing_wait`` the newest
ones are used. Each sample publishes exactly one ``pwm_cmd`` and one ``controller/state`` (while
something subscribes to it) with a row per joint (:func:`scp_ros.layouts.pack_rows`; a single
joint: today's arrays). Setpoints per joint (``<joint>/`` before each name with ``joints``, none
for a single joint):
``setpoint/angle``, ``setpoint/stiffness``, ``setpoint/temperature_offset`` (std_msgs/Float64)
and ``setpoint/schedule`` (a time-tagged stiffness or T_s schedule,
:class:`scp_ros.layouts.Schedule`, so lockstep runs repeat); ``setpoint/trajectory`` (the angles'
preview) carries any subset of the joints. Stale sensor data or an invalid sample of a joint
gives that joint zero heating and ERROR diagnostics until fresh data returns; the others keep
stepping. Dynamic ``mpc.*`` parameters can be changed with ``ros2 param set``; ``J.mpc.*``
reaches joint J's controller only. The per-joint bookkeeping is
:class:`scp_ros.control.joint_loop.JointLoop`.

A ``joint_states`` stamp that is not after the previous one or jumps more than
``mpc_controller.max_sample_gap`` periods ahead (a device reboot, lost samples, a second source)
resets the pairing buffers and the controllers' estimators, with a WARN; a temperature stream
going back restarts its buffer. An exception in any callback gives a zero ``pwm_cmd``, ERROR
on /diagnostics and the node carries on (:class:`~scp_ros.nodes.runtime.GuardedNode`, 'recover').
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64, Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from .diagnostics import (diagnostic_status, ERROR, joint_diagnostic_status, PacedDiagnostics,
                          publish_diagnostics, ReadyReporter, WARN)
from .messages import fill_rows, schedule_from_message
from .node_parameters import SchemaParameters
from .qos import COMMAND_QOS, STREAM_PUB_QOS, StreamSubscription
from .runtime import ManagedNode
from .step_timing import StepTiming
from ..config.schema import joint_of
from ..control.controller_status import status_values
from ..control.joint_loop import JOINT_COUNTERS, JointLoop
from ..control.sample_clock import SampleClock
from ..control.trajectory_columns import joint_columns
from ..layouts import ControllerState, Duties, SCHEDULE_TOPIC


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class MpcController(ManagedNode):
    """
    The MPC controller as a lifecycle node.

    Configure builds the controllers, only an active one steps and publishes commands,
    deactivating sends one zero command and stops stepping.
    """

    ON_CALLBACK_ERROR = 'recover'   # the loop keeps answering (zero heating), control resumes
    SECTION = 'mpc_controller'

    def __init__(self):
        super().__init__('mpc_controller')
        self.params = SchemaParameters(self, ['', 'model', 'mpc', 'mpc_controller'],
                                       on_change=self._on_params)
        v = self.params.values
        self.Ts = 1.0 / v['sample_rate']
        self.sim_time = self.get_parameter('use_sim_time').value
        self.joints = self.params.joints            # () for a single joint: today's topics
        single = not self.joints
        logger = self.get_logger()
        self.loops = [JointLoop(j, '' if single else f'{j}/',
                                logger if single else logger.get_child(j), self._set_error)
                      for j in self.params.joint_names()]
        self.last_joint_rx = None
        self.pending_rx = None               # receive time of the sample waiting to be stepped
        self.newest_joint_ns: int | None = None    # stamp of the newest joint_states sample [ns]
        self.last_step_end = None
        self.sample_clock = SampleClock(self.Ts, v['mpc_controller.max_sample_gap'])
        self.counters = {'steps': 0, 'deadline_misses': 0, 'rejected_setpoints': 0,
                         'time_jumps': 0, 'other_joint_messages': 0, 'inactive_samples': 0}
        self.timing = StepTiming()
        self.error = ''
        self.pub_cmd = self.create_publisher(Float64MultiArray, Duties.TOPIC, STREAM_PUB_QOS)
        self.pub_state = self.create_publisher(Float64MultiArray, ControllerState.TOPIC,
                                               STREAM_PUB_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        self.joint_sub = StreamSubscription(self, JointState, 'joint_states', self._on_joint)
        self.temp_subs = [StreamSubscription(self, Temperature,
                                             f'{loop.prefix}bundle_{i + 1}/temperature',
                                             lambda m, loop=loop, i=i:
                                             self._on_temperature(loop, i, m))
                          for loop in self.loops for i in (0, 1)]
        for loop in self.loops:
            self._subscribe_setpoints(loop)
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

    def _subscribe_setpoints(self, loop: JointLoop) -> None:
        """Subscribe the joint's scalar setpoints and its schedule (``<joint>/setpoint/...``)."""
        p = loop.prefix
        for kind in ('angle', 'stiffness', 'temperature_offset'):
            self.create_subscription(Float64, f'{p}setpoint/{kind}',
                                     lambda m, k=kind: self._on_scalar(loop, k, m.data),
                                     COMMAND_QOS)
        self.create_subscription(Float64MultiArray, f'{p}{SCHEDULE_TOPIC}',
                                 lambda m: self._on_schedule(loop, m), COMMAND_QOS)

    @property
    def controller(self):
        """Return the controller of a single-joint graph (None before configure or with joints)."""
        return self.loops[0].controller if len(self.loops) == 1 else None

    @property
    def pairing(self):
        """Return the sample pairing of a single-joint graph's joint (the first with joints)."""
        return self.loops[0].pairing

    def configure(self) -> None:
        """Build every joint's controller from its values (and a warm-up step each)."""
        for loop in self.loops:
            loop.configure(self.params.joint_values(loop.name))

    def cleanup(self) -> None:
        for loop in self.loops:
            loop.cleanup()

    def _on_params(self, changed) -> None:
        """Pass ``mpc.*`` changes on: a shared key to every joint, ``J.mpc.*`` to J only."""
        by_joint: dict[str, dict] = {}
        for name, value in changed.items():
            joint, base = joint_of(name, self.joints)
            if base.startswith('mpc.'):
                for loop in self.loops:
                    if joint in (None, loop.name):
                        by_joint.setdefault(loop.name, {})[base] = value
        for loop in self.loops:
            if loop.name in by_joint and loop.controller is not None:
                loop.controller.update(by_joint[loop.name])
                self.get_logger().info(f'parameters changed: {by_joint[loop.name]}'
                                       + (f' ({loop.name})' if self.joints else ''))

    def _set_error(self, text: str) -> None:
        self.error = text

    # -- setpoints -----------------------------------------------------------------------------
    def _unconfigured(self, loop: JointLoop | None, what: str) -> bool:
        """Return True (and refuse the setpoint by name) while there is no controller to use."""
        if all(lp.controller is not None for lp in self.loops):
            return False
        text = f'{what} ignored: mpc_controller is {self.lifecycle_state} (configure it first)'
        if loop is None:
            self._reject(text)
        else:
            loop.reject(text)
        return True

    def _reject(self, text: str) -> None:
        self.counters['rejected_setpoints'] += 1
        self.error = text
        self.get_logger().error(text)

    def _on_scalar(self, loop: JointLoop, kind: str, value: float) -> None:
        if self._unconfigured(loop, f'{loop.prefix}setpoint/{kind}'):
            return
        if kind != 'angle':
            loop.set_scalar(kind, value)
            return
        # an angle's time lets the controller extrapolate a stream (mpc.reference_prediction): the
        # sample it belongs to, i.e. the newest joint_states stamp, or the clock if that is later
        # (in lockstep the clock may not advance between two setpoints; samples do)
        loop.set_angle(value, max(self.get_clock().now().nanoseconds,
                                  self.newest_joint_ns or 0) * 1e-9)

    def _on_trajectory(self, msg: JointTrajectory) -> None:
        if self._unconfigured(None, 'setpoint/trajectory'):
            return
        try:
            t0 = _ns(msg.header.stamp)
            if t0 == 0:
                t0 = self.get_clock().now().nanoseconds
            # Integer nanoseconds first: every message gives the same float for the same instant.
            times = np.array([(t0 + _ns(p.time_from_start)) * 1e-9 for p in msg.points])
            angles = joint_columns(msg.joint_names, times, [p.positions for p in msg.points],
                                   [loop.name for loop in self.loops])
            mine = [loop for loop in self.loops if loop.name in angles]
            # every column checked before any is taken: a trajectory is taken whole or not at
            # all; each step takes its horizon's window of it, as the offline runner does
            for loop in mine:
                loop.check_trajectory(times, angles[loop.name])
        except ValueError as exc:
            self._reject(f'setpoint/trajectory rejected: {exc}; previous setpoint kept')
            return
        for loop in mine:
            loop.set_trajectory(times, angles[loop.name])

    def _on_schedule(self, loop: JointLoop, msg: Float64MultiArray) -> None:
        topic = f'{loop.prefix}{SCHEDULE_TOPIC}'
        if self._unconfigured(loop, topic):
            return
        try:
            schedule = schedule_from_message(msg)
        except ValueError as exc:   # a LayoutError is one
            loop.reject(f'{exc}; schedule rejected, previous setpoint kept')
            return
        loop.set_schedule(schedule, topic)

    # -- samples -------------------------------------------------------------------------------
    def _on_temperature(self, loop: JointLoop, i: int, msg: Temperature) -> None:
        loop.pairing.add(i, _ns(msg.header.stamp), msg.temperature)
        if loop.ready() and self._all_ready():   # the other joints only once this one is
            self._step_pending()

    def _all_ready(self) -> bool:
        return all(loop.ready() for loop in self.loops)

    def _on_joint(self, msg: JointState) -> None:
        names = list(msg.name)
        if not any(loop.name in names for loop in self.loops):
            self.counters['other_joint_messages'] += 1   # a robot-wide topic: others' joints
            return
        if not self.active:                # lifecycle: only an active controller steps
            self.counters['inactive_samples'] += 1
            return
        rx = time.monotonic()
        self.last_joint_rx = rx
        if self.pending_rx is not None:    # the previous one never got its temperatures
            self._step_pending()
        ns = _ns(msg.header.stamp)
        jump = self.sample_clock.check(ns * 1e-9)
        if jump is not None:
            self._time_jump(jump, ns)
        for loop in self.loops:
            try:
                idx = names.index(loop.name)
                loop.hold(ns, float(msg.position[idx]), float(msg.velocity[idx]))
            except (ValueError, IndexError):
                loop.hold(ns, None, None, 'joint_states without position/velocity of '
                                          f"'{loop.name}': {msg.name}: zero heating")
        self.pending_rx = rx
        self.newest_joint_ns = ns   # after a time jump too: the stamp the next setpoints belong to
        if self._all_ready():
            self._step_pending()
        else:
            self.pairing_timer.reset()

    def _time_jump(self, why: str, ns: int) -> None:
        """
        Handle a break of the joint_states clock: nothing paired across it belongs together.

        Temperatures stamped after this sample (the old clock) are dropped, the estimators reset.
        """
        self.counters['time_jumps'] += 1
        for loop in self.loops:
            loop.time_jump(ns)
        self.error = f'joint_states {why}: pairing buffers and estimators reset'
        self.get_logger().warn(self.error, throttle_duration_sec=1.0)

    def _pairing_expired(self) -> None:
        self.pairing_timer.cancel()
        if self.pending_rx is not None:
            self._step_pending()

    def _step_pending(self) -> None:
        """Step every joint's held sample and publish the one command and state of them all."""
        self.pairing_timer.cancel()
        rx, self.pending_rx = self.pending_rx, None
        timeout = self.params['mpc_controller.sensor_timeout']
        duties, states, solve_s = [], [], 0.0
        for loop in self.loops:
            duty, state, solve = loop.step(timeout)
            duties.append(duty)
            states.append(state)
            solve_s += solve
        self._publish(duties, states)
        self.timing.solved(solve_s)
        self.counters['steps'] += 1
        self.last_step_end = time.monotonic()
        if self.timing.stepped(self.last_step_end - rx,
                               self.params['mpc_controller.deadline_fraction'] * self.Ts):
            self.counters['deadline_misses'] += 1
        self.diagnostics.after_sample()

    def _publish(self, duties: list[Duties], states: list[ControllerState]) -> None:
        """Publish ``pwm_cmd`` and then ``controller/state`` of one sample, a row per joint."""
        # the command first: it is what the loop waits for; the state is for recorders and
        # plots only: not built and sent without a subscriber
        self.pub_cmd.publish(fill_rows(self.msg_cmd, duties, self.joints))
        if self.pub_state.get_subscription_count():
            self.pub_state.publish(fill_rows(self.msg_state, states, self.joints))

    def _publish_zero(self, t: float) -> None:
        """Publish zero heating of every joint for time ``t`` [s]."""
        rows = [loop.zero(t) for loop in self.loops]
        self._publish([d for d, _ in rows], [s for _, s in rows])

    def _check_stale(self) -> None:
        """
        Send zero heating when no joint_states came for sensor_timeout after the last command.

        Wall clock only: in sim time a lockstep plant holds still until answered (its own timeout
        covers a dead loop), and an extra command would answer the wrong sample.
        """
        if (self.sim_time or self.last_joint_rx is None or self.pending_rx is not None
                or not self.active):
            return
        since = max(self.last_joint_rx, self.last_step_end or 0.0)
        timeout = self.params['mpc_controller.sensor_timeout']
        if time.monotonic() - since > timeout:
            for loop in self.loops:
                loop.mark_stale(f'no joint_states for {timeout} s: zero heating', again=False)
            self._publish_zero(self.get_clock().now().nanoseconds * 1e-9)
            self.last_step_end = time.monotonic()

    def ready(self) -> bool:
        """Sensor inputs and the command output matched, and setpoints (when waited for)."""
        return (self.active and all(sub.get_publisher_count() > 0 for sub in self.subs_in)
                and self.pub_cmd.get_subscription_count() > 0
                and (all(loop.have_setpoint for loop in self.loops)
                     or not self.params['mpc_controller.wait_for_setpoint']))

    # -- diagnostics ---------------------------------------------------------------------------
    def _summary(self) -> tuple[int, str]:
        """Return the node's level and message: its worst joint's, or its own warnings'."""
        healths = [loop.health() for loop in self.loops]
        level, message = max(healths, key=lambda h: h[0])
        waiting = [loop.name for loop in self.loops if not loop.have_setpoint]
        if level < ERROR and waiting and self.params['mpc_controller.wait_for_setpoint']:
            # not ready (plant_sim waits for it in lockstep) until every joint has a setpoint
            of = f" of {', '.join(waiting)}" if self.joints else ''
            return WARN, (f'waiting for a setpoint{of} (mpc_controller.wait_for_setpoint): '
                          'not ready')
        c = self.counters
        if level < WARN and (c['deadline_misses'] or c['rejected_setpoints'] or c['time_jumps']):
            level = WARN
        if level == ERROR and self.joints:
            return level, '; '.join(f'{loop.name}: {m}' for loop, (lv, m) in
                                    zip(self.loops, healths) if lv == ERROR)
        if level == ERROR or (level == WARN and message.startswith('last step')):
            return level, self.error or message      # the newest error says what happened
        return level, message

    def _diagnostics(self) -> None:
        """
        Publish the node's status and, with ``joints``, one per joint (``<node>: <joint>``).

        A single joint's figures are in the node's status, as before there were joints.
        """
        totals = {k: sum(loop.counters[k] for loop in self.loops) for k in JOINT_COUNTERS}
        totals['rejected_setpoints'] += self.counters['rejected_setpoints']
        level, message = self.guard_status(*self.lifecycle_status(*self._summary()))
        stale = any(loop.stale for loop in self.loops)
        values = {'lifecycle_state': self.lifecycle_state,
                  'solver_status': '/'.join(loop.status for loop in self.loops),
                  **self.timing.values(), 'sensor_watchdog': 'tripped' if stale else 'ok',
                  'have_setpoint': all(loop.have_setpoint for loop in self.loops),
                  'ready': self.ready(), **self.counters, **totals, **self.guard_values()}
        if not self.joints:
            values.update(status_values(self.loops[0].controller))
        out = [diagnostic_status(self, level, message, values)]
        out += [joint_diagnostic_status(self, loop.name, *self.lifecycle_status(*loop.health()), {
            'joint': loop.name, 'solver_status': loop.status,
            'sensor_watchdog': 'tripped' if loop.stale else 'ok',
            'have_setpoint': loop.have_setpoint, **loop.counters,
            **status_values(loop.controller)}) for loop in (self.loops if self.joints else ())]
        publish_diagnostics(self, self.pub_diag, out)

    def fault_output(self) -> None:
        """
        Drop the samples in hand, reset the estimators and send a zero pwm_cmd.

        Called after an exception or a lifecycle deactivate/cleanup; the estimators' last pair
        was never completed.
        """
        self.pending_rx = None
        self.pairing_timer.cancel()
        for loop in self.loops:
            loop.reset()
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
    from .runtime import refuse_arguments, run
    refuse_arguments('mpc_controller', __doc__, args)
    return run(MpcController, args)


if __name__ == '__main__':
    raise SystemExit(main())
