"""
The safety layer through the real nodes on the wall clock.

sensor_bridge on the topic backend with a test rig process (test/fault_rig_node.py: the truth
plant, an injectable IR fault, the firmware's watchdog) on device/sample and device/pwm. In every
run the true bundles stay at or below T_max + 0.5 degC. Each test has its own ROS domain
(test/ros_domains.py), localhost only.
"""
from __future__ import annotations

import subprocess
import sys
import time

from graph_util import CONFIG, Graph, node_command, ROOT, ros_env
import numpy as np
import pytest
import ros_domains
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
DOMAIN = ros_domains.claim(11)
T_MAX = 80.0
RATE = 25.0


def start_rig(g: Graph, *args: str, config=CONFIG, ns: str = '/scp'):
    """Start the test rig process; return the path of its truth CSV."""
    truth = g.dir / 'truth.csv'
    log = open(g.dir / 'fault_rig.log', 'w')
    cmd = [sys.executable, str(ROOT / 'test' / 'fault_rig_node.py'), '--config', str(config),
           '--truth', str(truth), *args, '--ros-args', '-r', f'__ns:={ns}']
    g.procs['fault_rig'] = subprocess.Popen(cmd, env=g.env, stdout=log, stderr=subprocess.STDOUT,
                                            start_new_session=True)
    return truth


def heating(duties) -> bool:
    """Most samples heat (a sample or two of zero on a loaded machine is a timeout, not a trip)."""
    return float(np.mean(np.asarray(duties) > 0.0)) >= 0.8


def read_truth(path) -> np.ndarray:
    """Rows ``t, theta, T1, T2, duty1, duty2`` (the last line may be half written)."""
    lines = path.read_text().splitlines()[1:]
    rows = [[float(x) for x in line.split(',')] for line in lines if line.count(',') == 5]
    return np.array(rows).reshape(-1, 6)


class RosTester:
    """The test's own node: commander(s) on pwm_cmd, /diagnostics listener, service client."""

    def __init__(self, domain: int, monkeypatch, ns: str = '/scp'):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        self.rclpy = rclpy
        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node('tester', context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.ns = ns
        self.status: dict = {}
        self.history: list[dict] = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)
        self.commanders = []

    def _on_diag(self, msg) -> None:
        for s in msg.status:
            if s.name == f'{self.ns}/sensor_bridge':
                level = s.level[0] if isinstance(s.level, bytes) else s.level
                self.status = {'level': level, 'message': s.message,
                               **{kv.key: kv.value for kv in s.values}}
                self.history.append(self.status)

    def add_commander(self):
        from std_msgs.msg import Float64MultiArray
        pub = self.node.create_publisher(Float64MultiArray, f'{self.ns}/pwm_cmd', 10)
        self.commanders.append(pub)
        return pub

    def run(self, seconds: float, duty=(1.0, 1.0), until=None, rate: float = RATE) -> None:
        """Publish ``duty`` from every commander at ``rate`` [Hz] for ``seconds`` (or until)."""
        from std_msgs.msg import Float64MultiArray
        msg = Float64MultiArray(data=[float(d) for d in duty])
        end = time.monotonic() + seconds
        next_pub = time.monotonic()
        while time.monotonic() < end:
            if time.monotonic() >= next_pub:
                for pub in self.commanders:
                    pub.publish(msg)
                next_pub += 1.0 / rate
            self.executor.spin_once(timeout_sec=0.005)
            if until is not None and until():
                return

    def run_before_samples(self, seconds: float, lead: float, duty=(1.0, 1.0)) -> int:
        """
        Publish ``duty`` once per sample, ``lead`` s before the next sample is due.

        The samples are the bridge's ``joint_states``; return how many were heard.
        """
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        heard = []
        sub = self.node.create_subscription(JointState, f'{self.ns}/joint_states',
                                            lambda _: heard.append(time.monotonic()), 10)
        msg = Float64MultiArray(data=[float(d) for d in duty])
        end = time.monotonic() + seconds
        answered = 0
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.0005)
            if len(heard) > answered and time.monotonic() >= heard[-1] + 1.0 / RATE - lead:
                answered = len(heard)
                for pub in self.commanders:
                    pub.publish(msg)
        self.node.destroy_subscription(sub)
        return len(heard)

    def call(self, service: str, srv_type, request, seconds: float = 10.0, duty=(1.0, 1.0)):
        """Call ``~/service`` of the bridge while the commanders go on publishing ``duty``."""
        client = self.node.create_client(srv_type, f'{self.ns}/sensor_bridge/{service}')
        self.run(seconds, duty, until=client.service_is_ready)
        assert client.service_is_ready(), f'no service {service}'
        future = client.call_async(request)
        self.run(seconds, duty, until=future.done)
        assert future.done(), f'{service} did not answer'
        return future.result()

    def close(self) -> None:
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


