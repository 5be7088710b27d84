"""
``sensor_bridge``: the one boundary between the ROS graph and a device.

Device frames (``device/sample``, :class:`~scp_ros.layouts.DeviceSample`) become
``joint_states`` and ``bundle_{1,2}/temperature`` stamped with the frame's sample time
(calibration and the Kalman velocity estimate of :class:`scp_ros.hardware.bridge.SampleProcessor`).
Each ``pwm_cmd`` goes
through the safety layer and then to the device (``device/pwm``); a watchdog sends zero heating
when commands stop. Backend ``topic`` talks to ``plant_sim`` over ``device/*``; backend ``serial``
talks protocol v2 to a microcontroller (or ``plant_sim``'s virtual device) on ``serial.port``
through :class:`scp_ros.hardware.serial_link.SerialLink`: while the port is gone it is reopened
every ``serial.reconnect_period`` s, nothing heats (the device's own watchdog turns it off), and
the diagnostics say ERROR 'device disconnected'. On the wall clock every sample frame is answered
with the safety layer's output (so a trip reaches the device within one sample). A device
reboot (a version frame while connected) re-syncs the device clock offset and resets the
velocity filter, with a WARN. An exception in any callback sends zero duties to the device,
reports ERROR and the node carries on (:class:`~scp_ros.nodes.runtime.GuardedNode`, 'recover').

Services (std_srvs): ``~/reset`` (Trigger) clears the safety layer's latched trips (cut-off,
sensor faults), refused with the reason while a cause persists; ``~/enable`` (SetBool) arms or
disarms heating (``sensor_bridge.start_armed``, default true). Exactly one commander: while
``pwm_cmd`` has more than one publisher the output is zero and the diagnostics say ERROR.

Several joints (``joints``; the serial backend is one joint's): a
:class:`~scp_ros.hardware.joint_channel.JointChannel` per joint, a row per joint on the array
topics; a fault, trip or refused row of one joint zeroes that joint only, an unreadable message or
no ``pwm_cmd`` at all zeroes every joint; ``~/<joint>/reset`` and ``~/<joint>/enable`` act on one
joint (docs/graph.md, "Several joints").
"""
from __future__ import annotations

from dataclasses import replace
import math
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from .diagnostics import (diagnostic_status, ERROR, joint_diagnostic_status, OK,
                          PacedDiagnostics, publish_diagnostics, ReadyReporter, WARN)
from .messages import fill_values, values_of
from .node_parameters import SchemaParameters
from .qos import COMMAND_QOS, STREAM_PUB_QOS, StreamSubscription
from .runtime import ManagedNode
from .stamps import to_stamp
from ..config.spec import ParamError
from ..hardware.joint_channel import JointChannel, JointChannels
from ..hardware.output_timing import HOLDING_LEAD, OutputTiming
from ..hardware.serial_status import serial_status
from ..layouts import DeviceSample, Duties, LayoutError


KEEPALIVE = 0.1   # s: the longest an unchanged output goes unsent while frames come (wall clock)


