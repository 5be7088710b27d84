"""
``plant_sim``: the simulated rig (truth plant + emulated DAQ) as a device on ``device/*``.

Publishes one ``device/sample`` frame and one ``sim/ground_truth`` per sample (layouts
:class:`~scp_ros.layouts.DeviceSample`, :class:`~scp_ros.layouts.GroundTruth`; the simulated
truth only while something subscribes to it) and holds the duties last received on
``device/pwm`` for one sample. With ``joints`` it integrates every joint's
rig (:class:`scp_ros.sim.robot.SimulatedRobot`, each from that joint's own values) and each of
these messages carries a row per joint (:func:`scp_ros.layouts.pack_rows`); a ``device/pwm`` row
that is refused zeroes only its joint, a message that cannot be read zeroes every joint.

- Wall clock (default): a timer at the sample rate; sample times are ROS time (the start's
  ROS time plus the sim time), as a device with a synchronised clock would stamp them.
- Lockstep (``sim.lockstep: true``): publishes ``/clock`` = the sample time, then the frame, and
  advances only once the command answering that frame has arrived (or after
  ``sim.lockstep_timeout`` wall seconds, with zero heating, counted). A run is then repeatable and
  runs as fast as the graph allows.

Before the first sample it waits until the nodes named in ``sim.wait_for_nodes`` have reported
``ready`` on /diagnostics (their endpoints matched, the controller holding a setpoint), every
subscription of its own streams is matched, then ``sim.start_delay``.

Stops (exit 0) after ``sim.duration`` s of sim time when that is not 0.

On the wall clock the topic device has the firmware's watchdog, one per joint: no
``device/pwm`` for ``sim.device_timeout`` s and it holds zero heating until the next one (counted,
on /diagnostics). A callback that raises applies zero heating, reports ERROR and stops the node
with exit code 1 (:class:`~scp_ros.nodes.runtime.GuardedNode`, 'exit'): a simulation whose step
failed no longer stands for the plant.

With ``sim.device: serial_pty`` the rig is offered as a serial device instead of ``device/*``
(:class:`scp_ros.sim.virtual_device.VirtualDevice`, protocol v2 on a pty at
``virtual_device.link``), for ``sensor_bridge`` with ``backend: serial``; ``/clock`` (lockstep)
and ``sim/ground_truth`` are still published here, and in lockstep the device waits
``sim.lockstep_timeout`` for each duty frame. Its frames carry the device clock (sim time);
on the wall clock ``sim/ground_truth`` is in ROS time from the start, as the bridge stamps the
samples (the two agree to the serial latency, not exactly).

With ``sim.device: firmware`` the shipped firmware runs on an emulated ATmega328P wired to the
truth plant (:class:`scp_ros.sim.firmware_rig.FirmwareRig`, its UART on a pty at
``firmware.link``); in lockstep the emulator holds after each sample frame for the duty frame (at
most ``firmware.hold_timeout`` s), otherwise it is paced to the wall clock. ``/clock`` and
``sim/ground_truth`` carry the firmware's clock. Both serial devices serve one joint: with
``joints`` listing more than one they are refused by name (exit 2).
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
from rclpy.clock import Clock, ClockType
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray, UInt64

from .diagnostics import (AwaitedNodes, diagnostic_status, ERROR, joint_diagnostic_status, OK,
                          PacedDiagnostics, publish_diagnostics, WARN)
from .messages import fill_values, values_of
from .node_parameters import SchemaParameters
from .qos import COMMAND_QOS, STREAM_PUB_QOS, StreamSubscription
from .runtime import GuardedNode, request_stop
from .stamps import to_stamp
from ..config.loader import JointConfig
from ..config.spec import ParamError
from ..experiments.profiles import paper_disturbance
from ..layouts import DeviceSample, Duties, GroundTruth, LayoutError, RECORDER_PROGRESS_TOPIC
from ..sim.recording_gate import RecordingGate
from ..sim.robot import SimulatedRobot


# This package's nodes report readiness on /diagnostics; any other awaited node counts once
# present.
REPORTS_READY = ('sensor_bridge', 'mpc_controller', 'setpoint', 'recorder')


class PlantSim(GuardedNode):
    ON_CALLBACK_ERROR = 'exit'

    def __init__(self):
        super().__init__('plant_sim')
        self.params = SchemaParameters(self, ['', 'model', 'plant', 'sim', 'virtual_device',
                                              'firmware'])
        v = self.params.values
        self.lockstep = v['sim.lockstep']
        self.disturbance = paper_disturbance if v['sim.disturbance'] == 'paper' else None
        Ts = 1.0 / v['sample_rate']
        self.n_samples = int(round(v['sim.duration'] / Ts)) if v['sim.duration'] > 0 else None
        self.device = None
        self.device_kind = ('firmware on an emulated ATmega328P' if v['sim.device'] == 'firmware'
                            else 'virtual serial device (protocol v2)')
        if v['sim.device'] != 'topic' and self.disturbance is not None:
            raise ParamError("parameter 'sim.disturbance': 'paper' is not available with "
                             f"sim.device '{v['sim.device']}'")
        if v['sim.device'] != 'topic' and len(self.params.joint_names()) > 1:
            raise ParamError(f"parameter 'sim.device': '{v['sim.device']}' is one joint's serial "
                             f'device; joints lists {list(self.params.joint_names())} (use '
                             "sim.device 'topic' for several joints)")
        self.robot: SimulatedRobot | None = None   # the topic device; else the device's rig
        if v['sim.device'] == 'firmware':
            from ..sim.firmware_rig import FirmwareRig
            self.device = FirmwareRig(
                JointConfig(dict(v), 'ros parameters'),
                mode='lockstep' if self.lockstep else 'realtime',
                on_sample=self._on_device_sample, max_samples=self.n_samples, record=False)
            self.rig = self.device
        elif v['sim.device'] == 'serial_pty':
            from ..sim.virtual_device import VirtualDevice
            self.device = VirtualDevice(
                JointConfig(dict(v), 'ros parameters'), lockstep=self.lockstep,
                timeout=(v['sim.lockstep_timeout'] if self.lockstep
                         else v['virtual_device.timeout']),
                on_sample=self._on_device_sample, max_samples=self.n_samples)
            self.rig = self.device.rig
        else:
            self.robot = SimulatedRobot(JointConfig(dict(v), 'ros parameters'),
                                        v['sim.device_timeout'], self.disturbance)
            self.rig = None
        self.Ts = (self.robot or self.rig).Ts
        self.duty = np.zeros(2)   # a serial device's newest duties (the robot holds its own)
        self.lockstep_timeouts = 0
        self.samples = 0
        self.last_error = ''
        self.pub_sample = self.create_publisher(Float64MultiArray, DeviceSample.TOPIC,
                                                STREAM_PUB_QOS)
        self.pub_truth = self.create_publisher(Float64MultiArray, GroundTruth.TOPIC,
                                               STREAM_PUB_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, '/diagnostics', COMMAND_QOS)
        if self.robot is not None:   # a serial device takes its duties on the pty
            StreamSubscription(self, Float64MultiArray, 'device/pwm', self._on_pwm)
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        if self.lockstep:
            self.pub_clock = self.create_publisher(ClockMsg, '/clock', STREAM_PUB_QOS)
        # lockstep with a recorder: it says how far it has written; hold rather than outrun it
        self.gate = None
        if self.lockstep and 'recorder' in [n.strip() for n in v['sim.wait_for_nodes'].split(',')]:
            self.gate = RecordingGate(v['sim.recorder_lag'], v['sim.lockstep_timeout'])
            self.create_subscription(UInt64, RECORDER_PROGRESS_TOPIC, self._on_progress,
                                     COMMAND_QOS)
            self.hold_timer = self.create_timer(0.01, self._advance_when_recorded,
                                                clock=Clock(clock_type=ClockType.STEADY_TIME))
            self.hold_timer.cancel()
        self.waiting = False
        self.done = False
        self.wall_first_sample: float | None = None   # monotonic s
        self.wall_last_sample = 0.0
        # outgoing messages, filled in place each sample (building one costs more than the plant)
        self.msg_clock = ClockMsg()
        self.msg_sample, self.msg_truth = Float64MultiArray(), Float64MultiArray()
        self.origin = 0.0  # s added to sample times: 0 in lockstep, else ROS time of the start
        self.wait_for = [n.strip() for n in v['sim.wait_for_nodes'].split(',') if n.strip()]
        self.ready_since = None
        prefix = self.get_namespace().rstrip('/')
        self.awaited = AwaitedNodes(f'{prefix}/{n}' for n in self.wait_for if n in REPORTS_READY)
        self.diagnostics_sub = self.create_subscription(DiagnosticArray, '/diagnostics',
                                                        self.awaited.take, COMMAND_QOS)
        self.startup = self.create_timer(0.005, self._startup, clock=self.wall)
        self.diagnostics = PacedDiagnostics(self, self._diagnostics)

    # -- commands ---------------------------------------------------------------------------
    def _on_pwm(self, msg: Float64MultiArray) -> None:
        try:
            rows, why = values_of(msg, Duties, self.robot.joints, 'device/pwm'), ''
        except LayoutError as exc:
            rows, why = None, str(exc)
        # The bridge's safety layer should never send a refused row; zero heating and say so.
        for error in self.robot.command(rows, time.monotonic(), why):
            self.last_error = error
            self.get_logger().error(error + '; applying zero heating', throttle_duration_sec=1.0)
        if self.lockstep and self.waiting:
            self.waiting = False
            self.lockstep_timer.cancel()
            self._advance_when_recorded()
        self.diagnostics.after_sample()

    def _on_progress(self, msg: UInt64) -> None:
        self.gate.recorded = int(msg.data)
        if self.gate.held_since is not None:
            self._advance_when_recorded()

    def _advance_when_recorded(self) -> None:
        """Lockstep: the next sample, unless the recorder is sim.recorder_lag samples behind."""
        verdict = 'go' if self.gate is None else self.gate.check(self.samples, time.monotonic())
        if verdict == 'hold':
            self.hold_timer.reset()   # look again in 10 ms, or when the recorder reports
            return
        if self.gate is not None:
            self.hold_timer.cancel()
        if verdict == 'late':         # the recorder stopped taking in: go on, say so
            self.last_error = f'recorder {self.samples - self.gate.recorded} samples behind'
        self._advance()

    # -- start --------------------------------------------------------------------------------
    def _startup(self) -> None:
        """Start once the graph is ready (+ sim.start_delay), so no sample goes unheard."""
        now = time.monotonic()
        if not self._graph_ready():
            self.ready_since = None
            return
        if self.ready_since is None:
            self.ready_since = now
            clock = 'lockstep' if self.lockstep else 'wall clock'
            self.get_logger().info('graph ready, starting after '
                                   f"{self.params['sim.start_delay']} s ({clock})")
        if now - self.ready_since < self.params['sim.start_delay']:
            return
        self.destroy_timer(self.startup)
        # readiness is settled: stop waking up for every node's diagnostics
        self.destroy_subscription(self.diagnostics_sub)
        if self.device is not None:
            self._start_device()
            return
        if self.lockstep:
            # one-shot, armed by each sample: fires only when its answer is late
            self.lockstep_timer = self.create_timer(self.params['sim.lockstep_timeout'],
                                                    self._lockstep_watch, clock=self.wall)
        else:
            self.origin = self.get_clock().now().nanoseconds // 1000 * 1e-6
            self.create_timer(self.Ts, self._tick_wall, clock=self.wall)
        self._publish_sample()

    # -- virtual serial device ----------------------------------------------------------------
    def _start_device(self) -> None:
        if not self.lockstep:
            self.origin = self.get_clock().now().nanoseconds // 1000 * 1e-6
        path = self.device.start()
        self.get_logger().info(f'{self.device_kind} at {path}'
                               + (f' -> {self.device.slave_name}' if self.device.link else ''))
        self.create_timer(0.05, self._device_watch, clock=self.wall)

    def _device_watch(self) -> None:
        """
        Stop once the device has sent sim.duration worth of samples.

        End with an error if the rig emulator died (the firmware device's ``error``).
        """
        error = getattr(self.device, 'error', None)
        if error:
            raise RuntimeError(f'{self.device_kind}: {error}')
        if self.device.finished:
            holds = self.device.counters.get('hold_timeouts')
            self.get_logger().info(f'simulation done: {self.samples} samples, '
                                   f't = {self.rig.t:.3f} s'
                                   + ('' if holds is None
                                      else f', {holds} lockstep hold timeouts'))
            self._diagnostics()
            request_stop()

    def _on_device_sample(self, frame, truth, duty) -> None:
        """From the device thread (the only one publishing then), before the frame goes out."""
        if self.lockstep:
            self.msg_clock.clock = to_stamp(frame.t)
            self.pub_clock.publish(self.msg_clock)
        row = GroundTruth.values_of(truth)
        row[0] += self.origin   # t, the layout's first field
        self.pub_truth.publish(fill_values(self.msg_truth, [row], ()))
        self._count_sample()
        self.duty = duty

    # -- wall clock ---------------------------------------------------------------------------
    def _tick_wall(self) -> None:
        expired = self.robot.hold(time.monotonic())
        if expired:
            joints = f" ({', '.join(expired)})" if self.robot.joints else ''
            self.last_error = (f'device watchdog{joints}: no device/pwm for '
                               f"{self.params['sim.device_timeout']} s: zero heating")
            self.get_logger().warn(self.last_error)
            self.diagnostics.now()
        self.robot.step()
        self._publish_sample()

    # -- lockstep -----------------------------------------------------------------------------
    def _lockstep_watch(self) -> None:
        self.lockstep_timer.cancel()
        if self.waiting:
            self.lockstep_timeouts += 1
            self.last_error = ('lockstep: no device/pwm within '
                               f"{self.params['sim.lockstep_timeout']} s "
                               f'of the sample at t = {self.robot.t:.3f} s')
            self.get_logger().warn(self.last_error + '; advancing with zero heating')
            self.robot.zero(time.monotonic())
            self.waiting = False
            self._advance()

    def _graph_ready(self) -> bool:
        """
        Tell whether the graph is ready for the first sample.

        The awaited nodes are up and every subscription the graph knows of for this node's
        streams is matched (discovery alone would let the first samples get lost).
        """
        ns = self.get_namespace()
        present = {name for name, node_ns in self.get_node_names_and_namespaces() if node_ns == ns}
        if not all(n in present for n in self.wait_for) or not self.awaited.all_ready():
            return False
        if self.device is not None:  # samples go out on the pty: only the truth stream here
            return (self.pub_truth.get_subscription_count()
                    >= self.count_subscribers(GroundTruth.TOPIC))
        return (self.pub_sample.get_subscription_count()
                >= max(1, self.count_subscribers(DeviceSample.TOPIC))
                and self.pub_truth.get_subscription_count()
                >= self.count_subscribers(GroundTruth.TOPIC))

    def _advance(self) -> None:
        self.robot.step()
        self._publish_sample()

    # -- output -------------------------------------------------------------------------------
    def _publish_sample(self) -> None:
        if self.n_samples is not None and self.samples >= self.n_samples:
            if not self.done:
                self.done = True
                self.get_logger().info(f'simulation done: {self.samples} samples, '
                                       f't = {self.robot.t:.3f} s, '
                                       f'{self.lockstep_timeouts} lockstep timeouts')
                self._diagnostics()
                # Stay a moment, so reliable delivery of the last samples can complete.
                self.create_timer(1.0, self._finish, clock=self.wall)
            return
        if self.lockstep:
            self.msg_clock.clock = to_stamp(self.robot.t)
            self.pub_clock.publish(self.msg_clock)
        joints = self.robot.joints
        self.pub_sample.publish(fill_values(self.msg_sample, self.robot.frames(self.origin),
                                            joints))
        # the truth is for recorders and plots only: not built and sent without a subscriber
        if self.pub_truth.get_subscription_count():
            self.pub_truth.publish(fill_values(self.msg_truth,
                                               self.robot.ground_truth(self.origin), joints))
        self._count_sample()
        if self.lockstep:
            self.waiting = True
            self.lockstep_timer.reset()

    def _count_sample(self) -> None:
        self.samples += 1
        self.wall_last_sample = time.monotonic()
        if self.wall_first_sample is None:
            self.wall_first_sample = self.wall_last_sample

    def _realtime_factor(self) -> float:
        """Sim seconds per wall second from the first sample to the newest (nan before two)."""
        if self.wall_first_sample is None or self.samples < 2:
            return float('nan')
        wall = self.wall_last_sample - self.wall_first_sample
        return (self.samples - 1) * self.Ts / wall if wall > 0 else float('nan')

    def _finish(self) -> None:
        request_stop()

    def _joint_status(self, joint) -> tuple[int, str, dict]:
        """Return one joint's level, message and values: duties, refusals, device watchdog."""
        values = {'bad_commands': joint.bad_commands, 'duty_1': f'{joint.duty[0]:.4f}',
                  'duty_2': f'{joint.duty[1]:.4f}'}
        expired = False
        if not self.lockstep:   # the watchdog runs on the wall clock only
            expired = joint.watchdog.expired and joint.watchdog.trips > 0
            values.update({'device_watchdog': 'expired: zero heating' if expired else 'ok',
                           'device_watchdog_trips': joint.watchdog.trips})
        level = ERROR if joint.bad_commands else WARN if expired else OK
        message = ('device watchdog expired: zero heating' if expired
                   else joint.last_error or 'ok')
        return level, message, values

    def _diagnostics(self) -> None:
        joints = ([(j, *self._joint_status(j)) for j in self.robot.members]
                  if self.robot is not None else [])
        # the firmware emulator's lockstep holds that ran on after firmware.hold_timeout
        holds = self.device.counters.get('hold_timeouts', 0) if self.device is not None else 0
        level = max([WARN if self.lockstep_timeouts or holds else OK]
                    + [lv for _, lv, _, _ in joints])
        message = self.last_error or ('lockstep' if self.lockstep else 'wall clock')
        level, message = self.guard_status(level, message)
        values = {'t_s': f'{(self.robot or self.rig).t:.3f}', 'samples': self.samples,
                  'lockstep_timeouts': self.lockstep_timeouts,
                  'recorder_holds': self.gate.holds if self.gate else 0,
                  'recorder_hold_timeouts': self.gate.timeouts if self.gate else 0,
                  'realtime_factor': f'{self._realtime_factor():.3f}', **self.guard_values()}
        hardware = 'simulated rig'
        if self.device is not None:
            hardware = f'simulated rig, {self.device_kind} {self.device.path}'
            values.update({'bad_commands': 0, 'duty_1': f'{self.duty[0]:.4f}',
                           'duty_2': f'{self.duty[1]:.4f}'})
            values.update({f'device.{k}': n for k, n in self.device.counters.items()})
            values.update({f'device.frames_{k}': n
                           for k, n in self.device.parser.counters.items()})
        elif not self.robot.joints:   # one joint: its values are the node's, as always
            values.update(joints[0][3])
        else:
            values['bad_commands'] = self.robot.bad_commands
        statuses = [diagnostic_status(self, level, message, values, hardware)]
        if self.robot is not None and self.robot.joints:
            statuses += [joint_diagnostic_status(self, j.name, lv, msg, vals, hardware)
                         for j, lv, msg, vals in joints]
        publish_diagnostics(self, self.pub_diag, statuses)

    def fault_output(self) -> None:
        """After an exception: zero heating from here on (the held commands are zero too)."""
        self.duty = np.zeros(2)
        if self.robot is not None:
            self.robot.zero(time.monotonic())

    def safe_stop(self) -> None:
        self.duty = np.zeros(2)
        if self.robot is not None:
            self.robot.zero(time.monotonic())
        if self.device is not None:
            self.device.stop()


def main(args=None) -> int:
    from .runtime import refuse_arguments, run
    refuse_arguments('plant_sim', __doc__, args)
    return run(PlantSim, args)


if __name__ == '__main__':
    raise SystemExit(main())
