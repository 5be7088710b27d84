"""
The ROS 2 graph as separate node processes.

Lockstep runs reproduce the offline runner and each other, namespaces keep joints apart, bad inputs
give clear errors and safe heating, and a wall-clock run closes the loop and reports its deadline
counters (how many it misses depends on the machine's load: scripts/bench.sh measures that).
Each test has its own ROS domain (test/ros_domains.py), localhost only.
"""
from __future__ import annotations

from dataclasses import replace
import math
import subprocess
import time

from graph_util import CONFIG, lockstep_run, node_command, ros_env
import numpy as np
import pytest
import ros_domains
from scp_ros.layouts import ControllerState, DeviceSample, Duties, GroundTruth
from scp_ros.units import DEG
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(150)]
DOMAIN = ros_domains.claim(5)   # this module's own five (test/ros_domains.py)

# Topics whose content is a pure function of the run (wall-clock quantities excluded).
DETERMINISTIC = ('device/sample', 'sim/ground_truth', 'joint_states', 'bundle_1/temperature',
                 'bundle_2/temperature', 'pwm_cmd', 'device/pwm', 'controller/state', 'clock')


def _payload(topic: str, msg) -> list[float]:
    if topic in ('joint_states',):
        return [msg.header.stamp.sec, msg.header.stamp.nanosec, *msg.position, *msg.velocity]
    if topic.endswith('temperature'):
        return [msg.header.stamp.sec, msg.header.stamp.nanosec, msg.temperature, msg.variance]
    if topic == 'clock':
        return [msg.clock.sec, msg.clock.nanosec]
    if topic == ControllerState.TOPIC:    # solve time: measured on the wall clock
        return replace(ControllerState.from_array(msg.data), solve_time=0.0).to_array()
    return list(msg.data)


def test_lockstep_graph_matches_offline_runner_and_repeats(graph, tmp_path):
    from scp_ros.cli.plot import read_bag, runlog_from_bag
    from scp_ros.experiments.runner import run_profile
    from scp_ros.experiments.metrics import compute_metrics
    from scp_ros.config.loader import load_config
    from scp_ros.experiments.profiles import named_profile

    seed, duration, name = 3, 8.0, 'composite_sine'
    bags = [tmp_path / 'run_a', tmp_path / 'run_b']
    for domain, bag in zip((DOMAIN, DOMAIN + 1), bags):
        lockstep_run(graph(domain), bag, name, duration, params={'plant.seed': seed})

    cfg = load_config(overrides={'plant.seed': seed})
    offline = run_profile(cfg, named_profile(name), duration=duration)
    log = runlog_from_bag(bags[0])
    assert log.t.size == offline.log.t.size == int(duration * 25)
    np.testing.assert_allclose(log.t, offline.log.t, atol=1e-9)
    on_graph = compute_metrics(log)
    for key in ('max_abs_error_deg', 'rms_error_deg'):
        assert abs(on_graph[key] - offline.metrics[key]) < 0.02, (
            key,
            on_graph[key],
            offline.metrics[key],
        )
    assert abs(on_graph['max_temperature_c'] - offline.metrics['max_temperature_c']) < 0.02
    assert np.degrees(np.max(np.abs(log.theta - offline.log.theta))) < 0.02
    assert np.ptp(log.theta_ref) > 0.5 * DEG, 'the preview trajectory reached the controller'

    (a, _), (b, _) = read_bag(bags[0]), read_bag(bags[1])
    n = int(duration * 25)
    for topic in DETERMINISTIC:
        assert len(a[topic]) >= n and len(b[topic]) >= n, topic
        pa = [_payload(topic, m) for m in a[topic][:n]]
        pb = [_payload(topic, m) for m in b[topic][:n]]
        assert pa == pb, f'{topic} differs between two lockstep runs'