@pytest.fixture
def tester(monkeypatch):
    made = []

    def make(domain: int) -> RosTester:
        t = RosTester(domain, monkeypatch)
        made.append(t)
        return t
    yield make
    for t in made:
        t.close()


def bridge_and_rig(graph, tester, domain, *rig_args, config=CONFIG, params=None):
    g = graph(domain)
    g.start('sensor_bridge', 'sensor_bridge', config=config, params=params)
    truth = start_rig(g, *rig_args, config=config)
    t = tester(domain)
    t.add_commander()
    # the run starts once the bridge answers samples (the rig waits for the bridge)
    t.run(30.0, (0.0, 0.0), until=lambda: t.status.get('ready') == 'True')
    assert t.status.get('ready') == 'True', g.log('sensor_bridge')[-2000:]
    return g, t, truth


def test_frozen_reading_under_full_duty_trips_that_bundle_until_reset(graph, tester):
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN, '--fault', 'frozen', '--bundle', '2',
                                 '--onset', '2.0')
    # the stuck check or the envelope (the reading falls behind the heating): sensor 2
    t.run(8.0, until=lambda: 'sensor 2' in t.status.get('message', ''))
    assert t.status['level'] == 2 and 'sensor 2' in t.status['message'], t.status
    t.run(3.0)
    data = read_truth(truth)
    assert data[:, 2:4].max() <= T_MAX + 0.5
    assert np.all(data[-25:, 5] == 0.0) and heating(data[-25:, 4])   # bundle 2 off, 1 heats
    # the latched trip is logged as the error it is (it was a warning)
    trip = [line for line in g.log('sensor_bridge').splitlines() if 'until ~/reset' in line]
    assert trip and all(line.startswith('[ERROR]') for line in trip), trip
    from std_srvs.srv import Trigger
    answer = t.call('reset', Trigger, Trigger.Request())
    assert not answer.success and 'sensor 2 still reads' in answer.message
    t.run(1.0)
    assert np.all(read_truth(truth)[-20:, 5] == 0.0)
    assert int(t.status['safety.trip_sensor_2']) == 1


def test_half_gain_reading_trips_and_reset_rearms_the_check(graph, tester, tmp_path):
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN + 1, '--fault', 'scaled', '--bundle', '2',
                                 '--value', '0.5')
    # (a stall of this test's own commander can show a command timeout first: not the fault)
    t.run(10.0, until=lambda: t.status.get('level') == 2 and any(
        w in t.status.get('message', '') for w in ('disagree', 'sensor 2')))
    message = t.status['message']
    # the twin check (same power, different rise: both off) or the envelope (sensor 2 off)
    assert t.status['level'] == 2 and ('disagree' in message or 'sensor 2' in message), t.status
    t.run(2.0)
    data = read_truth(truth)
    assert data[:, 2:4].max() <= T_MAX + 0.5
    assert np.all(data[-25:, 5] == 0.0)
    if 'disagree' in message:
        assert np.all(data[-25:, 4] == 0.0)
    from std_srvs.srv import Trigger
    # refused, with the reason, until the power alone allows the bundles below safety.T_reset
    # and (a twin fault) both read the room again: then the check sees them from the start
    for _ in range(40):
        answer = t.call('reset', Trigger, Trigger.Request())
        if answer.success:
            break
        assert 'room' in answer.message or 'could still be at' in answer.message, answer.message
        t.run(1.0)
    assert answer.success and 'cleared' in answer.message, answer.message
    t.history.clear()
    t.run(10.0, until=lambda: any(h['level'] == 2 for h in t.history))
    assert any(h['level'] == 2 for h in t.history)    # the fault is still there: caught again
    assert read_truth(truth)[:, 2:4].max() <= T_MAX + 0.5


def test_two_commanders_mean_zero_heating_and_error_until_one_is_left(graph, tester):
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN + 2)
    t.run(3.0)
    assert heating(read_truth(truth)[-25:, 4])
    second = t.add_commander()
    t.run(5.0, until=lambda: '2 publishers on pwm_cmd' in t.status.get('message', ''))
    assert t.status['level'] == 2 and t.status['pwm_cmd_publishers'] == '2', t.status
    t.run(1.0)
    assert np.all(read_truth(truth)[-15:, 4:6] == 0.0)
    t.commanders.remove(second)
    t.node.destroy_publisher(second)
    t.run(5.0, until=lambda: (t.status.get('pwm_cmd_publishers') == '1'
                              and t.status.get('level') != 2))
    t.run(1.0)
    assert heating(read_truth(truth)[-25:, 4])
    assert int(t.status['safety.trip_commanders']) == 1


