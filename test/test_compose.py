"""
The graph's nodes composed into one process (``compose``, scp_ros.cli.compose).

A composed lockstep run gives the same messages as separate processes, sample for sample, several
namespaces in one process stay apart, and SIGINT stops the process cleanly with every node's
last safe action (zero heating, recorded). Each test has its own ROS domains (test/ros_domains.py),
localhost only.
"""
from __future__ import annotations

import signal
import time

from graph_util import lockstep_run
import pytest
import ros_domains
from scp_ros.cli.compose import factories, namespace_list, node_list, remaps_namespace
from scp_ros.experiments import graph as description
from test_graph import _payload, DETERMINISTIC

pytestmark = [pytest.mark.ros, pytest.mark.timeout(150)]
DOMAIN = ros_domains.claim(3)


def test_compose_parses_its_node_and_namespace_lists():
    assert node_list('plant_sim, sensor_bridge,mpc_controller') == [
        'plant_sim', 'sensor_bridge', 'mpc_controller']
    assert namespace_list('a,/b/c/') == ['/a', '/b/c']
    for bad in ('plant_sim,plant_sim', 'plant_sim,planner', ''):
        with pytest.raises(Exception, match='plant_sim|planner|once'):
            node_list(bad)
    with pytest.raises(Exception, match='once'):
        namespace_list('/a,a')
    assert remaps_namespace(['--params-file', 'f.yaml', '-r', '__ns:=/scp'])
    assert not remaps_namespace(['-r', 'joint_states:=js'])
    # one factory per node and namespace, plant_sim built last
    made = factories(['plant_sim', 'mpc_controller'], ['/a', '/b'], [])
    assert len(made) == 4
    with pytest.raises(SystemExit, match='setpoint'):
        factories(['plant_sim'], None, ['--angle-deg', '5'])


def test_params_file_of_composed_nodes_keys_each_node_by_its_full_name():
    import yaml
    nodes = description.joint_nodes('/j0', lockstep=True, duration=2.0,
                                    controller={'mpc_controller.pairing_wait': '1.0'},
                                    params={'plant.seed': 4})
    tree = yaml.safe_load(description.node_params_yaml(nodes))
    assert set(tree) == {'/j0/mpc_controller', '/j0/sensor_bridge', '/j0/plant_sim'}
    ctl = tree['/j0/mpc_controller']['ros__parameters']
    assert ctl['mpc_controller']['pairing_wait'] == 1.0 and ctl['use_sim_time'] is True
    plant = tree['/j0/plant_sim']['ros__parameters']
    assert 'use_sim_time' not in plant and plant['sim']['duration'] == 2.0
    assert plant['plant']['seed'] == 4


def test_composed_lockstep_run_equals_separate_processes_sample_for_sample(graph, tmp_path):
    from scp_ros.cli.plot import read_bag
    duration, n = 4.0, 100
    bags = {'separate': tmp_path / 'separate', 'composed': tmp_path / 'composed'}
    for (kind, bag), domain in zip(bags.items(), (DOMAIN, DOMAIN + 1)):
        codes = lockstep_run(graph(domain), bag, 'composite_sine', duration,
                             params={'plant.seed': 3}, composed=kind == 'composed')
        assert all(c == 0 for c in codes.values()), codes

    def streams(bag) -> dict[str, list]:
        topics, _ = read_bag(bag)
        return {t: [_payload(t, m) for m in topics.get(t, [])[:n]] for t in DETERMINISTIC}
    separate, composed = streams(bags['separate']), streams(bags['composed'])
    assert {t: len(v) for t, v in separate.items()} == dict.fromkeys(DETERMINISTIC, n)
    for topic in DETERMINISTIC:
        assert composed[topic] == separate[topic], f'{topic} differs when composed'


def test_composed_process_stops_cleanly_on_sigint_with_zero_heating_last(graph, tmp_path):
    from scp_ros.cli.plot import read_bag
    g = graph(DOMAIN + 2)
    bag = tmp_path / 'bag'
    # wall clock, no end of its own: only SIGINT stops it
    nodes = description.joint_nodes('/scp', lockstep=False, setpoint=('--angle-deg', '4'),
                                    record=bag)
    p = g.start_composed(nodes)
    deadline = time.monotonic() + 60.0
    while 'graph ready' not in g.log('compose') and time.monotonic() < deadline:
        assert p.poll() is None, g.log('compose')
        time.sleep(0.2)
    time.sleep(2.0)   # some samples through the loop
    p.send_signal(signal.SIGINT)
    assert g.wait('compose', 30) == 0, g.log('compose')
    log = g.log('compose')
    assert 'bag closed' in log and 'Traceback' not in log, log
    topics, _ = read_bag(bag)
    assert len(topics['pwm_cmd']) > 10, 'the loop ran before the stop'
    # the controller stops first (zero pwm_cmd), the bridge next (zero to the device); the
    # recorder, last, has both
    assert list(topics['pwm_cmd'][-1].data) == [0.0, 0.0]
    assert list(topics['device/pwm'][-1].data) == [0.0, 0.0]