def test_two_namespaces_run_side_by_side_without_crosstalk(graph, tmp_path):
    from scp_ros.cli.plot import read_bag
    g = graph(DOMAIN + 2)
    joints = {'/joint_a': (3.0, 6.0), '/joint_b': (9.0, 14.0)}    # angle deg, T_s degC
    for ns, (angle, ts) in joints.items():
        tag = ns.strip('/')
        g.start(f'{tag}_recorder', 'recorder', ns=ns, params={'recorder.path': tmp_path / tag})
        g.start(
            f'{tag}_setpoint',
            'setpoint',
            '--angle-deg',
            str(angle),
            '--temperature-offset',
            str(ts),
            ns=ns,
        )
        g.start(
            f'{tag}_controller',
            'mpc_controller',
            ns=ns,
            params={'mpc_controller.wait_for_setpoint': True},
        )
        g.start(f'{tag}_bridge', 'sensor_bridge', ns=ns)
    for ns in joints:
        tag = ns.strip('/')
        g.start(
            f'{tag}_plant',
            'plant_sim',
            ns=ns,
            params={
                'sim.duration': 6.0,
                'sim.wait_for_nodes': 'sensor_bridge,mpc_controller,setpoint,recorder',
            },
        )
    for ns in joints:
        assert g.wait(f'{ns.strip("/")}_plant', 60) == 0
    time.sleep(1.0)
    g.stop()
    final = {}
    for ns, (angle, ts) in joints.items():
        topics, _ = read_bag(tmp_path / ns.strip('/'))
        n = len(topics['sim/ground_truth'])
        assert n == 150
        # Exactly one joint's stream in each namespace: no doubled samples, no foreign stamps.
        for topic in ('joint_states', 'device/sample', 'bundle_1/temperature'):
            assert len(topics[topic]) == n, topic
        stamps = [DeviceSample.from_array(m.data).t for m in topics['device/sample']]
        assert stamps == sorted(stamps) and len(set(stamps)) == n
        state = ControllerState.columns([m.data for m in topics['controller/state']])
        refs = state['theta_ref'][state['status_code'] == 0]
        assert refs.size > 100
        np.testing.assert_allclose(refs[-100:], angle * DEG)
        final[ns] = GroundTruth.from_array(topics['sim/ground_truth'][-1].data).theta
    assert final['/joint_a'] < final['/joint_b']


def _tester(domain: int, monkeypatch):
    import rclpy
    from rclpy.context import Context
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    from rclpy.executors import SingleThreadedExecutor
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('tester', context=ctx)
    node.executor_ = SingleThreadedExecutor(context=ctx)
    node.executor_.add_node(node)
    return rclpy, ctx, node


def _spin(rclpy, node, seconds: float, until=None) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        node.executor_.spin_once(timeout_sec=0.02)
        if until is not None and until():
            return


def _diag_values(msgs, node_name: str) -> dict:
    for arr in reversed(msgs):
        for s in arr.status:
            if s.name == node_name:
                return {'level': s.level[0] if isinstance(s.level, bytes) else s.level,
                        'message': s.message, **{kv.key: kv.value for kv in s.values}}
    return {}


