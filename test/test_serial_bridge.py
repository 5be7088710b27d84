"""
End to end over the serial path: sensor_bridge (backend serial) <-> the virtual device on a pty.

With a rogue 'controller' in the test: unplug/replug survived with zero heating meanwhile, the
controller going silent stops heating within command_timeout + one sample, and the true bundle
temperature never passes T_max + 0.5 degC.
"""
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
import ros_domains
from scp_ros.config.loader import load_config
from scp_ros.layouts import GroundTruth
from scp_ros.nodes.qos import COMMAND_QOS, SENSOR_QOS
from scp_ros.sim.virtual_device import VirtualDevice
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

ROOT = Path(__file__).resolve().parent.parent
pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
DELIVERY = 0.05  # s, pwm_cmd from this process to the bridge process, and their scheduling
# This file's own three ROS domains (test/ros_domains.py).
DOMAIN_BASE = ros_domains.claim(3)


def ros_env(domain_id: int) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
               PYTHONUNBUFFERED='1')
    env.setdefault('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    env['PYTHONPATH'] = os.pathsep.join([str(ROOT), env.get('PYTHONPATH', '')])
    return env


class NodeProcess:
    """A scp_ros node in its own process; always stopped (SIGINT, then kill) on exit."""

    def __init__(self, name: str, params: dict, env: dict, log: Path):
        args = [f'{k}:={v}' for k, v in params.items()]
        cmd = [sys.executable, '-m', f'scp_ros.nodes.{name}', '--ros-args',
               *[a for kv in args for a in ('-p', kv)]]
        self.log = log
        self._out = open(log, 'w')
        self.proc = subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=self._out,
                                     stderr=subprocess.STDOUT)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=5)
        self._out.close()
        return self.proc.returncode


class Probe:
    """The test's own ROS node: a rogue controller on pwm_cmd and listeners."""

    def __init__(self, domain_id: int):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node('probe', namespace='/', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.joint_states = 0
        self.truth = 0
        self.diagnostics: list = []  # (monotonic, DiagnosticStatus)
        self.pub = self.node.create_publisher(Float64MultiArray, 'pwm_cmd', SENSOR_QOS)
        self.node.create_subscription(JointState, 'joint_states', self._on_js, SENSOR_QOS)
        self.node.create_subscription(Float64MultiArray, 'sim/ground_truth', self._on_truth,
                                      SENSOR_QOS)
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, COMMAND_QOS)
        self.last_publish = None

    def _on_js(self, msg):
        self.joint_states += 1
        self.js_stamp_lag = self.node.get_clock().now().nanoseconds * 1e-9 - (
            msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9)

    def _on_truth(self, msg):
        self.truth += 1

    def _on_diag(self, msg):
        now = time.monotonic()
        self.diagnostics += [(now, s) for s in msg.status]

    def spin(self, seconds: float, duty=None, until=None, period: float = 0.04) -> bool:
        """
        Spin up to ``seconds``, publishing ``duty`` every ``period`` s.

        Return True if ``until()`` held (or no ``until`` was given).
        """
        end = time.monotonic() + seconds
        next_pub = time.monotonic()
        while time.monotonic() < end:
            if duty is not None and time.monotonic() >= next_pub:
                self.pub.publish(Float64MultiArray(data=list(duty)))
                self.last_publish = time.monotonic()
                next_pub += period
            self.executor.spin_once(timeout_sec=0.005)
            if until is not None and until():
                return True
        return until is None

    def statuses(self, name: str, since: float = 0.0):
        return [s for t, s in self.diagnostics if t >= since and s.name.endswith(name)]

    def close(self):
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@pytest.fixture
def probe_factory():
    made = []

    def make(domain_id):
        made.append(Probe(domain_id))
        return made[-1]
    yield make
    for p in made:
        p.close()


