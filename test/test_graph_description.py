"""
The one description of the graph (scp_ros.experiments.graph) and its command line, without ROS.

Stand-in executables (small Python scripts named like the nodes) record their command line and
the order in which they are stopped, so the nodes, their arguments, the readiness list and the
stop by pid are checked in a second or two.
"""
from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest

from scp_ros.experiments.graph import Graph, installed_launcher, joint_nodes, STOP_ORDER

STAND_IN = """\
import os, signal, sys, time
label = os.path.basename(sys.argv[0])
def record(what):
    with open(os.environ['STAND_IN_RECORD'], 'a') as f:
        f.write(f'{what} {label} ' + ' '.join(sys.argv[1:]) + '\\n')
def stop(*_):
    record('stopped')
    sys.exit(0)
signal.signal(signal.SIGINT, stop if label != os.environ.get('STAND_IN_DEAF') else signal.SIG_IGN)
record('started')
if label == os.environ.get('STAND_IN_FAIL'):      # refuses its arguments at start-up
    print(f'{label}: error: argument --angle-deg: invalid float value', flush=True)
    sys.exit(2)
if label in ('plant_sim', 'compose'):
    time.sleep(float(os.environ.get('STAND_IN_PLANT_S', '0.5')))
    record('ended')
    sys.exit(int(os.environ.get('STAND_IN_PLANT_RC', '0')))
while True:
    time.sleep(0.02)
"""


@pytest.fixture
def prefix(tmp_path) -> Path:
    """Make an install prefix whose lib/scp_ros holds a stand-in for every node."""
    lib = tmp_path / 'install' / 'lib' / 'scp_ros'
    lib.mkdir(parents=True)
    for name in (*STOP_ORDER, 'compose'):
        exe = lib / name
        exe.write_text(f'#!{sys.executable}\n{STAND_IN}')
        exe.chmod(0o755)
    return tmp_path / 'install'


def records(path: Path) -> list[list[str]]:
    return [line.split() for line in path.read_text().splitlines()] if path.exists() else []


def stand_in_env(tmp_path, **extra) -> dict[str, str]:
    return dict(os.environ, SCP_ROS_NO_ROS2='1', STAND_IN_RECORD=str(tmp_path / 'record.txt'),
                **extra)


def test_a_joint_is_its_nodes_with_plant_sim_last_waiting_for_the_others(tmp_path):
    nodes = joint_nodes('/arm', lockstep=True, duration=8.0, params={'plant.seed': 3},
                        setpoint=('--profile', 'composite_sine'), record=tmp_path / 'bag',
                        profile='composite_sine', controller={'mpc_controller.pairing_wait': 1.0},
                        plant={'sim.disturbance': 'paper'}, also_wait_for=('monitor',))
    assert [n.executable for n in nodes] == ['recorder', 'setpoint', 'mpc_controller',
                                             'sensor_bridge', 'plant_sim']
    by = {n.executable: n for n in nodes}
    assert all(n.ns == '/arm' and n.params['plant.seed'] == 3 for n in nodes)
    assert by['plant_sim'].params['sim.wait_for_nodes'] == (
        'sensor_bridge,mpc_controller,setpoint,recorder,monitor')
    assert 'use_sim_time' not in by['plant_sim'].params        # it publishes /clock itself
    assert all(by[e].params['use_sim_time'] is True for e in STOP_ORDER if e != 'plant_sim')
    assert by['plant_sim'].params['sim.disturbance'] == 'paper'
    assert 'sim.disturbance' not in by['mpc_controller'].params
    assert by['mpc_controller'].params['mpc_controller.pairing_wait'] == 1.0
    assert by['setpoint'].args == ('--profile', 'composite_sine')
    assert by['recorder'].params['recorder.path'] == (tmp_path / 'bag').resolve()
    bare = joint_nodes(lockstep=False, tag='j0')
    assert [n.label for n in bare] == ['j0_mpc_controller', 'j0_sensor_bridge', 'j0_plant_sim']
    assert bare[-1].params['sim.wait_for_nodes'] == 'sensor_bridge,mpc_controller'