def test_bad_inputs_give_clear_errors_and_safe_heating(graph, tmp_path, monkeypatch):
    from diagnostic_msgs.msg import DiagnosticArray
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import JointState, Temperature
    from std_msgs.msg import Float64, Float64MultiArray

    from scp_ros.nodes.qos import COMMAND_QOS, SENSOR_QOS

    domain = DOMAIN + 3
    g = graph(domain)
    # A params file with a typo, and one with a bad value: exit code 2 naming the parameter.
    doc = yaml.safe_load(CONFIG.read_text())
    doc['/**']['ros__parameters']['mpc']['weigth_du'] = 0.1
    typo = tmp_path / 'typo.yaml'
    typo.write_text(yaml.safe_dump(doc))
    bad = yaml.safe_load(CONFIG.read_text())
    bad['/**']['ros__parameters']['sensor_bridge']['backend'] = 'usb'
    badfile = tmp_path / 'bad.yaml'
    badfile.write_text(yaml.safe_dump(bad))
    checks = [subprocess.Popen(node_command('mpc_controller', config=typo), env=ros_env(domain),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True),
              subprocess.Popen(node_command('sensor_bridge', config=badfile), env=ros_env(domain),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)]

    # The full loop, wall clock, with a valid setpoint; then garbage from a tester node.
    ns = '/bad'
    g.start(
        'plant', 'plant_sim', ns=ns, params={'sim.wait_for_nodes': 'sensor_bridge,mpc_controller'}
    )
    g.start('controller', 'mpc_controller', ns=ns)
    g.start('bridge', 'sensor_bridge', ns=ns)
    g.start('nosensor', 'mpc_controller', ns='/nosensor')
    rclpy, ctx, node = _tester(domain, monkeypatch)
    try:
        pwm, state, diags, nosensor_cmd = [], [], [], []
        node.create_subscription(
            Float64MultiArray, f'{ns}/device/pwm', lambda m: pwm.append(list(m.data)), SENSOR_QOS
        )
        node.create_subscription(
            Float64MultiArray,
            f'{ns}/controller/state',
            lambda m: state.append(list(m.data)),
            SENSOR_QOS,
        )
        node.create_subscription(
            Float64MultiArray,
            '/nosensor/pwm_cmd',
            lambda m: nosensor_cmd.append(list(m.data)),
            SENSOR_QOS,
        )
        node.create_subscription(DiagnosticArray, '/diagnostics', diags.append, COMMAND_QOS)
        pub = {k: node.create_publisher(Float64, f'{ns}/setpoint/{k}', COMMAND_QOS)
               for k in ('angle', 'stiffness', 'temperature_offset')}
        pub_cmd = node.create_publisher(Float64MultiArray, f'{ns}/pwm_cmd', SENSOR_QOS)
        _spin(
            rclpy,
            node,
            30.0,
            # the bad commands below are best effort: sent before the bridge's subscription is
            # matched they are lost, and nothing is counted (seen once in CI)
            until=lambda: (len(state) > 10 and pub['angle'].get_subscription_count()
                           and pub_cmd.get_subscription_count()),
        )
        assert len(state) > 10, g.log('plant')
        pub['angle'].publish(Float64(data=5 * DEG))
        pub['temperature_offset'].publish(Float64(data=10.0))
        _spin(rclpy, node, 1.0)
        n_before = len(state)
        for topic, value in (
            ('angle', math.nan),
            ('angle', math.inf),
            ('angle', 1e9),
            ('stiffness', -1.0),
            ('stiffness', math.nan),
            ('temperature_offset', math.inf),
            ('temperature_offset', 1e6),
        ):
            pub[topic].publish(Float64(data=value))
        for data in ([math.nan, 0.5], [0.5], [0.1, 0.2, 0.3], [2.0, -1.0], [math.inf, 0.0]):
            pub_cmd.publish(Float64MultiArray(data=data))

        def counted():
            c = _diag_values(diags, f'{ns}/mpc_controller')
            b = _diag_values(diags, f'{ns}/sensor_bridge')
            return (
                int(c.get('rejected_setpoints', 0)) >= 5
                and int(b.get('dropped_commands', 0)) >= 4
                and len(state) > n_before + 20
            )
        _spin(rclpy, node, 15.0, until=counted)
        assert len(state) > n_before + 20, 'the loop kept running'
        refs = ControllerState.columns(state[n_before:])['theta_ref']
        np.testing.assert_allclose(refs[np.isfinite(refs)], 5 * DEG)
        duties = np.array([Duties.from_array(d, 'device/pwm').to_array() for d in pwm])
        assert np.all(np.isfinite(duties))
        assert np.all((duties >= 0.0) & (duties <= 1.0))
        c = _diag_values(diags, f'{ns}/mpc_controller')
        assert int(c['rejected_setpoints']) >= 5, c
        b = _diag_values(diags, f'{ns}/sensor_bridge')
        assert int(b['dropped_commands']) >= 4, b

        # ros2 param set: a dynamic weight is accepted, a structural or out-of-range one refused.
        client = node.create_client(SetParameters, f'{ns}/mpc_controller/set_parameters')
        assert client.wait_for_service(timeout_sec=10.0)

        def set_param(name, value):
            v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE if isinstance(value, float)
                               else ParameterType.PARAMETER_INTEGER,
                               double_value=value if isinstance(value, float) else 0.0,
                               integer_value=value if isinstance(value, int) else 0)
            fut = client.call_async(
                SetParameters.Request(parameters=[Parameter(name=name, value=v)])
            )
            _spin(rclpy, node, 10.0, until=fut.done)
            return fut.result().results[0]
        assert set_param('mpc.weight_du', 0.1).successful
        refused = set_param('mpc.N_p', 10)
        assert not refused.successful and 'N_p' in refused.reason
        refused = set_param('mpc.weight_du', -1.0)
        assert not refused.successful and 'mpc.weight_du' in refused.reason

        # A missing temperature stream: zero heating and ERROR, then control resumes.
        pub_js = node.create_publisher(JointState, '/nosensor/joint_states', SENSOR_QOS)
        pub_t = [
            node.create_publisher(Temperature, f'/nosensor/bundle_{i}/temperature', SENSOR_QOS)
            for i in (1, 2)
        ]
        pub_sp = node.create_publisher(Float64, '/nosensor/setpoint/angle', COMMAND_QOS)
        _spin(rclpy, node, 10.0, until=lambda: pub_js.get_subscription_count() > 0)
        pub_sp.publish(Float64(data=5 * DEG))

        def feed(seconds: float, temperatures: bool, until=None):
            t_end = time.monotonic() + seconds
            while time.monotonic() < t_end and not (until and until()):
                stamp = node.get_clock().now().to_msg()
                if temperatures:
                    for p in pub_t:
                        m = Temperature(temperature=30.0, variance=0.02)
                        m.header.stamp = stamp
                        p.publish(m)
                js = JointState(name=['scp_joint'], position=[0.0], velocity=[0.0])
                js.header.stamp = stamp
                pub_js.publish(js)
                _spin(rclpy, node, 0.04)

        def reported():
            d = _diag_values(diags, '/nosensor/mpc_controller')
            return (
                len(nosensor_cmd) > 10 and d.get('level') == 2 and 'temperatures' in d['message']
            )
        feed(15.0, temperatures=False, until=reported)
        assert nosensor_cmd and all(d == [0.0, 0.0] for d in nosensor_cmd)
        d = _diag_values(diags, '/nosensor/mpc_controller')
        assert d['level'] == 2 and 'temperatures' in d['message'], d
        nosensor_cmd.clear()
        feed(
            10.0,
            temperatures=True,
            until=lambda: len(nosensor_cmd) > 20 and any(max(c) > 0.0 for c in nosensor_cmd),
        )
        assert any(max(c) > 0.0 for c in nosensor_cmd), 'control resumed with fresh temperatures'
        assert all(np.isfinite(c).all() and min(c) >= 0.0 and max(c) <= 1.0 for c in nosensor_cmd)
        for label in ('plant', 'controller', 'bridge', 'nosensor'):
            assert g.alive(label), g.log(label)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        for p in checks:
            if p.poll() is None:
                p.kill()
    out = [p.communicate(timeout=30)[0] for p in checks]
    assert checks[0].returncode == 2 and "unknown parameter 'mpc.weigth_du'" in out[0], out[0]
    assert checks[1].returncode == 2 and "'sensor_bridge.backend'" in out[1], out[1]
    codes = g.stop()
    assert all(code == 0 for code in codes.values()), codes