class SensorBridge(ManagedNode):
    """
    The bridge between the device and the graph, with the safety layer in between.

    A lifecycle node: configure builds the calibration, the safety layer and (serial) the
    link, which then opens the port and shakes hands; only an active bridge lets heating through
    (inactive: samples are still published, every duty sent is zero); cleanup closes the port.
    """

    ON_CALLBACK_ERROR = 'recover'   # the safety boundary stays up; zero until the next command
    SECTION = 'sensor_bridge'

    def __init__(self):
        super().__init__('sensor_bridge')
        self.params = SchemaParameters(self, ['', 'model', 'bridge', 'sensor_bridge', 'serial',
                                              'safety'])
        v = self.params.values
        self.serial = v['sensor_bridge.backend'] == 'serial'
        self.sim_time = self.get_parameter('use_sim_time').value
        self.joints = self.params.joints              # the array topics' label; () one joint
        self.names = self.params.joint_names()
        if self.serial and len(self.names) > 1:
            raise ParamError("parameter 'sensor_bridge.backend': 'serial' is one joint's device; "
                             f"joints lists {list(self.names)} (use backend 'topic')")
        self.channels: JointChannels | None = None   # configure builds them and the link
        self.link = None
        self.watchdog_trips = 0
        self.last_error = ''
        self.t_sample = None          # s, time of the newest frame
        self.last_command = None      # monotonic s of the newest pwm_cmd
        self.last_sent = None
        self.t_sent = -math.inf       # monotonic s of the newest send
        self.active_at_send: tuple[str, ...] = ()
        self.timed_out = False
        self.pub_joint = self.create_publisher(JointState, 'joint_states', STREAM_PUB_QOS)
        # outgoing messages, filled in place each sample (building one costs more than the work)
        self.msg_joint = JointState(name=list(self.names))
        # two per joint, in joint order; single joint: today's bundle_i/temperature
        self.msg_temp = [Temperature(variance=v['bridge.temperature_variance'])
                         for _ in self.names for _ in (1, 2)]
        self.pub_temp = []
        self.temp_topics = []
        for k, m in enumerate(self.msg_temp):
            joint, i = self.names[k // 2], k % 2 + 1
            m.header.frame_id = f'{joint}/bundle_{i}'
            prefix = f'{joint}/' if self.joints else ''
            self.temp_topics.append(f'{prefix}bundle_{i}/temperature')
            self.pub_temp.append(self.create_publisher(
                Temperature, self.temp_topics[-1], STREAM_PUB_QOS))
        self.msg_pwm = Float64MultiArray()
        self.pub_pwm = self.create_publisher(Float64MultiArray, 'device/pwm', STREAM_PUB_QOS)
        # pwm_cmd's rows are checked by their layout, then each joint's safety layer
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        self.sub_cmd = StreamSubscription(self, Float64MultiArray, Duties.TOPIC, self._on_command)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/enable', self._on_enable)
        for k, joint in enumerate(self.joints):   # one joint's own, with several
            self.create_service(Trigger, f'~/{joint}/reset',
                                lambda req, res, k=k: self._on_reset(req, res, [k]))
            self.create_service(SetBool, f'~/{joint}/enable',
                                lambda req, res, k=k: self._on_enable(req, res, [k]))
        self.ready_reporter = ReadyReporter(self, self.ready, self._diagnostics)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if self.serial:
            self.device_clock_offset: float | None = None
            self.create_timer(min(0.01, 0.25 / v['sample_rate']), self._poll_serial, clock=wall)
        else:
            self.sub_frame = StreamSubscription(self, Float64MultiArray, DeviceSample.TOPIC,
                                                self._on_frame)
        self.create_timer(1.0 / v['sensor_bridge.watchdog_rate'], self._watchdog, clock=wall)
        # wall clock: when outputs go out (OutputTiming); a command's output held back to the
        # next sample goes with it or, when it is late, with this one-shot timer (period set by
        # configure)
        self.timing = OutputTiming()
        self.edge_timer = self.create_timer(1.0, self._send_held, clock=wall)
        self.edge_timer.cancel()
        self.diagnostics = PacedDiagnostics(self, self._diagnostics)

    def configure(self) -> None:
        """Each joint's calibration and safety layer and (serial) the link from the parameters."""
        v = self.params.values
        self.channels = JointChannels(self.joints, [
            JointChannel(j, self.params.joint_values(j), armed=v['sensor_bridge.start_armed'])
            for j in self.names])
        self.last_command = None
        self.timed_out = False
        self.timing = OutputTiming()
        edge = max(ch.safety.edge for ch in self.channels.members)
        self.edge_timer.timer_period_ns = max(int(1e9 * (1.0 + HOLDING_LEAD) * edge), 1_000_000)
        if self.serial:
            from ..hardware.serial_link import SerialLink
            self.link = SerialLink(v)
            self.device_clock_offset = None

    def cleanup(self) -> None:
        if self.link is not None:
            self.link.close()
        self.channels = self.link = None

    def _now(self) -> float:
        """
        Return the time [s] on the clock the safety layer and the command watchdog use.

        The sample clock in sim time (so lockstep runs repeat, and the watchdog holds still while
        a lockstep plant waits for its answer: a zero sent then would answer the wrong sample),
        else the monotonic wall clock.
        """
        if self.sim_time:
            return self.t_sample if self.t_sample is not None else 0.0
        return time.monotonic()

    def _poll_serial(self) -> None:
        """Frames from the serial device; connection changes logged; zero first after a connect."""
        if self.link is None:          # unconfigured: the port stays closed
            return
        was_connected = self.link.state == 'connected'
        frames = self.link.read_frames()
        rebooted = False
        for text in self.link.pop_events():
            if text.startswith('connected'):
                self.get_logger().info(text)
                self.last_error = ''
            elif text.startswith('device rebooted'):
                rebooted = True
                self.last_error = text
                self.get_logger().warn(f'{text}: device clock re-synced, velocity filter reset')
            else:
                self.get_logger().error(text)
                self.last_error = text
        if self.link.state == 'connected' and not was_connected:
            self.device_clock_offset = None
            # in lockstep every duty frame answers a sample: send none unasked
            if not self.sim_time:
                self._send(self._zero())
        channel = self.channels.members[0]   # a serial device is one joint
        for frame in frames:
            if channel.device_report(frame.flags, frame.ir1, frame.ir2, self._now()):
                self.diagnostics.now()   # a device trip began
            sample = DeviceSample.from_array(frame.as_list())
            self._process_frames(
                [replace(sample, t=sample.t + self._device_clock_offset(frame.t)).to_array()])
        if rebooted:
            # the frames above came before the reboot (the link holds back later ones): from
            # the next frame on the device clock restarts, so does the velocity filter
            self.device_clock_offset = None
            channel.restart_velocity()
        if frames and not self.sim_time:
            # Wall clock: answer every sample, so a trip (command timeout, cut-off) reaches the
            # device within one sample and the device watchdog only fires if this node dies.
            self.timing.frame()
            self._send(self._zero() if self.timed_out else self.channels.outputs(self._now()))
            self.timing.sent()
            self._log_warnings()

    def _device_clock_offset(self, t_device: float) -> float:
        """
        Return the offset device clock -> ROS time, fixed at the first frame after each connect.

        Samples keep the device's spacing and are stamped in ROS time like plant_sim's (0 in sim
        time, where the device clock is the sim clock).
        """
        if self.sim_time:
            return 0.0
        if self.device_clock_offset is None:
            self.device_clock_offset = self.get_clock().now().nanoseconds * 1e-9 - t_device
        return self.device_clock_offset

    def _on_frame(self, msg: Float64MultiArray) -> None:
        if self.channels is None:          # unconfigured: nothing to calibrate with
            return
        try:
            rows, why = values_of(msg, DeviceSample, self.joints), ''
        except LayoutError as exc:
            rows, why = None, str(exc)
        self._process_frames(rows, why)
        # not while the watchdog holds the device at zero: commands stopped, heating waits for one
        if not self.sim_time and self.timing.frame() and not self.timed_out:
            self._answer_frame()

    def _process_frames(self, rows, why: str = '') -> None:
        """
        Publish one sample of every joint and give each joint's safety layer its readings.

        ``rows`` holds a frame row per joint (None: the message could not be read, ``why``). A
        refused row: its joint's readings are untrusted (zero heating), its joint_states entries
        nan, its temperatures not published; nothing is published when no row was good.
        """
        samples, errors = self.channels.process(rows, why)
        self._error(errors)
        good = [s for s in samples if s is not None]
        if good:
            self.t_sample = good[0].t
            stamp = to_stamp(self.t_sample)
            for k, (pub, m) in enumerate(zip(self.pub_temp, self.msg_temp)):
                s = samples[k // 2]
                if s is not None:
                    m.header.stamp = stamp
                    m.temperature = s.T2 if k % 2 else s.T1
                    pub.publish(m)
            js = self.msg_joint
            js.header.stamp = stamp
            js.position = [math.nan if s is None else s.theta for s in samples]
            js.velocity = [math.nan if s is None else s.thetadot for s in samples]
            self.pub_joint.publish(js)
        now = self._now()
        if self.timed_out or not self.active:
            # the watchdog holds the device at zero, or an inactive node sends zero, which no
            # safety layer sent: the layers do not count on heating over this sample
            for channel in self.channels.members:
                channel.safety.device_held_off()
        self.channels.observe(samples, now)
        if good and self.last_command is None:
            self.last_command = now   # the watchdog counts from the first sample

    def _on_command(self, msg: Float64MultiArray) -> None:
        if self.channels is None:          # unconfigured: no output at all
            return
        now = self._now()
        publishers = self.sub_cmd.get_publisher_count()
        try:
            rows, why = values_of(msg, Duties, self.joints), ''
        except LayoutError as exc:
            rows, why = None, f'pwm_cmd dropped: {exc}'
        self._error(self.channels.command(rows, publishers, now, why))
        self._log_warnings()
        self.last_command = self._now()
        self.timed_out = False
        timing = self.timing
        if self.sim_time or timing.command(self.channels.at_sample_edge(now, timing.lead)):
            self._send(self.channels.outputs(now))
        elif self.edge_timer.is_canceled():
            # held to the next sample (OutputTiming): at most three edges, should it be late
            self.edge_timer.reset()
        self.diagnostics.after_sample()

    def _answer_frame(self) -> None:
        """
        Compute every joint's output on this frame; send it if it changed or a command waits.

        On the wall clock a frame without a command since the previous one is answered
        (OutputTiming): the thermal cap holds a bundle for one sample, and a commander slower
        than the sample rate would otherwise have its capped duty held for several (before: a
        4.5 Hz commander of [1, 1] took a hot-corner rig to 80.7-80.8 degC, 81.5 offline).
        """
        self.edge_timer.cancel()
        duties = [[float(d) for d in pair] for pair in self.channels.outputs(self._now())]
        # an unchanged output is sent again after KEEPALIVE, so that a device's watchdog (0.25 s
        # in the firmware and plant_sim) does not zero what the safety layers count on
        if (self.timing.must_send() or duties != self.last_sent
                or time.monotonic() - self.t_sent >= KEEPALIVE):
            self._send(duties)
        self.timing.sent()

    def _send_held(self) -> None:
        """Send the output of a command held back at the sample's edge, its frame being late."""
        self.edge_timer.cancel()
        if self.timing.must_send() and self.channels is not None:
            self._send(self.channels.outputs(self._now()))
            self.timing.sent()

    def _error(self, errors: list[str]) -> None:
        """Log refused rows or messages (throttled); the newest is the node's last error."""
        if errors:
            self.last_error = '; '.join(errors)
            self.get_logger().error(self.last_error, throttle_duration_sec=1.0)

    def _zero(self) -> list[list[float]]:
        return [[0.0, 0.0] for _ in self.names]

    def _on_reset(self, request, response, which: list[int] | None = None):
        """
        Serve ~/reset (every joint) or ~/<joint>/reset: clear latched trips unless a cause stays.

        On the serial backend the device is asked to clear its own over-temperature trips too (it
        refuses while a bundle is still hot, and its sample flags show the result).
        """
        if self.channels is None:
            return self._unconfigured(response)
        ok, text = self.channels.reset(which, self._now())
        if ok and self.serial and self.link.send_reset(3):
            text += '; reset frame sent to the device (its trip flags tell whether it cleared)'
        # two call sites: rclpy refuses a log call site whose severity changes between calls
        if ok:
            self.get_logger().info(text)
        else:
            self.get_logger().warn(text)
        self._after_service()
        response.success, response.message = ok, text
        return response

    def _on_enable(self, request, response, which: list[int] | None = None):
        """~/enable (every joint) or ~/<joint>/enable: arm (true) or disarm (false) heating."""
        if self.channels is None:
            return self._unconfigured(response)
        text = self.channels.arm(which, bool(request.data), self._now())
        self.get_logger().info(text)
        self._after_service()
        response.success, response.message = True, text
        return response

    def _unconfigured(self, response):
        response.success = False
        response.message = f'not configured (lifecycle {self.lifecycle_state})'
        return response

    def _after_service(self) -> None:
        """
        Send a changed state to the device now on the wall clock.

        In lockstep each duty answers a sample: the next command carries it.
        """
        self._log_warnings()
        if not self.sim_time and self.last_sent is not None:
            self._send(self.channels.outputs(self._now()))
        self.diagnostics.now()

    def _send(self, duties) -> None:
        """Every joint's duties to the device; zero unless the lifecycle node is active."""
        duties = ([[float(d) for d in pair] for pair in duties] if self.active
                  else self._zero())
        self.last_sent = duties
        self.t_sent = time.monotonic()
        self.active_at_send = self.channels.limits() if self.channels is not None else ()
        if self.serial:
            # False while disconnected: the device holds its outputs off
            if self.link is not None:
                self.link.write_duty(*duties[0])
        else:
            self.pub_pwm.publish(fill_values(self.msg_pwm, duties, self.joints))

    def _log_warnings(self) -> None:
        """Log the safety layers' messages, each at its level (a trip is an error)."""
        logger = self.get_logger()
        for level, text in self.channels.pop_messages():
            # one call per level: rclpy refuses a call site whose severity changes
            if level == ERROR:
                logger.error(text)
            elif level == WARN:
                logger.warn(text)
            else:
                logger.info(text)

    def _watchdog(self) -> None:
        if self.channels is None:
            return
        self.channels.set_commanders(self.sub_cmd.get_publisher_count(), self._now())
        if self.last_command is None:
            return
        timeout = self.params['sensor_bridge.command_timeout']
        now = self._now()
        if now - self.last_command > timeout:
            if not self.timed_out:
                self.timed_out = True
                self.watchdog_trips += 1
                self.last_error = f'no pwm_cmd for {timeout} s: zero heating'
                self.get_logger().error(self.last_error)
                self.diagnostics.now()
            self._send(self._zero())
            # Once per timeout period (wall clock) or per new sample (sim time) from here on.
            self.last_command = now - timeout if not self.sim_time else now - timeout + 1e-9
        elif not self.sim_time:
            # Wall clock: safety trips (sensor timeout, cut-off) act between commands too: send
            # when what limits the output changed since the last send (re-evaluating the thermal
            # cap on the same reading is no news, and a look that is not sent leaves the layer
            # counting on what the device holds). In lockstep every output answers a sample, so
            # only commands and the timeout send.
            self.channels.outputs(now, commit=False)
            if self.last_sent is not None and self.channels.limits() != self.active_at_send:
                self._send(self.channels.outputs(now))
        self._log_warnings()

    def ready(self) -> bool:
        """
        Tell whether the bridge is ready for the graph to start.

        Topic backend: the device's frames and command input are matched. Serial: always (a
        virtual device only opens its port once the graph is ready; the link reconnects). Both:
        every subscription the graph knows of for the joint states and temperatures is matched,
        so a recorder started before the first sample gets it.
        """
        if not self.active:
            return False
        streams = [(self.pub_joint, 'joint_states'), *zip(self.pub_temp, self.temp_topics)]
        if not all(pub.get_subscription_count() >= self.count_subscribers(topic)
                   for pub, topic in streams):
            return False
        if self.serial:
            return True
        return (self.sub_frame.get_publisher_count() > 0
                and self.pub_pwm.get_subscription_count() > 0)

    def _diagnostics(self) -> None:
        if self.channels is None:
            level, message = self.guard_status(*self.lifecycle_status(OK, ''))
            publish_diagnostics(self, self.pub_diag, [diagnostic_status(
                self, level, message, {'lifecycle_state': self.lifecycle_state, 'ready': False,
                                       **self.guard_values()})])
            return
        level, message, values, joints = self.channels.summary(self.last_error, self.last_sent)
        guard_level, guard_message = self.guard_status(OK, '')
        values.update({'watchdog_trips': self.watchdog_trips, 'outputs_held': self.timing.held,
                       'command_timed_out': self.timed_out,
                       'pwm_cmd_publishers': self.sub_cmd.get_publisher_count(),
                       'ready': self.ready(), **self.guard_values()})
        if self.timed_out:
            level, message = ERROR, 'command timeout: zero heating'
        hardware = 'backend topic'
        if self.serial:
            hardware = f'backend serial {self.link.port_name}'
            channel = self.channels.members[0]
            level, message, serial_values = serial_status(
                self.link, channel.device_flags, channel.device_counts, level, message,
                self.last_error)
            values.update(serial_values)
        if guard_level > level:
            level, message = guard_level, guard_message
        level, message = self.lifecycle_status(level, message)
        values['lifecycle_state'] = self.lifecycle_state
        statuses = [diagnostic_status(self, level, message, values, hardware)]
        statuses += [joint_diagnostic_status(self, ch.name, *self.lifecycle_status(lv, msg),
                                             vals, hardware) for ch, lv, msg, vals in joints]
        publish_diagnostics(self, self.pub_diag, statuses)

    def fault_output(self) -> None:
        """
        Send zero duties to the device after an exception or a lifecycle deactivate/cleanup.

        The next command goes through the safety layer as usual.
        """
        self._send(self._zero())

    def safe_stop(self) -> None:
        """Zero heating on the device before the node goes away."""
        try:
            self._send(self._zero())
        except Exception:  # noqa: BLE001 - context may already be gone
            pass
        if self.link is not None:
            self.link.close()


def main(args=None) -> int:
    from .runtime import refuse_arguments, run
    refuse_arguments('sensor_bridge', __doc__, args)
    return run(SensorBridge, args)


if __name__ == '__main__':
    raise SystemExit(main())