def test_resistance_typo_in_the_params_file_refuses_to_start(tmp_path):
    doc = yaml.safe_load(CONFIG.read_text())
    doc['/**']['ros__parameters']['model']['R'] = 34
    bad = tmp_path / 'typo.yaml'
    bad.write_text(yaml.safe_dump(doc))
    p = subprocess.run(node_command('sensor_bridge', config=bad), env=ros_env(DOMAIN + 3),
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2, p.stdout + p.stderr
    assert "'model.R'" in p.stderr and 'safety.R = 3.4' in p.stderr


def test_good_sensors_full_duty_is_capped_below_T_max_and_arming_works(graph, tester):
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN + 4,
                                 params={'sensor_bridge.start_armed': False})
    t.run(2.0)
    assert np.all(read_truth(truth)[-25:, 4:6] == 0.0)
    assert 'disarmed' in t.status['message'] and t.status['armed'] == 'False'
    from std_srvs.srv import SetBool
    answer = t.call('enable', SetBool, SetBool.Request(data=True))
    assert answer.success and 'armed' in answer.message
    t.run(14.0)
    data = read_truth(truth)
    assert T_MAX - 3.0 < data[:, 2:4].max() <= T_MAX + 0.5
    assert t.status['level'] != 2 and 'sensor' not in t.status['message'], t.status
    assert int(t.status['safety.thermal_cap_1']) > 0
    answer = t.call('enable', SetBool, SetBool.Request(data=False))
    t.run(1.0)
    assert np.all(read_truth(truth)[-15:, 4:6] == 0.0)


def test_good_slow_sensors_on_a_hot_rig_under_full_duty_are_capped_below_T_max(graph, tester):
    """
    Run [1, 1] on the wall clock on the hot corner with a 0.3 s IR lag (safety.sensor_lag_max).

    The bridge computes several outputs per sample here (frame, command, watchdog); the cap's
    lead over the lagging reading holds the true bundle below the limit, without a trip
    (before: 81.5-81.6 degC offline with the nominal lag at the nominal rate).
    """
    hot = [x for p in ('R', 'C_th', 'lambda') for x in ('--set', f'plant.scale.{p}=0.8')]
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN + 7, *hot, '--set', 'plant.ir.lag_s=0.3')
    t.run(20.0)
    data = read_truth(truth)
    assert T_MAX - 3.0 < data[:, 2:4].max() <= T_MAX + 0.5, data[:, 2:4].max()
    assert t.status['level'] != 2 and 'sensor' not in t.status['message'], t.status


def test_commands_just_before_each_sample_are_held_to_it_and_trip_no_healthy_rig(graph, tester):
    """
    Command [1, 1] 4 ms before each sample is due, on the hot corner with 0.3 s sensors.

    The commands reach the bridge at 0.90-0.95 of the sample period. The test rig takes the
    newest duty at its tick, so an output sent then lands on either side of it; the identified
    gain came out wrong and a healthy bundle could trip (about 1 run in 20 of the test above,
    whose commander happened to run at that phase; test_plausibility.py holds that trip
    offline). The bridge holds such an output until the sample and counts it.
    """
    hot = [x for p in ('R', 'C_th', 'lambda') for x in ('--set', f'plant.scale.{p}=0.8')]
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN + 6, *hot, '--set', 'plant.ir.lag_s=0.3')
    heard = t.run_before_samples(20.0, lead=0.004)
    data = read_truth(truth)
    assert heard > 0.9 * 20.0 * RATE, heard
    assert T_MAX - 3.0 < data[:, 2:4].max() <= T_MAX + 0.5, data[:, 2:4].max()
    assert t.status['level'] != 2 and 'sensor' not in t.status['message'], t.status
    # most are held on an idle machine; under load the commander's own timing spreads
    assert int(t.status['outputs_held']) > 0.2 * heard, t.status