def test_bridge_over_pty_survives_unplug_and_stops_heating_when_the_controller_dies(
        tmp_path, probe_factory):
    config = load_config()
    v = config.values
    Ts = config.sample_time
    timeout = v['safety.command_timeout']
    link = str(tmp_path / 'scp_pty')
    ticks = []  # (monotonic at the sample, duty applied over the sample just ended, T1, T2 true)
    lock = threading.Lock()

    def record(frame, truth, duty):
        with lock:
            true = GroundTruth.from_array(truth)
            ticks.append((time.monotonic(), duty.copy(), true.T1, true.T2))

    device = VirtualDevice(config, link=link, on_sample=record)
    device.start()
    bridge = NodeProcess('sensor_bridge', {'sensor_bridge.backend': 'serial', 'serial.port': link,
                                           'serial.reconnect_period': 0.1},
                         ros_env(DOMAIN_BASE), tmp_path / 'bridge.log')
    try:
        probe = probe_factory(DOMAIN_BASE)
        rogue = (1.0, 1.0)
        assert probe.spin(60.0, rogue, until=lambda: probe.joint_states >= 10), (
            bridge.log.read_text())
        probe.spin(3.0, rogue)
        with lock:
            duties = np.array([d for _, d, _, _ in ticks[-25:]])
        duty_max = v['model.P_max'] * v['model.R'] / v['model.V_supply'] ** 2
        pwm_lsb = 1.0 / (2 ** v['plant.pwm_bits'] - 1)
        # the rogue command clamped to P_max R / V^2 (then rounded to the nearest PWM level)
        assert np.all(duties > 0.0) and np.all(duties <= duty_max + 0.5 * pwm_lsb)

        # unplug: the run goes on, nothing heats, the bridge says so
        t_gone = time.monotonic()
        device.disappear()
        assert probe.spin(6.0, rogue, until=lambda: any(
            s.level == b'\x02' and 'disconnected' in s.message
            for s in probe.statuses('sensor_bridge', since=t_gone))), bridge.log.read_text()
        probe.spin(max(0.0, t_gone + 1.0 - time.monotonic()), rogue)
        with lock:
            gap = [(t, d) for t, d, _, _ in ticks if t > t_gone + device.timeout + Ts]
        assert len(gap) >= 10 and all(np.all(d == 0.0) for _, d in gap)

        # replug: reconnected, samples and heating resume
        device.reappear()
        n = probe.joint_states
        assert probe.spin(30.0, rogue, until=lambda: probe.joint_states >= n + 25), (
            bridge.log.read_text())
        with lock:
            assert np.all(ticks[-1][1] > 0.0)
        assert 'connected to' in bridge.log.read_text()
        assert abs(probe.js_stamp_lag) < 1.0  # serial samples are stamped in ROS time

        # a temperature sensor fails: zero heating from the first flagged sample, back after it
        t_fault = time.monotonic()
        device.sensor_faults[1] = True
        probe.spin(0.6, rogue)
        device.sensor_faults[1] = False
        t_fixed = time.monotonic()
        probe.spin(0.6, rogue)
        with lock:
            faulty = [d for (t0, _, _, _), (t1, d, _, _) in zip(ticks, ticks[1:])
                      if t0 >= t_fault + Ts + DELIVERY and t1 <= t_fixed]
            assert len(faulty) >= 8 and all(np.all(d == 0.0) for d in faulty)
            assert np.all(ticks[-1][1] > 0.0)

        # the controller dies: heating stops within command_timeout + one sample (of the last
        # command's arrival at the bridge; DELIVERY allows for its transport and scheduling)
        probe.spin(0.5, rogue)
        t_last = probe.last_publish
        probe.spin(1.5)
        with lock:  # pairs (start of a sample interval, duty applied over it)
            after = [(t0, d) for (t0, _, _, _), (_, d, _, _) in zip(ticks, ticks[1:])
                     if t0 >= t_last + timeout + Ts + DELIVERY]
        assert len(after) >= 20 and all(np.all(d == 0.0) for _, d in after)
        last = probe.statuses('sensor_bridge')[-1]
        values = {kv.key: kv.value for kv in last.values}
        assert int(values['safety.trip_command_timeout']) >= 1
        # one unplug; a loaded machine may add a reconnect (a write timing out on a stalled reader)
        assert int(values['link.disconnects']) >= 1
        assert int(values['link.connects']) == int(values['link.disconnects']) + 1

        # the device's own over-temperature trip (its limit lowered below what the bundles read):
        # outputs off on the device whatever comes, and the bridge says ERROR naming the bundles
        t_trip = time.monotonic()
        with device._lock:
            device.protection.trip_centi_c = 2000
        assert probe.spin(5.0, rogue, until=lambda: any(
            s.level == b'\x02' and 'device over-temperature trip of bundle 1 and 2' in s.message
            for s in probe.statuses('sensor_bridge', since=t_trip))), bridge.log.read_text()
        probe.spin(0.5, rogue)
        with lock:
            assert all(np.all(d == 0.0) for t, d, _, _ in ticks if t > t_trip + 2 * Ts)
        values = {kv.key: kv.value for kv in probe.statuses('sensor_bridge')[-1].values}
        assert (int(values['device_trip_samples']) >= 1
                and float(values['device_trip_limit']) == 82.0)

        with lock:
            true_max = max(max(T1, T2) for _, _, T1, T2 in ticks)
        assert true_max <= v['model.T_max'] + 0.5
        assert bridge.proc.poll() is None, 'the bridge must survive all of this'
    finally:
        code = bridge.stop()
        device.stop()
    assert code == 0, bridge.log.read_text()


def answer_each_sample(probe, duty_for_stamp):
    """Make the probe a controller: one pwm_cmd per joint_states, computed from its stamp [s]."""
    probe.node.create_subscription(
        JointState, 'joint_states',
        lambda msg: probe.pub.publish(Float64MultiArray(
            data=duty_for_stamp(msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9))),
        SENSOR_QOS)