def test_wall_clock_run_closes_the_25_hz_loop_and_reports_its_counters(graph, tmp_path):
    from scp_ros.cli.plot import read_bag
    g = graph(DOMAIN + 4)
    bag = tmp_path / 'rt'
    g.start('recorder', 'recorder', params={'recorder.path': bag})
    g.start('setpoint', 'setpoint', '--angle-deg', '5', '--stiffness', '0.45')
    # The loop (plant, bridge, controller) at nice -10 where allowed: the machine running the
    # tests may be shared; a deployed controller gets its CPU the same way.
    g.start(
        'controller',
        'mpc_controller',
        params={'mpc_controller.wait_for_setpoint': True},
        priority=True,
    )
    g.start('bridge', 'sensor_bridge', priority=True)
    g.start(
        'plant',
        'plant_sim',
        priority=True,
        params={
            'sim.duration': 20.0,
            'sim.wait_for_nodes': 'sensor_bridge,mpc_controller,setpoint,recorder',
        },
    )
    assert g.wait('plant', 60) == 0
    time.sleep(1.5)
    g.stop()
    topics, _ = read_bag(bag)
    stamps = DeviceSample.columns([m.data for m in topics['device/sample']])['t']
    assert stamps.size == 500
    # The loop ran: the controller stepped on the samples and its commands heated the joint
    # toward the setpoint. Deadline misses and watchdog trips are counted and reported; how many
    # there are depends on the load of the machine (scripts/bench.sh measures them).
    diag = _diag_values(topics['diagnostics'], '/scp/mpc_controller')
    steps, misses = int(diag['steps']), int(diag['deadline_misses'])
    assert 0 < steps <= stamps.size and 0 <= misses <= steps, diag
    during = [arr for arr in topics['diagnostics'] if any(
        s.name == '/scp/sensor_bridge' and any(kv.key == 'frames' and 0 < int(kv.value) < 500
                                               for kv in s.values) for s in arr.status)]
    bridge = _diag_values(during, '/scp/sensor_bridge')     # while the plant ran
    assert int(bridge['frames']) > 0 and int(bridge['watchdog_trips']) >= 0, bridge
    duties = np.array([m.data for m in topics['device/pwm']])
    assert duties.shape[1] == 2 and duties.max() > 0.0
    theta = np.array([m.data[1] for m in topics['sim/ground_truth']])
    assert theta[-25:].mean() > 2.5 * DEG, np.degrees(theta[-25:].mean())   # 5 deg asked
    trips = bridge['watchdog_trips']
    print(f'wall clock 25 Hz: {steps} steps, {misses} deadline misses, {trips} watchdog trips, '
          f'final angle {np.degrees(theta[-1]):.2f} deg')