def test_a_slow_commander_on_a_hot_rig_is_capped_on_every_sample(graph, tester):
    """
    Command [1, 1] at 4.5 Hz (within safety.command_timeout) on the hot corner, 0.3 s sensors.

    The thermal cap holds the bundle for one sample, so the bridge re-evaluates the output on
    every sample, not only when a command comes (before: offline, a 4 Hz commander took this
    rig to 81.5 degC, true).
    """
    hot = [x for p in ('R', 'C_th', 'lambda') for x in ('--set', f'plant.scale.{p}=0.8')]
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN + 8, *hot, '--set', 'plant.ir.lag_s=0.3')
    t.run(20.0, rate=4.5)
    data = read_truth(truth)
    assert T_MAX - 3.0 < data[:, 2:4].max() <= T_MAX + 0.5, data[:, 2:4].max()
    assert t.status['level'] != 2 and 'sensor' not in t.status['message'], t.status


def test_the_bridges_command_timeout_holds_zero_though_frames_come(graph, tester):
    """
    Stop commanding with sensor_bridge.command_timeout (0.5 s) below safety.command_timeout (2 s).

    The bridge's watchdog zeroes the device; the frames that follow are not answered with the
    layer's output, still valid for another 1.5 s, and the layers count on no heating (before:
    a frame's answer heated again, and the layers, not knowing of the zero, took the cooling
    for lagging sensors: both tripped).
    """
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN + 9, params={
        'sensor_bridge.command_timeout': 0.5, 'safety.command_timeout': 2.0})
    t.run(3.0)
    assert heating(read_truth(truth)[-25:, 4])
    end = time.monotonic() + 2.5
    while time.monotonic() < end:                   # no commands: spin only
        t.executor.spin_once(timeout_sec=0.005)
    data = read_truth(truth)
    assert np.all(data[-int(1.5 * RATE):, 4:6] == 0.0), data[-int(1.5 * RATE):, 4:6].max()
    assert t.status['command_timed_out'] == 'True', t.status
    # the layers know the device is held at zero: its cooling is no sensor fault
    assert int(t.status['safety.trip_sensor_1']) == int(t.status['safety.trip_sensor_2']) == 0


def test_an_inactive_bridge_sends_zero_and_its_layers_know_it(graph, tester):
    """
    Deactivate the bridge for 3 s of [1, 1] from a warm rig, then activate it again.

    Inactive, it sends zero while its layers take the commands: they count on no heating over
    those samples, so the cooling is no sensor fault and heating resumes on activation (before:
    both sensors tripped within a second, and nothing heated until ~/reset).
    """
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState
    g, t, truth = bridge_and_rig(graph, tester, DOMAIN + 10)
    t.run(3.0)
    assert heating(read_truth(truth)[-25:, 4])
    for transition, seconds in ((Transition.TRANSITION_DEACTIVATE, 3.0),
                                (Transition.TRANSITION_ACTIVATE, 3.0)):
        answer = t.call('change_state', ChangeState,
                        ChangeState.Request(transition=Transition(id=transition)))
        assert answer.success, transition
        t.run(seconds)
        if transition == Transition.TRANSITION_DEACTIVATE:
            assert np.all(read_truth(truth)[-50:, 4:6] == 0.0)
    assert heating(read_truth(truth)[-25:, 4]) and heating(read_truth(truth)[-25:, 5])
    assert int(t.status['safety.trip_sensor_1']) == int(t.status['safety.trip_sensor_2']) == 0


def test_controller_in_the_loop_on_a_rig_off_the_model_reaches_its_setpoint(graph, tester):
    domain = DOMAIN + 5
    g = graph(domain)
    g.start('sensor_bridge', 'sensor_bridge')
    g.start('mpc_controller', 'mpc_controller')
    g.start('setpoint', 'setpoint', '--angle-deg', '5', '--stiffness', '0.45')
    truth = start_rig(g, '--set', 'plant.scale.C_th=0.85', '--set', 'plant.scale.lambda=1.15',
                      '--set', 'plant.scale.R=0.88', '--set', 'plant.scale.c=1.12',
                      '--set', 'plant.scale.k=0.9')
    t = tester(domain)
    # no commander of its own
    t.run(40.0, until=lambda: truth.exists() and len(read_truth(truth)) > 25 * 25)
    data = read_truth(truth)
    assert len(data) > 25 * 25, g.log('sensor_bridge')[-2000:]
    last = data[-5 * 25:]
    assert abs(np.degrees(last[:, 1]).mean() - 5.0) < 0.5, np.degrees(last[:, 1]).mean()
    assert data[:, 2:4].max() <= T_MAX + 0.5
    # no trip (a command timeout while the controller starts up is no safety trip)
    assert t.status['level'] != 2, t.status
    for counter in ('trip_sensor_1', 'trip_sensor_2', 'trip_cutoff_1', 'trip_cutoff_2',
                    'trip_commanders'):
        assert t.status[f'safety.{counter}'] == '0', (counter, t.status)
    assert data[:, 4:6].max() > 0.0