@pytest.mark.slow
def test_graph_stops_controller_first_recorder_last_and_kills_a_deaf_node(
        tmp_path, prefix, config_path):
    g = Graph(tmp_path / 'logs', config=config_path, launcher=installed_launcher(prefix),
              env=stand_in_env(tmp_path, STAND_IN_PLANT_S='30', STAND_IN_DEAF='setpoint'))
    g.start_all(joint_nodes(lockstep=False, setpoint=('--angle-deg', '5'),
                            record=tmp_path / 'bag', params={'mpc.tde': False}))
    end = time.monotonic() + 20.0
    while len(records(tmp_path / 'record.txt')) < 5 and time.monotonic() < end:
        time.sleep(0.05)
    started = {r[1]: r[2:] for r in records(tmp_path / 'record.txt') if r[0] == 'started'}
    assert sorted(started) == sorted(STOP_ORDER)
    assert started['setpoint'][:2] == ['--angle-deg', '5']
    assert started['mpc_controller'][:5] == ['--ros-args', '--params-file', str(config_path),
                                             '-r', '__ns:=/scp']
    assert 'mpc.tde:=false' in started['mpc_controller']
    pids = {label: p.pid for label, p in g.procs.items()}
    codes = g.stop(grace=1.0)
    stopped = [r[1] for r in records(tmp_path / 'record.txt') if r[0] == 'stopped']
    assert stopped == ['mpc_controller', 'sensor_bridge', 'plant_sim', 'recorder']
    assert codes == {'recorder': 0, 'setpoint': -signal.SIGKILL, 'mpc_controller': 0,
                     'sensor_bridge': 0, 'plant_sim': 0}
    assert g.stop() == codes                                   # twice is harmless
    for pid in pids.values():
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)


def graph_cli(tmp_path, prefix, config_path, *args, **env) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, '-m', 'scp_ros.cli.graph', '--prefix', str(prefix), '--logs',
         str(tmp_path / 'logs'), '--config', str(config_path), *args],
        env=stand_in_env(tmp_path, **env), stderr=subprocess.PIPE, text=True)


def test_graph_command_runs_until_plant_sim_ends_and_passes_its_code_on(tmp_path, prefix,
                                                                        config_path):
    p = graph_cli(tmp_path, prefix, config_path, '--ns', '/j', '--lockstep', '--duration', '3',
                  '-p', 'plant.seed:=3', '--plant', 'sim.device:=serial_pty', '--',
                  '--profile', 'angle_steps', STAND_IN_PLANT_S='0.2', STAND_IN_PLANT_RC='3')
    _, err = p.communicate(timeout=60)
    assert p.returncode == 3 and 'plant_sim exited with code 3' in err, err
    rows = records(tmp_path / 'record.txt')
    started = {r[1]: r[2:] for r in rows if r[0] == 'started'}
    assert sorted(started) == ['mpc_controller', 'plant_sim', 'sensor_bridge', 'setpoint']
    plant = started['plant_sim']
    assert {'__ns:=/j', 'plant.seed:=3', 'sim.device:=serial_pty', 'sim.lockstep:=true',
            'sim.duration:=3.0', 'sim.wait_for_nodes:=sensor_bridge,mpc_controller,setpoint'
            } <= set(plant)
    assert 'use_sim_time:=true' in started['setpoint'] and started['setpoint'][:2] == [
        '--profile', 'angle_steps']
    assert [r[1] for r in rows if r[0] == 'stopped'] == ['mpc_controller', 'sensor_bridge',
                                                         'setpoint']


@pytest.mark.slow
def test_sigterm_to_the_graph_command_stops_every_node(tmp_path, prefix, config_path):
    p = graph_cli(tmp_path, prefix, config_path, STAND_IN_PLANT_S='60')
    end = time.monotonic() + 30.0
    while len(records(tmp_path / 'record.txt')) < 3 and time.monotonic() < end:
        time.sleep(0.05)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and 'stopping the graph' in err, err
    rows = records(tmp_path / 'record.txt')
    assert [r[1] for r in rows if r[0] == 'stopped'] == ['mpc_controller', 'sensor_bridge',
                                                         'plant_sim']


