"""
plant_sim and sensor_bridge serving two joints, in this process, against faults of one joint.

The nodes' callbacks are called as the executor would, their publishers recorded (as in
test_node_robustness.py): plant_sim's frames go to the bridge, a stand-in controller's pwm_cmd
goes through the bridge, its device/pwm back to plant_sim. A refused row, a frozen sensor or a
trip of one joint zeroes that joint only; a message for other joints is refused by name.
"""
import copy
import math

import numpy as np
import pytest
from scp_ros.config.spec import ParamError
from scp_ros.layouts import DeviceSample, Duties, GroundTruth
from scp_ros.nodes import plant_sim
from scp_ros.nodes.diagnostics import ERROR, OK, WARN
from scp_ros.nodes.messages import fill_rows, rows_of
from scp_ros.nodes.sensor_bridge import SensorBridge
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
import test_node_robustness as robustness

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
Recorded = robustness.Recorded
ros = robustness.ros   # the in-process node fixture: rclpy in its ROS domain, params as overrides
JOINTS = ('elbow', 'wrist')
ROBOT = {'joints': '[elbow, wrist]', 'wrist.plant.seed': 7, 'wrist.plant.kappa': 5.0,
         'use_sim_time': 'true'}


def statuses_of(node):
    """Return the node's /diagnostics statuses now: {name: {level, message, values...}}."""
    rec = Recorded(node.pub_diag)
    node.diagnostics.now()
    return {s.name: {'level': s.level[0], 'message': s.message,
                     **{kv.key: kv.value for kv in s.values}} for s in rec.messages[-1].status}


def duties(rows, joints=JOINTS):
    return fill_rows(Float64MultiArray(), [Duties(*r) for r in rows], joints)


def subscription(node, topic):
    return next(s for s in node.subscriptions if s.topic_name.endswith(topic))


def service(node, name):
    return next(s for s in node.services if s.srv_name.endswith(name))


class Loop:
    """plant_sim -> sensor_bridge -> (pwm_cmd) -> sensor_bridge -> plant_sim, a sample a step."""

    def __init__(self, plant, bridge, monkeypatch):
        self.plant, self.bridge = plant, bridge
        self.now = 1000.0   # plant_sim's monotonic clock (its device watchdog)
        monkeypatch.setattr(plant_sim.time, 'monotonic', lambda: self.now)
        self.samples, self.truth = Recorded(plant.pub_sample), Recorded(plant.pub_truth)
        self.pwm, self.joint_states = Recorded(bridge.pub_pwm), Recorded(bridge.pub_joint)
        self.temps = {p.topic_name: Recorded(p) for p in bridge.pub_temp}
        self.frame_sub = subscription(bridge, 'device/sample')
        self.cmd_sub = subscription(bridge, 'pwm_cmd')
        self.pwm_sub = subscription(plant, 'device/pwm')

    def step(self, rows, edit_frame=None):
        """One sample: the frame (changed by ``edit_frame(data)``), the command ``rows``."""
        self.now += 0.04
        self.plant._tick_wall()
        frame = copy.deepcopy(self.samples.messages[-1])
        if edit_frame is not None:
            frame.data = edit_frame(list(frame.data))
        self.frame_sub.callback(frame)
        self.cmd_sub.callback(duties(rows))
        self.pwm_sub.callback(self.pwm.messages[-1])

    def sent(self):
        """Return the newest device/pwm as one duty pair per joint."""
        return [r.to_array() for r in rows_of(self.pwm.messages[-1], Duties, JOINTS)]


@pytest.fixture
def robot(ros, monkeypatch):
    """Yield the loop of a plant_sim and a sensor_bridge: one context, the same parameters."""
    plant = ros(plant_sim.PlantSim, ROBOT)
    bridge = SensorBridge()
    bridge.autostart()      # what run() does: configure + activate
    yield Loop(plant, bridge, monkeypatch)
    bridge.destroy_node()


def test_two_joints_round_trip_one_message_per_sample(robot):
    for _ in range(10):
        robot.step([(0.25, 0.1), (0.0, 0.2)])
    sample = robot.samples.messages[-1]
    assert [(d.label, d.size, d.stride) for d in sample.layout.dim] == [
        ('joints:elbow,wrist', 2, 8), ('fields', 4, 4)]
    frames = rows_of(sample, DeviceSample, JOINTS)
    truth = rows_of(robot.truth.messages[-1], GroundTruth, JOINTS)
    assert frames[0].t == frames[1].t == truth[0].t
    js = robot.joint_states.messages[-1]
    assert list(js.name) == list(JOINTS) and len(js.position) == len(js.velocity) == 2
    assert sorted(t.rsplit('/', 3)[-3] + '/' + t.rsplit('/', 2)[-2] for t in robot.temps) == [
        'elbow/bundle_1', 'elbow/bundle_2', 'wrist/bundle_1', 'wrist/bundle_2']
    for topic, rec in robot.temps.items():
        m = rec.messages[-1]
        assert topic.endswith(f'{m.header.frame_id}/temperature') and len(rec.messages) == 10
        assert m.header.stamp == js.header.stamp
    np.testing.assert_allclose(robot.sent(), [[0.25, 0.1], [0.0, 0.2]])
    np.testing.assert_allclose([j.rig.applied_duty for j in robot.plant.robot.members],
                               [[0.25, 0.1], [0.0, 0.2]], atol=1e-3)
    # each joint its own plant: the wrist's stiffer bundles (kappa 5) and seed
    assert [j.rig.config.values['plant.kappa'] for j in robot.plant.robot.members] == [3.0, 5.0]
    names = {s.srv_name for s in robot.bridge.services}
    assert {'~/reset', '~/enable', '~/elbow/reset', '~/elbow/enable', '~/wrist/reset',
            '~/wrist/enable'} <= names, names
    for node in (robot.plant, robot.bridge):
        fqn = node.get_fully_qualified_name()
        statuses = statuses_of(node)
        assert list(statuses) == [fqn, f'{fqn}: elbow', f'{fqn}: wrist']
        assert all(s['level'] == OK for s in statuses.values()), statuses