def test_two_namespaces_composed_in_one_process_run_in_lockstep_apart(graph, tmp_path):
    from scp_ros.cli.plot import read_bag
    g = graph(DOMAIN + 2)
    nodes = []
    for ns, angle in (('/joint_a', '3'), ('/joint_b', '3')):
        nodes += description.joint_nodes(
            ns, lockstep=True, duration=2.0, setpoint=('--angle-deg', angle),
            record=tmp_path / ns.strip('/'),
            controller={'mpc_controller.pairing_wait': 1.0,
                        'mpc_controller.wait_for_setpoint': True})
    g.start_composed(nodes)
    assert g.wait('compose', 90) == 0, g.log('compose')
    a, _ = read_bag(tmp_path / 'joint_a')
    b, _ = read_bag(tmp_path / 'joint_b')
    # each joint's own clock (remapped to <ns>/clock), each with every sample of its run
    for topics in (a, b):
        stamps = [m.clock.sec + 1e-9 * m.clock.nanosec for m in topics['clock']]
        assert len(stamps) >= 50 and stamps == sorted(stamps), stamps[:10]
    assert [list(m.data) for m in a['device/sample'][:50]] == [
        list(m.data) for m in b['device/sample'][:50]], 'the same run in both namespaces'


def test_a_configuration_error_in_one_composed_node_ends_the_process_with_code_2():
    import subprocess
    from graph_util import CONFIG, ros_env
    cmd = [*description.module_launcher('compose'), '--nodes', 'mpc_controller,sensor_bridge',
           '--ros-args', '--params-file', str(CONFIG), '-r', '__ns:=/scp',
           '-p', 'mpc.weigth_du:=0.1']
    out = subprocess.run(cmd, env=ros_env(DOMAIN + 2), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2, out.stderr[-2000:]
    assert "unknown parameter 'mpc.weigth_du'" in out.stderr, out.stderr[-2000:]
    assert 'Traceback' not in out.stderr, out.stderr[-2000:]


@pytest.mark.parametrize('item', ['mpc.N_p:=abc', 'plant.seed:=3.0'])
def test_a_parameter_of_the_wrong_type_on_the_command_line_is_refused(item):
    """The params file sets the key: rcl kept the file's value and the node ran on it silently."""
    import subprocess
    from graph_util import CONFIG, ros_env
    cmd = [*description.module_launcher('mpc_controller'), '--ros-args', '--params-file',
           str(CONFIG), '-p', item]
    out = subprocess.run(cmd, env=ros_env(DOMAIN + 2), capture_output=True, text=True,
                         timeout=60)
    name = item.split(':=')[0]
    assert out.returncode == 2, out.stderr[-2000:]
    assert f"parameter '{name}' in node 'mpc_controller' (-p {item})" in out.stderr, out.stderr
    assert 'Traceback' not in out.stderr


def test_an_empty_joints_list_is_the_single_joint(tmp_path):
    """``joints: []`` (the default, written out) runs the single joint; it stopped every node."""
    import yaml
    from graph_util import CONFIG
    doc = yaml.safe_load(CONFIG.read_text())
    doc['/**']['ros__parameters']['joints'] = []
    config = tmp_path / 'empty_joints.yaml'
    config.write_text(yaml.safe_dump(doc))
    assert 'joints: []' in config.read_text()
    g = description.Graph(tmp_path, ros_domains.claim(), config)
    try:
        g.start_composed(description.joint_nodes('/scp', lockstep=True, duration=1.0))
        assert g.wait('compose', 90) == 0, g.log('compose')
    finally:
        g.stop()
    assert 'simulation done: 25 samples' in g.log('compose'), g.log('compose')[-2000:]


def test_namespaces_and_a_namespace_remapping_are_refused_together():
    import subprocess
    from graph_util import CONFIG, ros_env
    cmd = [*description.module_launcher('compose'), '--nodes', 'plant_sim',
           '--namespaces', '/a,/b', '--ros-args', '--params-file', str(CONFIG),
           '-r', '__ns:=/scp']
    out = subprocess.run(cmd, env=ros_env(DOMAIN + 2), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode != 0 and 'exclude each other' in out.stderr, out.stderr[-2000:]


@pytest.mark.parametrize('namespaces', ['/1a', '/a,/b c', '/a,/a'])
def test_a_namespace_ros_refuses_is_refused_by_name(namespaces):
    """``--namespaces 1a`` (a token starting with a digit) is exit 2 naming it, no traceback."""
    import subprocess
    from graph_util import CONFIG, ros_env
    cmd = [*description.module_launcher('compose'), '--nodes', 'plant_sim',
           '--namespaces', namespaces, '--ros-args', '--params-file', str(CONFIG)]
    out = subprocess.run(cmd, env=ros_env(DOMAIN + 2), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 2 and 'Traceback' not in out.stderr, out.stderr[-2000:]
    assert '--namespaces' in out.stderr, out.stderr[-2000:]