def test_composed_graph_command_runs_one_compose_process_with_each_nodes_params(
        tmp_path, prefix, config_path):
    import yaml
    p = graph_cli(tmp_path, prefix, config_path, '--ns', '/j', '--lockstep', '--composed',
                  '--duration', '3', '--controller', 'mpc_controller.pairing_wait:=1.0', '--',
                  '--profile', 'angle_steps', STAND_IN_PLANT_S='0.2', STAND_IN_PLANT_RC='3')
    _, err = p.communicate(timeout=60)
    assert p.returncode == 3 and 'compose exited with code 3' in err, err
    rows = records(tmp_path / 'record.txt')
    assert [r[1] for r in rows if r[0] == 'started'] == ['compose']
    args = next(r[2:] for r in rows if r[0] == 'started')
    ros = args.index('--ros-args')
    assert args[:ros] == ['--nodes', 'setpoint,mpc_controller,sensor_bridge,plant_sim', '--',
                          '--profile', 'angle_steps']
    assert args[ros:] == ['--ros-args', '--params-file', str(config_path), '--params-file',
                          str(tmp_path / 'logs' / 'compose_params.yaml'), '-r', '__ns:=/j']
    tree = yaml.safe_load((tmp_path / 'logs' / 'compose_params.yaml').read_text())
    assert tree['/j/mpc_controller']['ros__parameters']['mpc_controller'] == {
        'pairing_wait': 1.0}
    assert tree['/j/plant_sim']['ros__parameters']['sim'] == {
        'lockstep': True, 'duration': 3.0,
        'wait_for_nodes': 'sensor_bridge,mpc_controller,setpoint'}


def test_composed_nodes_of_several_namespaces_must_be_the_same_set(tmp_path, config_path):
    g = Graph(tmp_path, config=config_path)
    nodes = [*joint_nodes('/a', lockstep=True), *joint_nodes('/b', lockstep=True)[1:]]
    with pytest.raises(ValueError, match='namespace /b has'):
        g.start_composed(nodes)
    assert g.procs == {}


def test_graph_command_refuses_a_parameter_without_a_value(tmp_path, prefix, config_path):
    p = graph_cli(tmp_path, prefix, config_path, '-p', 'plant.seed')
    _, err = p.communicate(timeout=60)
    assert p.returncode != 0 and "-p wants NAME:=VALUE, not 'plant.seed'" in err, err
    assert records(tmp_path / 'record.txt') == []


@pytest.mark.parametrize('fails', ['setpoint', 'recorder'])
def test_a_node_that_fails_at_start_up_ends_the_graph_with_its_code(tmp_path, prefix, config_path,
                                                                    fails):
    """plant_sim waited for ever for a node that had refused its arguments: the graph hung."""
    p = graph_cli(tmp_path, prefix, config_path, '--record', str(tmp_path / 'bag'), '--',
                  '--angle-deg', 'abc', STAND_IN_PLANT_S='60', STAND_IN_FAIL=fails)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 2, err
    assert (f'{fails} exited with code 2 before plant_sim ended: {fails}: error: argument '
            '--angle-deg: invalid float value; stopping the graph') in err, err
    # (plant_sim waits 60 s: communicate's 30 s would have run out; the others may be stopped
    # before their SIGINT handler is in place, so their 'stopped' records are not asked for)


@pytest.mark.parametrize('item, named', [
    ('plant.seed:=abc', "parameter 'plant.seed' in -p plant.seed:=abc: 'abc' is not allowed"),
    ('mpc.N_p:=3.5', "parameter 'mpc.N_p' in -p mpc.N_p:=3.5: 3.5 is not allowed"),
    ('mpc.weigth_du:=0.1', "unknown parameter 'mpc.weigth_du'"),
])
def test_graph_command_checks_each_parameter_value_before_starting(tmp_path, prefix, config_path,
                                                                   item, named):
    """A -p of the wrong type for a key the params file sets was dropped by rcl for the file's."""
    p = graph_cli(tmp_path, prefix, config_path, '-p', item)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and named in err, err
    assert records(tmp_path / 'record.txt') == []


