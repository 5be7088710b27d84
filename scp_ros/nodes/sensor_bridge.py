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
"""
from __future__ import annotations

from dataclasses import replace
import time

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger

from .diagnostics import (diagnostic_status, ERROR, OK, PacedDiagnostics, publish_diagnostics,
                          ReadyReporter, WARN)
from .node_parameters import SchemaParameters
from .qos import COMMAND_QOS, STREAM_PUB_QOS, StreamSubscription
from .runtime import ManagedNode
from .stamps import to_stamp
from ..hardware.bridge import FrameError, SampleProcessor
from ..layouts import DeviceSample, Duties
from ..safety.layer import SafetyLayer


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
        self.processor: SampleProcessor | None = None   # configure builds these three
        self.safety: SafetyLayer | None = None
        self.link = None
        self.joint_name = v['joint_name']
        self.variance = v['bridge.temperature_variance']
        self.frames = 0
        self.dropped_frames = 0
        self.dropped_commands = 0
        self.watchdog_trips = 0
        self.last_error = ''
        self.t_sample = None          # s, time of the newest frame
        self.last_command = None      # monotonic s of the newest pwm_cmd
        self.last_sent = None
        self.active_at_send: tuple[str, ...] = ()
        self.timed_out = False
        self.pub_joint = self.create_publisher(JointState, 'joint_states', STREAM_PUB_QOS)
        # outgoing messages, filled in place each sample (building one costs more than the work)
        self.msg_joint = JointState(name=[self.joint_name])
        self.msg_temp = [Temperature(variance=self.variance) for _ in (1, 2)]
        for i, m in enumerate(self.msg_temp, start=1):
            m.header.frame_id = f'{self.joint_name}/bundle_{i}'
        self.msg_pwm = Float64MultiArray()
        self.pub_temp = [self.create_publisher(Temperature, f'bundle_{i}/temperature',
                                               STREAM_PUB_QOS) for i in (1, 2)]
        self.pub_pwm = self.create_publisher(Float64MultiArray, 'device/pwm', STREAM_PUB_QOS)
        # pwm_cmd's payload is checked by the safety layer (it counts each kind of drop)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        self.sub_cmd = StreamSubscription(self, Float64MultiArray, Duties.TOPIC, self._on_command)
        self.create_service(Trigger, '~/reset', self._on_reset)
        self.create_service(SetBool, '~/enable', self._on_enable)
        self.ready_reporter = ReadyReporter(self, self.ready, self._diagnostics)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if self.serial:
            self.device_watchdog_samples = 0
            self.device_flags = 0  # of the newest sample frame
            self.device_trip_samples = 0
            self.device_clamp_samples = 0
            self.device_clock_offset: float | None = None
            self.create_timer(min(0.01, 0.25 / v['sample_rate']), self._poll_serial, clock=wall)
        else:
            self.sub_frame = StreamSubscription(self, Float64MultiArray, DeviceSample.TOPIC,
                                                self._on_frame)
        self.create_timer(1.0 / v['sensor_bridge.watchdog_rate'], self._watchdog, clock=wall)
        self.diagnostics = PacedDiagnostics(self, self._diagnostics)

    def configure(self) -> None:
        """Calibration, safety layer and (serial) the link from the current parameters."""
        v = self.params.values
        self.processor = SampleProcessor.from_values(v)
        self.safety = SafetyLayer(v, armed=v['sensor_bridge.start_armed'])
        self.last_command = None
        self.timed_out = False
        if self.serial:
            from ..hardware.serial_link import SerialLink
            self.link = SerialLink(v)
            self.device_clock_offset = None

    def cleanup(self) -> None:
        if self.link is not None:
            self.link.close()
        self.processor = self.safety = self.link = None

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
        from ..hardware.protocol import (FLAG_CLAMPED, FLAG_SENSOR_1_FAULT, FLAG_SENSOR_2_FAULT,
                                         FLAG_TRIP_1, FLAG_TRIP_2, FLAG_WATCHDOG)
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
                self._send([0.0, 0.0])
        for frame in frames:
            if frame.flags & FLAG_WATCHDOG:
                self.device_watchdog_samples += 1
            self.device_trip_samples += bool(frame.flags & (FLAG_TRIP_1 | FLAG_TRIP_2))
            self.device_clamp_samples += bool(frame.flags & FLAG_CLAMPED)
            trips = FLAG_TRIP_1 | FLAG_TRIP_2
            if frame.flags & trips and not self.device_flags & trips:
                self.diagnostics.now()
            self.device_flags = frame.flags
            if frame.flags & (FLAG_WATCHDOG | FLAG_TRIP_1 | FLAG_TRIP_2):
                self.safety.device_held_off()   # the monitor's model: no heating assured then
            if frame.flags & (FLAG_SENSOR_1_FAULT | FLAG_SENSOR_2_FAULT):
                self.safety.observe(frame.ir1, frame.ir2, self._now())  # nan: zero heating at once
            sample = DeviceSample.from_array(frame.as_list())
            self._process_frame(
                replace(sample, t=sample.t + self._device_clock_offset(frame.t)).to_array())
        if rebooted:
            # the frames above came before the reboot (the link holds back later ones): from
            # the next frame on the device clock restarts, so does the velocity filter
            self.device_clock_offset = None
            self.processor = SampleProcessor.from_values(self.params.values)
        if frames and not self.sim_time:
            # Wall clock: answer every sample, so a trip (command timeout, cut-off) reaches the
            # device within one sample and the device watchdog only fires if this node dies.
            self._send(self.safety.output(self._now()))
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
        if self.processor is not None:     # unconfigured: nothing to calibrate with
            self._process_frame(msg.data)

    def _process_frame(self, data) -> None:
        try:
            s = self.processor.process(data)
        except FrameError as exc:
            self.dropped_frames += 1
            self.last_error = f'dropped device frame: {exc}'
            self.get_logger().error(self.last_error, throttle_duration_sec=1.0)
            return
        self.frames += 1
        self.t_sample = s.t
        stamp = to_stamp(s.t)
        for pub, m, T in zip(self.pub_temp, self.msg_temp, (s.T1, s.T2)):
            m.header.stamp = stamp
            m.temperature = T
            pub.publish(m)
        js = self.msg_joint
        js.header.stamp = stamp
        js.position = [s.theta]
        js.velocity = [s.thetadot]
        self.pub_joint.publish(js)
        self.safety.observe(s.T1, s.T2, self._now(), s.theta)
        if self.last_command is None:
            self.last_command = self._now()   # the watchdog counts from the first sample

    def _on_command(self, msg: Float64MultiArray) -> None:
        if self.safety is None:            # unconfigured: no output at all
            return
        now = self._now()
        self.safety.set_commanders(self.sub_cmd.get_publisher_count(), now)
        error = self.safety.command(list(msg.data), now)
        if error is not None:
            self.dropped_commands += 1
            self.last_error = error
            self.get_logger().error(error, throttle_duration_sec=1.0)
        self._log_warnings()
        self.last_command = self._now()
        self.timed_out = False
        self._send(self.safety.output(now))
        self.diagnostics.after_sample()

    def _on_reset(self, request, response):
        """
        Serve ~/reset: clear the latched trips unless a cause persists.

        On the serial backend the device is asked to clear its own over-temperature trips too (it
        refuses while a bundle is still hot, and its sample flags show the result).
        """
        if self.safety is None:
            response.success = False
            response.message = f'not configured (lifecycle {self.lifecycle_state})'
            return response
        ok, text = self.safety.reset(self._now())
        if ok and self.serial and self.link.send_reset(3):
            text += '; reset frame sent to the device (its trip flags tell whether it cleared)'
        (self.get_logger().info if ok else self.get_logger().warn)(text)
        self._after_service()
        response.success, response.message = ok, text
        return response

    def _on_enable(self, request, response):
        """~/enable: arm (true) or disarm (false) heating."""
        if self.safety is None:
            response.success = False
            response.message = f'not configured (lifecycle {self.lifecycle_state})'
            return response
        text = self.safety.arm(bool(request.data), self._now())
        self.get_logger().info(text)
        self._after_service()
        response.success, response.message = True, text
        return response

    def _after_service(self) -> None:
        """
        Send a changed state to the device now on the wall clock.

        In lockstep each duty answers a sample: the next command carries it.
        """
        self._log_warnings()
        if not self.sim_time and self.last_sent is not None:
            self._send(self.safety.output(self._now()))
        self.diagnostics.now()

    def _send(self, duty) -> None:
        """Duties to the device; zero unless the lifecycle node is active."""
        duty = [float(d) for d in duty] if self.active else [0.0, 0.0]
        self.last_sent = duty
        self.active_at_send = self.safety.active if self.safety is not None else ()
        if self.serial:
            # False while disconnected: the device holds its outputs off
            if self.link is not None:
                self.link.write_duty(*duty)
        else:
            self.msg_pwm.data = Duties(*duty).to_array()
            self.pub_pwm.publish(self.msg_pwm)

    def _log_warnings(self) -> None:
        for text in self.safety.pop_warnings():
            self.get_logger().warn(text)

    def _watchdog(self) -> None:
        if self.safety is None:
            return
        self.safety.set_commanders(self.sub_cmd.get_publisher_count(), self._now())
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
            self._send([0.0, 0.0])
            # Once per timeout period (wall clock) or per new sample (sim time) from here on.
            self.last_command = now - timeout if not self.sim_time else now - timeout + 1e-9
        elif not self.sim_time:
            # Wall clock: safety trips (sensor timeout, cut-off) act between commands too: send
            # when what limits the output changed since the last send (re-evaluating the thermal
            # cap on the same reading is no news). In lockstep every output answers a sample, so
            # only commands and the timeout send.
            out = self.safety.output(self._now())
            if self.last_sent is not None and self.safety.active != self.active_at_send:
                self._send(out)
        self._log_warnings()

    def ready(self) -> bool:
        """
        Tell whether the bridge is ready for the graph to start.

        Topic backend: the device's frames and command input are matched. Serial: always (a
        virtual device only opens its port once the graph is ready; the link reconnects).
        """
        if not self.active:
            return False
        if self.serial:
            return True
        return (self.sub_frame.get_publisher_count() > 0
                and self.pub_pwm.get_subscription_count() > 0)

    def _diagnostics(self) -> None:
        if self.safety is None:
            level, message = self.guard_status(*self.lifecycle_status(OK, ''))
            publish_diagnostics(self, self.pub_diag, [diagnostic_status(
                self, level, message, {'lifecycle_state': self.lifecycle_state, 'ready': False,
                                       **self.guard_values()})])
            return
        s_level, s_message, counters = self.safety.status()
        level = max(int(s_level), ERROR if self.timed_out else OK,
                    WARN if (self.dropped_frames or self.dropped_commands) else OK)
        guard_level, guard_message = self.guard_status(OK, '')
        values = {'frames': self.frames, 'dropped_frames': self.dropped_frames,
                  'dropped_commands': self.dropped_commands, 'watchdog_trips': self.watchdog_trips,
                  'command_timed_out': self.timed_out, 'safety': s_message,
                  'armed': self.safety.armed,
                  'pwm_cmd_publishers': self.sub_cmd.get_publisher_count(),
                  'latched': '; '.join(self.safety.latched()),
                  'duty_sent': self.last_sent, 'ready': self.ready(),
                  **{f'safety.{k}': c for k, c in counters.items()}, **self.guard_values()}
        # what limits the output now comes first; a past error (e.g. a dropped frame) after it
        message = ('command timeout: zero heating' if self.timed_out
                   else s_message if s_level != OK else self.last_error or s_message)
        hardware = 'backend topic'
        if self.serial:
            hardware = f'backend serial {self.link.port_name}'
            from ..hardware.serial_link import device_protection_status
            values.update({'link_state': self.link.state,
                           'device_watchdog_samples': self.device_watchdog_samples,
                           'device': self.link.device.name if self.link.device else '',
                           'device_flags': self.device_flags,
                           'device_trip_samples': self.device_trip_samples,
                           'device_clamp_samples': self.device_clamp_samples,
                           'device_trip_limit': self.link.device_trip_limit,
                           'device_ceiling': self.link.device_ceiling,
                           **{f'link.{k}': c for k, c in self.link.all_counters().items()}})
            d_level, d_message = device_protection_status(self.device_flags, self.link.device)
            if d_level > level or (d_level == level and d_level > OK):
                level, message = max(level, d_level), d_message
            if self.link.state != 'connected':
                level = ERROR
                message = (f'device disconnected ({self.link.state}): zero heating; '
                           f'{self.last_error}')
        if guard_level > level:
            level, message = guard_level, guard_message
        level, message = self.lifecycle_status(level, message)
        values['lifecycle_state'] = self.lifecycle_state
        publish_diagnostics(self, self.pub_diag,
                            [diagnostic_status(self, level, message, values, hardware)])

    def fault_output(self) -> None:
        """
        Send zero duties to the device after an exception or a lifecycle deactivate/cleanup.

        The next command goes through the safety layer as usual.
        """
        self._send([0.0, 0.0])

    def safe_stop(self) -> None:
        """Zero heating on the device before the node goes away."""
        try:
            self._send([0.0, 0.0])
        except Exception:  # noqa: BLE001 - context may already be gone
            pass
        if self.link is not None:
            self.link.close()


def main(args=None) -> int:
    from .runtime import run
    return run(SensorBridge, args)


if __name__ == '__main__':
    raise SystemExit(main())
