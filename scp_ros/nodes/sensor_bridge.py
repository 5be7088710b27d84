"""``sensor_bridge``: the one boundary between the ROS graph and a device.

Device frames ``[t_s, counts, ir_1, ir_2]`` become ``joint_states`` and
``bundle_{1,2}/temperature`` stamped with the frame's sample time (calibration and the Kalman
velocity estimate of :class:`scp_ros.bridge.SampleProcessor`). Each ``pwm_cmd`` goes through the
safety layer and then to the device (``device/pwm``); a watchdog sends zero heating when commands
stop. Backend ``topic`` talks to ``plant_sim`` over ``device/*``.
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64MultiArray

from ..bridge import FrameError, SampleProcessor
from ..params import ParamError, schema
from .common import (COMMAND_QOS, ERROR, OK, SENSOR_QOS, STREAM_PUB_QOS, WARN, SchemaParameters,
                     diagnostic_status, publish_diagnostics, to_stamp)


class CommandCheck:
    """What the bridge does with a command when :mod:`scp_ros.safety` is not installed: drop
    non-finite or wrongly sized commands (error), clamp to [0, 1] (warning). Same interface as
    ``SafetyLayer``."""

    def __init__(self, values):
        self.duty = np.zeros(2)
        self.drops = 0
        self.clamps = 0
        self._warnings: list[str] = []
        self._message = 'no command yet'

    def command(self, data, now: float) -> str | None:
        data = list(data)
        if len(data) != 2:
            self.drops += 1
            return f'pwm_cmd must have 2 duties, got {len(data)}: {data}; dropped'
        if not all(np.isfinite(data)):
            self.drops += 1
            return f'pwm_cmd has non-finite duties {data}; dropped'
        clipped = np.clip(np.asarray(data, dtype=float), 0.0, 1.0)
        if not np.array_equal(clipped, data):
            self.clamps += 1
            self._warnings.append(f'pwm_cmd {data} outside [0, 1]; clamped to {clipped.tolist()}')
        self.duty = clipped
        self._message = 'ok'
        return None

    def observe(self, T1: float, T2: float, now: float) -> None:
        pass

    def output(self, now: float) -> np.ndarray:
        return self.duty.copy()

    def status(self) -> tuple[int, str, dict]:
        level = 1 if self.drops or self.clamps else 0
        return level, self._message, {'drops': self.drops, 'clamps': self.clamps}

    def pop_warnings(self) -> list[str]:
        out, self._warnings = self._warnings, []
        return out


def make_safety(values):
    """The safety layer of :mod:`scp_ros.safety` where available, else :class:`CommandCheck`."""
    try:
        from ..safety import SafetyLayer
    except ImportError:
        return CommandCheck(values)
    return SafetyLayer(values)


class SensorBridge(Node):
    def __init__(self):
        super().__init__('sensor_bridge')
        sections = ['', 'model', 'bridge', 'sensor_bridge']
        if any(s.section == 'safety' for s in schema().values()):
            sections.append('safety')
        self.params = SchemaParameters(self, sections)
        v = self.params.values
        if v['sensor_bridge.backend'] != 'topic':
            raise ParamError(f"parameter 'sensor_bridge.backend': '{v['sensor_bridge.backend']}' is "
                             "not available in this build (only 'topic')")
        self.sim_time = self.get_parameter('use_sim_time').value
        self.processor = SampleProcessor.from_values(v)
        self.safety = make_safety(v)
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
        self.timed_out = False
        self.pub_joint = self.create_publisher(JointState, 'joint_states', STREAM_PUB_QOS)
        self.pub_temp = [self.create_publisher(Temperature, f'bundle_{i}/temperature', STREAM_PUB_QOS)
                         for i in (1, 2)]
        self.pub_pwm = self.create_publisher(Float64MultiArray, 'device/pwm', STREAM_PUB_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        self.create_subscription(Float64MultiArray, 'device/sample', self._on_frame, SENSOR_QOS)
        self.create_subscription(Float64MultiArray, 'pwm_cmd', self._on_command, SENSOR_QOS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(1.0 / v['sensor_bridge.watchdog_rate'], self._watchdog, clock=wall)
        self.create_timer(1.0, self._diagnostics, clock=wall)

    def _now(self) -> float:
        """Seconds on the clock the safety layer uses: the sample clock in sim time (so
        lockstep runs repeat), else the monotonic wall clock."""
        if self.sim_time:
            return self.t_sample if self.t_sample is not None else 0.0
        return time.monotonic()

    def _on_frame(self, msg: Float64MultiArray) -> None:
        try:
            s = self.processor.process(msg.data)
        except FrameError as exc:
            self.dropped_frames += 1
            self.last_error = f'dropped device frame: {exc}'
            self.get_logger().error(self.last_error, throttle_duration_sec=1.0)
            return
        self.frames += 1
        self.t_sample = s.t
        stamp = to_stamp(s.t)
        js = JointState(name=[self.joint_name], position=[s.theta], velocity=[s.thetadot])
        js.header.stamp = stamp
        for i, (pub, T) in enumerate(zip(self.pub_temp, (s.T1, s.T2)), start=1):
            m = Temperature(temperature=T, variance=self.variance)
            m.header.stamp = stamp
            m.header.frame_id = f'bundle_{i}'
            pub.publish(m)
        self.pub_joint.publish(js)
        self.safety.observe(s.T1, s.T2, self._now())
        if self.last_command is None:
            self.last_command = time.monotonic()   # the watchdog counts from the first sample

    def _on_command(self, msg: Float64MultiArray) -> None:
        now = self._now()
        error = self.safety.command(list(msg.data), now)
        if error is not None:
            self.dropped_commands += 1
            self.last_error = error
            self.get_logger().error(error, throttle_duration_sec=1.0)
        self._log_warnings()
        self.last_command = time.monotonic()
        self.timed_out = False
        self._send(self.safety.output(now))

    def _send(self, duty) -> None:
        duty = [float(d) for d in duty]
        self.last_sent = duty
        self.pub_pwm.publish(Float64MultiArray(data=duty))

    def _log_warnings(self) -> None:
        for text in self.safety.pop_warnings():
            self.get_logger().warn(text)

    def _watchdog(self) -> None:
        if self.last_command is None:
            return
        if time.monotonic() - self.last_command > self.params['sensor_bridge.command_timeout']:
            if not self.timed_out:
                self.timed_out = True
                self.watchdog_trips += 1
                self.last_error = (f"no pwm_cmd for {self.params['sensor_bridge.command_timeout']} s: "
                                   'zero heating')
                self.get_logger().error(self.last_error)
            self._send([0.0, 0.0])
            self.last_command = time.monotonic() - self.params['sensor_bridge.command_timeout']
        elif not self.sim_time:
            # Wall clock: safety trips (sensor timeout, cut-off) act between commands too. In
            # lockstep every output answers a sample, so only commands and the timeout send.
            out = [float(d) for d in self.safety.output(self._now())]
            if self.last_sent is not None and out != self.last_sent:
                self._send(out)
        self._log_warnings()

    def _diagnostics(self) -> None:
        s_level, s_message, counters = self.safety.status()
        level = max(int(s_level), ERROR if self.timed_out else OK,
                    WARN if (self.dropped_frames or self.dropped_commands) else OK)
        values = {'frames': self.frames, 'dropped_frames': self.dropped_frames,
                  'dropped_commands': self.dropped_commands, 'watchdog_trips': self.watchdog_trips,
                  'command_timed_out': self.timed_out, 'safety': s_message,
                  'duty_sent': self.last_sent, **{f'safety.{k}': c for k, c in counters.items()}}
        message = 'command timeout: zero heating' if self.timed_out else self.last_error or s_message
        publish_diagnostics(self, self.pub_diag,
                            [diagnostic_status(self, level, message, values, 'backend topic')])

    def safe_stop(self) -> None:
        """Zero heating on the device before the node goes away."""
        try:
            self._send([0.0, 0.0])
        except Exception:  # noqa: BLE001 - context may already be gone
            pass


def main(args=None) -> int:
    from .common import run
    return run(SensorBridge, args)


if __name__ == '__main__':
    raise SystemExit(main())
