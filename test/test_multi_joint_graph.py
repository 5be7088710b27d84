"""
Three joints served by one process per role, one of them given a sensor fault.

The graph of the shipped nodes in lockstep with ``joints: [a, b, c]``; joint ``c``'s bundle-1
IR calibration is halved (``c.bridge.temperature_gain_1: 0.5``, a typo its safety layer must
catch). Joint ``c``'s bundle 1 is latched off with ERROR naming the sensor; ``a`` and ``b`` keep
tracking their setpoints, and nothing of theirs is zeroed.
"""
from pathlib import Path
import subprocess
import time

from graph_util import CONFIG
import numpy as np
import pytest
import ros_domains
from scp_ros.cli.plot import joint_rows, read_bag, runlogs_from_bag
from scp_ros.experiments import graph as description
from scp_ros.layouts import Duties
from scp_ros.units import DEG
import yaml

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[1]

DOMAIN = ros_domains.claim()
JOINTS = ['a', 'b', 'c']
ERROR = 2   # diagnostic_msgs/DiagnosticStatus.ERROR as a bag stores it
ANGLE_DEG, T_S, DURATION = 5.0, 10.0, 40.0


def robot_params(tmp_path):
    """Return the shipped params file with three joints, c's IR 1 calibration halved."""
    doc = yaml.safe_load(CONFIG.read_text())
    shared = doc['/**']['ros__parameters']
    shared['joints'] = JOINTS
    shared['b'] = {'plant': {'seed': 1}}
    shared['c'] = {'plant': {'seed': 2}, 'bridge': {'temperature_gain_1': 0.5}}
    path = tmp_path / 'robot.yaml'
    path.write_text(yaml.safe_dump(doc))
    return path


def test_a_sensor_fault_on_one_joint_stops_that_joint_only(tmp_path):
    bag = tmp_path / 'run'
    g = description.Graph(tmp_path, DOMAIN, robot_params(tmp_path))
    try:
        g.start_all(description.joint_nodes(
            '/scp', lockstep=True, duration=DURATION, record=bag,
            setpoint=('--angle-deg', str(ANGLE_DEG), '--temperature-offset', str(T_S)),
            controller={'mpc_controller.pairing_wait': 1.0,
                        'mpc_controller.wait_for_setpoint': True}))
        assert g.wait('plant_sim', 240.0) == 0, g.log('plant_sim')
        time.sleep(2.0)                     # the recorder takes in the last samples
    finally:
        g.stop()

    logs = runlogs_from_bag(bag)
    assert sorted(logs) == JOINTS
    topics, values = read_bag(bag)
    duties = joint_rows(topics['device/pwm'], Duties, tuple(JOINTS), bag)
    for joint in JOINTS:
        log = logs[joint]
        assert log.t.size >= 0.9 * DURATION * 25, (joint, log.t.size)
        assert max(np.max(log.T1), np.max(log.T2)) <= 80.5, joint   # no bundle overheated
    for joint in ('a', 'b'):                # the healthy joints reach and hold their angle
        log = logs[joint]
        late = log.t > log.t[-1] - 10.0
        assert np.max(np.abs(log.theta[late] - ANGLE_DEG * DEG)) < 0.3 * DEG, joint
        sent = np.asarray(duties[JOINTS.index(joint)])
        # (the last messages are the zeros every node sends as it stops)
        assert np.all(np.sum(sent[-60:-10], axis=1) > 0.0), f'{joint} was zeroed'
    # c: the fault of its sensor 1 latched bundle 1 off from the first samples (its safety
    # layer's rule: the bundle whose reading is wrong; bundle 2 stays under its trusted sensor)
    sent_c = np.asarray(duties[JOINTS.index('c')])
    heated_1 = np.flatnonzero(sent_c[:, 0] > 0.0)
    assert heated_1.size == 0 or heated_1[-1] < 5, f'c bundle 1 heated at {heated_1[-3:]}'
    statuses = [s for arr in topics['diagnostics'] for s in arr.status
                if s.name == '/scp/sensor_bridge: c']
    assert statuses and statuses[-1].level == ERROR, statuses[-1:]
    assert 'sensor' in statuses[-1].message, statuses[-1].message
    assert not any(s.level == ERROR for arr in topics['diagnostics'] for s in arr.status
                   if s.name in ('/scp/sensor_bridge: a', '/scp/sensor_bridge: b'))


def start_graph_robot(tmp_path, *args: str, timeout: float) -> tuple[str, str]:
    """
    Run ``start_graph.sh --config config/scp_robot.yaml --ns /arm --lockstep ARGS`` to its end.

    Return its output and error text; its exit code must be 0. Logs go to ``tmp_path/logs``.
    """
    env = dict(description.ros_env(DOMAIN), SCP_ROS_LOGS=str(tmp_path / 'logs'))
    proc = subprocess.Popen([str(ROOT / 'scripts' / 'start_graph.sh'), '--config',
                             str(ROOT / 'config' / 'scp_robot.yaml'), '--ns', '/arm',
                             '--lockstep', *args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:    # the script's trap stops every node it started
            proc.terminate()
            out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, out[-2000:] + err[-3000:]
    return out, err


def test_the_shipped_robot_file_runs_from_start_graph(tmp_path):
    """
    ``start_graph.sh --config config/scp_robot.yaml``: both joints reach the angle asked.

    The script prints each joint's setpoint topics; the recorded bag holds a row per joint.
    """
    bag = tmp_path / 'bag'
    out, _ = start_graph_robot(tmp_path, '--duration', '15', '--record', str(bag), '--',
                               '--angle-deg', str(ANGLE_DEG), '--stiffness', '0.45',
                               timeout=180)
    assert '/arm/elbow/setpoint/angle' in out, out
    logs = runlogs_from_bag(bag)
    assert sorted(logs) == ['elbow', 'wrist']
    for joint, log in logs.items():
        late = log.t > log.t[-1] - 5.0
        assert np.max(np.abs(log.theta[late] - ANGLE_DEG * DEG)) < 0.3 * DEG, joint
        assert max(np.max(log.T1), np.max(log.T2)) <= 80.5, joint


def test_a_setpoint_node_for_some_joints_does_not_hold_the_lockstep_graph(tmp_path):
    """
    ``start_graph.sh --lockstep -- --joints elbow``: the run starts and ends.

    The controller waited for a setpoint of every joint before it said ready, and the wrist
    never had one: plant_sim waited for ever.
    """
    start_graph_robot(tmp_path, '--duration', '3', '--', '--joints', 'elbow', '--angle-deg',
                      str(ANGLE_DEG), timeout=120)
    plant = (tmp_path / 'logs' / 'plant_sim.log').read_text()
    assert 'simulation done: 75 samples' in plant, plant[-2000:]