def test_a_refused_row_of_one_joint_zeroes_that_joint_only(robot):
    for _ in range(5):
        robot.step([(0.2, 0.2), (0.2, 0.2)])
    robot.step([(0.2, 0.2), (0.2, math.nan)])
    np.testing.assert_allclose(robot.sent(), [[0.2, 0.2], [0.0, 0.0]])
    fqn = robot.bridge.get_fully_qualified_name()
    statuses = statuses_of(robot.bridge)
    assert statuses[f'{fqn}: elbow']['level'] == OK
    wrist = statuses[f'{fqn}: wrist']
    assert wrist['level'] == WARN and wrist['dropped_commands'] == '1', wrist
    assert statuses[fqn]['message'] == 'wrist: pwm_cmd dropped: non-finite duty [0.2, nan]'
    robot.step([(0.2, 0.2), (0.2, 0.2)])
    np.testing.assert_allclose(robot.sent(), [[0.2, 0.2], [0.2, 0.2]])

    # a frame row: that joint's readings untrusted (zero heating), nan on joint_states
    def bad_wrist(data):
        data[6] = math.inf
        return data
    n_temps = {t: len(r.messages) for t, r in robot.temps.items()}
    robot.step([(0.2, 0.2), (0.2, 0.2)], bad_wrist)
    js = robot.joint_states.messages[-1]
    assert math.isfinite(js.position[0]) and math.isnan(js.position[1])
    assert {t: len(r.messages) - n_temps[t] for t, r in robot.temps.items()} == {
        t: int('/elbow/' in t) for t in robot.temps}
    np.testing.assert_allclose(robot.sent(), [[0.2, 0.2], [0.0, 0.0]])

    # plant_sim: a refused device/pwm row zeroes that joint's rig
    robot.pwm_sub.callback(duties([(0.4, 0.4), (math.inf, 0.4)]))
    robot.now += 0.04
    robot.plant._tick_wall()
    np.testing.assert_allclose([j.rig.applied_duty for j in robot.plant.robot.members],
                               [[0.4, 0.4], [0.0, 0.0]], atol=1e-3)
    fqn = robot.plant.get_fully_qualified_name()
    statuses = statuses_of(robot.plant)
    assert statuses[f'{fqn}: elbow']['level'] == OK
    assert statuses[f'{fqn}: wrist']['level'] == ERROR
    assert statuses[f'{fqn}: wrist']['bad_commands'] == '1'
    assert statuses[fqn]['bad_commands'] == '1'


def test_a_frozen_sensor_of_one_joint_latches_that_joint_only(robot):
    frozen = []

    def freeze_wrist(data):
        frozen[:] = frozen or data[6:8]
        data[6:8] = frozen
        return data
    for _ in range(150):
        robot.step([(0.2, 0.2), (0.2, 0.2)], freeze_wrist)
    elbow, wrist = robot.sent()
    assert min(elbow) > 0.0 and wrist == [0.0, 0.0]
    fqn = robot.bridge.get_fully_qualified_name()
    statuses = statuses_of(robot.bridge)
    assert statuses[f'{fqn}: elbow']['level'] == OK and statuses[f'{fqn}: elbow']['latched'] == ''
    assert statuses[f'{fqn}: wrist']['level'] == ERROR and statuses[f'{fqn}: wrist']['latched']
    assert statuses[fqn]['level'] == ERROR and statuses[fqn]['message'].startswith('wrist: ')
    # the wrist's reset is refused while its sensor still reads the same; the elbow's passes
    answer = service(robot.bridge, 'wrist/reset').callback(Trigger.Request(), Trigger.Response())
    assert not answer.success and answer.message.startswith('wrist: reset refused: ')
    answer = service(robot.bridge, 'elbow/reset').callback(Trigger.Request(), Trigger.Response())
    assert answer.success and answer.message == 'elbow: nothing to reset'
    # disarming the elbow holds it at zero too (the wrist stays latched); ~/enable arms both
    answer = service(robot.bridge, 'elbow/enable').callback(SetBool.Request(data=False),
                                                            SetBool.Response())
    assert answer.success and answer.message == 'elbow: disarmed: zero heating'
    robot.step([(0.2, 0.2), (0.2, 0.2)], freeze_wrist)
    assert robot.sent() == [[0.0, 0.0], [0.0, 0.0]]
    answer = service(robot.bridge, '~/enable').callback(SetBool.Request(data=True),
                                                        SetBool.Response())
    assert answer.message == ('elbow: armed: heating allowed; '
                              'wrist: armed: heating allowed (already)')