@pytest.mark.parametrize('script, args, says', [
    ('run_experiment.sh', ['angle_steps', '--duration', '0'],
     "--duration must be a positive number of seconds, not '0'"),     # was: run for ever
    ('run_experiment.sh', ['angle_steps', '--seed'], 'option --seed needs a value'),
    ('run_experiment.sh', ['angle_steps', '--ns', '/scp/'], "--ns '/scp/' is not a ROS namespace"),
    ('start_graph.sh', ['--ns', 'bad ns'], "--ns 'bad ns' is not a ROS namespace"),
    ('start_graph.sh', ['--duration', '-1'], 'a positive number of seconds'),
    ('start_graph.sh', ['--ns'], 'option --ns needs a value'),
    ('start_graph.sh', ['--config', str(Path(__file__).resolve().parent)], 'is not a file'),
    ('start_graph.sh', ['--config', 'TYPO'], "unknown parameter 'mpc.weigth_du'"),  # was rc 1
])
def test_the_scripts_refuse_a_bad_option_by_name_before_starting(script, args, says, tmp_path):
    root = Path(__file__).resolve().parents[1]
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**:\n  ros__parameters:\n    mpc: {weigth_du: 1.0}\n')
    args = [str(typo) if a == 'TYPO' else a for a in args]
    out = subprocess.run([str(root / 'scripts' / script), *args], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 2 and says in out.stderr, out.stderr[-2000:]
    assert 'graph running' not in out.stdout


def test_the_demo_script_shows_its_help_and_run_experiments():
    """--help went to run_experiment.sh, then the demo read results it had not made."""
    root = Path(__file__).resolve().parents[1]
    out = subprocess.run([str(root / 'scripts' / 'run_demo.sh'), '--help'], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and 'The main job' in out.stdout, out.stderr[-2000:]
    assert 'run_experiment.sh NAME' in out.stdout and 'Traceback' not in out.stderr


@pytest.mark.parametrize('node', ['plant_sim', 'sensor_bridge', 'mpc_controller', 'recorder'])
def test_a_node_answers_help_and_refuses_arguments_it_does_not_take(node):
    """Both started the node, which then ignored them."""
    cmd = [sys.executable, '-m', f'scp_ros.nodes.{node}']
    helped = subprocess.run([*cmd, '--help'], capture_output=True, text=True, timeout=60)
    assert helped.returncode == 0 and helped.stdout.startswith(f'usage: {node} [--ros-args')
    refused = subprocess.run([*cmd, '--bogus', '--ros-args', '-p', 'plant.seed:=1'],
                             capture_output=True, text=True, timeout=60)
    assert refused.returncode == 2, refused.stderr[-2000:]
    assert f'{node}: unexpected arguments --bogus:' in refused.stderr
    missing = subprocess.run([*cmd, '--ros-args', '--params-file', '/nonexistent.yaml'],
                             capture_output=True, text=True, timeout=60)    # was rcl's traceback
    assert missing.returncode == 2 and 'Traceback' not in missing.stderr, missing.stderr[-2000:]
    assert "configuration error: Failed to parse ROS arguments: Couldn't parse params file: " \
        "'--params-file /nonexistent.yaml'" in missing.stderr


def test_graph_command_takes_a_joints_own_parameter_of_a_robot(tmp_path, prefix, config_path):
    """``wrist.mpc.weight_du`` names a key of the robot's wrist: checked as such, passed on."""
    p = graph_cli(tmp_path, prefix, config_path.parent / 'scp_robot.yaml', '--lockstep',
                  '--duration', '3', '-p', 'wrist.mpc.weight_du:=0.2', STAND_IN_PLANT_S='0.2')
    _, err = p.communicate(timeout=60)
    assert p.returncode == 0, err
    started = {r[1]: r[2:] for r in records(tmp_path / 'record.txt') if r[0] == 'started'}
    assert 'wrist.mpc.weight_du:=0.2' in started['mpc_controller']