def test_lockstep_applies_each_answer_over_the_sample_it_answers(tmp_path, probe_factory):
    """
    Over the serial path in lockstep, each command is held over the sample it answers.

    The command computed from sample k is the duty held from sample k to k+1, for every sample:
    no extra delay, nothing lost, repeatable.
    """
    config = load_config()
    Ts = config.sample_time
    pwm_levels = 2 ** config.values['plant.pwm_bits'] - 1
    link = str(tmp_path / 'scp_pty')
    applied = {}  # sample index k -> duty held over [t_k, t_k+1), in PWM levels

    def record(frame, truth, duty):
        k = int(round(frame.t / Ts))
        if k > 0:
            applied[k - 1] = tuple(int(round(d * pwm_levels)) for d in duty)

    def level(k):  # the duty the probe sends for sample k, in PWM levels
        return k % 50 + 1

    device = VirtualDevice(config, link=link, lockstep=True, timeout=5.0, on_sample=record,
                           max_samples=100)
    bridge = NodeProcess('sensor_bridge', {'sensor_bridge.backend': 'serial', 'serial.port': link,
                                           'serial.reconnect_period': 0.1, 'use_sim_time': True},
                         ros_env(DOMAIN_BASE + 1), tmp_path / 'bridge.log')
    try:
        probe = probe_factory(DOMAIN_BASE + 1)
        answer_each_sample(probe, lambda t: [level(int(round(t / Ts))) / pwm_levels, 0.0])
        # the bridge's joint_states discovered (and a moment to match) before the first sample
        assert probe.spin(60.0, until=lambda: probe.node.count_publishers('joint_states') > 0)
        probe.spin(0.5)
        device.start()
        assert probe.spin(60.0, until=lambda: device.finished), bridge.log.read_text()
    finally:
        code = bridge.stop()
        device.stop()
    assert code == 0, bridge.log.read_text()
    assert sorted(applied) == list(range(99))
    # A sample whose joint_states reached no subscriber yet (DDS matching at start) is held with
    # zero heating (the bridge's watchdog answers it); from the first answered one, every answer
    # is the duty of exactly the sample it answers.
    first = next(k for k in range(99) if applied[k] != (0, 0))
    assert first <= 2 and all(applied[k] == (0, 0) for k in range(first))
    assert all(applied[k] == (level(k), 0) for k in range(first, 99)), applied
    assert device.counters['watchdog_trips'] == 0


def test_plant_sim_serial_pty_lockstep_with_bridge_serial(tmp_path, probe_factory):
    link = str(tmp_path / 'scp_pty')
    env = ros_env(DOMAIN_BASE + 2)
    sim = NodeProcess('plant_sim', {'sim.device': 'serial_pty', 'virtual_device.link': link,
                                    'sim.lockstep': True, 'sim.duration': 2.0,
                                    'sim.wait_for_nodes': 'sensor_bridge,probe',
                                    'sim.start_delay': 0.2},
                      env, tmp_path / 'plant_sim.log')
    bridge = NodeProcess('sensor_bridge', {'sensor_bridge.backend': 'serial', 'serial.port': link,
                                           'serial.reconnect_period': 0.1, 'use_sim_time': True},
                         env, tmp_path / 'bridge.log')
    truth = []
    try:
        probe = probe_factory(DOMAIN_BASE + 2)
        answer_each_sample(probe, lambda t: [1.0, 1.0])
        probe.node.create_subscription(
            Float64MultiArray, 'sim/ground_truth',
            lambda msg: truth.append(GroundTruth.from_array(msg.data)), SENSOR_QOS)
        probe.spin(60.0, until=lambda: sim.proc.poll() is not None)
    finally:
        codes = sim.stop(), bridge.stop()
    assert codes == (0, 0), sim.log.read_text() + bridge.log.read_text()
    assert 'virtual serial device (protocol v2) at' in sim.log.read_text()
    assert [row.t for row in truth] == pytest.approx([0.04 * k for k in range(50)])
    assert truth[-1].T1 > 30.0  # the rogue command heated, capped by the bridge's safety layer
    assert not os.path.exists(link)  # the device closed its pty on shutdown


def test_the_virtual_device_tool_names_a_bad_config_and_link(tmp_path, capsys):
    from scp_ros.cli.virtual_device import main
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**:\n  ros__parameters:\n    mpc: {weigth_du: 1.0}\n')
    assert main(['--config', str(typo)]) == 2
    assert "unknown parameter 'mpc.weigth_du'" in capsys.readouterr().err
    assert main(['--link', str(tmp_path / 'missing' / 'pty')]) == 2
    assert capsys.readouterr().err.startswith('virtual_device: ')