def test_a_message_for_other_joints_is_refused_by_name_and_zeroes_all(robot):
    for _ in range(5):
        robot.step([(0.2, 0.2), (0.2, 0.2)])
    robot.cmd_sub.callback(duties([(0.2, 0.2), (0.2, 0.2)], ('elbow', 'knee')))
    assert robot.sent() == [[0.0, 0.0], [0.0, 0.0]]
    message = statuses_of(robot.bridge)[robot.bridge.get_fully_qualified_name()]['message']
    assert "'joints:elbow,knee'" in message and "'joints:elbow,wrist'" in message, message
    robot.cmd_sub.callback(Float64MultiArray(data=[0.2, 0.2]))    # a single joint's pwm_cmd
    assert robot.sent() == [[0.0, 0.0], [0.0, 0.0]]
    assert 'a single-joint message' in robot.bridge.last_error
    n = len(robot.joint_states.messages)
    robot.frame_sub.callback(Float64MultiArray(data=[0.0, 0.0, 30.0, 30.0]))
    assert len(robot.joint_states.messages) == n                    # nothing to publish
    assert robot.bridge.last_error.startswith('elbow: dropped device frame: device/sample: ')
    robot.pwm_sub.callback(duties([(0.2, 0.2), (0.2, 0.2)], ('wrist', 'elbow')))
    assert all(np.all(j.duty == 0.0) for j in robot.plant.robot.members)
    assert "'joints:wrist,elbow'" in robot.plant.last_error


@pytest.mark.parametrize('cls,params,name', [
    (plant_sim.PlantSim, {'sim.device': 'serial_pty'}, "parameter 'sim.device'"),
    (plant_sim.PlantSim, {'sim.device': 'firmware'}, "parameter 'sim.device'"),
    (SensorBridge, {'sensor_bridge.backend': 'serial'}, "parameter 'sensor_bridge.backend'"),
])
def test_a_serial_device_with_several_joints_is_refused_by_name(ros, cls, params, name):
    with pytest.raises(ParamError, match=name) as refused:
        ros(cls, {**ROBOT, **params})
    assert "['elbow', 'wrist']" in str(refused.value)


def test_an_over_temperature_trip_of_one_joint_cuts_off_that_joint_only(robot):
    for _ in range(5):
        robot.step([(0.2, 0.2), (0.2, 0.2)])

    def hot_elbow_bundle_2(data):
        data[3] = 85.0          # above safety.T_cutoff (80 degC)
        return data
    for _ in range(4):
        robot.step([(0.2, 0.2), (0.2, 0.2)], hot_elbow_bundle_2)
    elbow, wrist = robot.sent()
    assert list(elbow) == [0.0, 0.0] and min(wrist) > 0.0   # both elbow bundles, as the device
    fqn = robot.bridge.get_fully_qualified_name()
    statuses = statuses_of(robot.bridge)
    assert 'bundle 2 cut off' in statuses[f'{fqn}: elbow']['latched']
    assert statuses[f'{fqn}: elbow']['level'] == ERROR
    assert statuses[f'{fqn}: wrist']['level'] == OK and statuses[f'{fqn}: wrist']['latched'] == ''
    answer = service(robot.bridge, '~/reset').callback(Trigger.Request(), Trigger.Response())
    assert not answer.success and answer.message.startswith('elbow: reset refused: bundle 2 ')
    assert answer.message.endswith('; wrist: nothing to reset')


def test_in_lockstep_one_device_pwm_advances_every_joint_by_one_sample(ros, monkeypatch):
    plant = ros(plant_sim.PlantSim, {**ROBOT, 'sim.lockstep': 'true', 'sim.start_delay': 0.0})
    samples, clock = Recorded(plant.pub_sample), Recorded(plant.pub_clock)
    Recorded(plant.pub_truth)
    monkeypatch.setattr(plant, '_graph_ready', lambda: True)
    plant._startup()                                              # the first sample goes out
    pwm_sub = subscription(plant, 'device/pwm')
    for k in range(1, 4):
        assert len(samples.messages) == k and plant.waiting
        pwm_sub.callback(duties([(0.2, 0.0), (0.0, 0.2)]))
        assert [j.rig.t for j in plant.robot.members] == pytest.approx([k * plant.Ts] * 2)
    frames = rows_of(samples.messages[-1], DeviceSample, JOINTS)
    assert [f.t for f in frames] == pytest.approx([3 * plant.Ts] * 2)
    stamp = clock.messages[-1].clock
    assert stamp.sec + stamp.nanosec * 1e-9 == pytest.approx(3 * plant.Ts)
    np.testing.assert_allclose([j.rig.applied_duty for j in plant.robot.members],
                               [[0.2, 0.0], [0.0, 0.2]], atol=1e-3)