def test_setpoint_streams_a_profile_as_scalars_per_sample(graph, monkeypatch):
    """
    ``setpoint --profile NAME --as-scalars``: one setpoint/angle per joint_states sample.

    It is the profile's value at that sample's stamp (time 0 at the first sample); other joints
    are skipped.
    """
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from scp_ros.nodes.qos import COMMAND_QOS, SENSOR_QOS
    from scp_ros.experiments.profiles import named_profile

    domain = DOMAIN + 2
    g = graph(domain)
    g.start('setpoint', 'setpoint', '--profile', 'composite_sine', '--as-scalars')
    rclpy, ctx, node = _tester(domain, monkeypatch)
    try:
        got, offsets = [], []
        node.create_subscription(Float64, '/scp/setpoint/angle', lambda m: got.append(m.data),
                                 COMMAND_QOS)
        pub = node.create_publisher(JointState, '/scp/joint_states', SENSOR_QOS)
        _spin(rclpy, node, 30.0, until=lambda: pub.get_subscription_count() > 0
              and node.count_publishers('/scp/setpoint/angle') > 0)
        assert pub.get_subscription_count() > 0, g.log('setpoint')
        _spin(rclpy, node, 1.0)
        t0 = 1000.0
        for k in range(30):
            for name in ('other_joint', 'scp_joint'):
                js = JointState(name=[name], position=[0.0], velocity=[0.0])
                stamp = t0 + 0.04 * k
                js.header.stamp.sec = int(stamp)
                js.header.stamp.nanosec = int(round((stamp % 1) * 1e9))
                pub.publish(js)
            offsets.append(0.04 * k)
            _spin(rclpy, node, 0.05)
        _spin(rclpy, node, 5.0, until=lambda: len(got) >= 30)
        assert g.alive('setpoint'), g.log('setpoint')
        profile = named_profile('composite_sine')
        np.testing.assert_allclose(got, [float(profile.angle(t)) for t in offsets], atol=1e-9)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
