"""
mpc_controller with several joints, in this process: one JointLoop per joint, one command for all.

Two joints, ``elbow`` and ``wrist``: one joint_states message per sample with both, each joint's
temperatures on its own topics; a joint whose data go stale or bad gets zero heating alone,
``J.mpc.*`` reaches only J's controller, a trajectory may carry either joint.
"""
import math

import pytest
from rclpy.exceptions import ParameterNotDeclaredException
from rclpy.parameter import Parameter
from scp_ros.layouts import ControllerState, Duties
from scp_ros.nodes.diagnostics import ERROR, OK
from scp_ros.nodes.messages import rows_of
from scp_ros.nodes.stamps import to_stamp
from sensor_msgs.msg import JointState, Temperature
from std_msgs.msg import Float64
import test_node_robustness as robustness

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
Recorded, trajectory = robustness.Recorded, robustness.trajectory
ros = robustness.ros   # the in-process node fixture: rclpy in its ROS domain, params as overrides
JOINTS = ('elbow', 'wrist')


@pytest.fixture
def robot(ros):
    from scp_ros.nodes.mpc_controller import MpcController
    node = ros(MpcController, {'joints': '[elbow,wrist]', 'mpc_controller.pairing_wait': 5.0})
    node.cmd = Recorded(node.pub_cmd)
    node.state = Recorded(node.pub_state)
    node.diag = Recorded(node.pub_diag)
    node.subs = {s.topic_name.lstrip('/'): s for s in node.subscriptions}   # namespace /
    for j in JOINTS:
        node.subs[f'{j}/setpoint/temperature_offset'].callback(Float64(data=10.0))
    return node


def feed(node, t, theta=(0.0, 0.0), temps=('elbow', 'wrist'), T=30.0):
    """One sample: joint_states with both joints, then the temperatures of the joints ``temps``."""
    js = JointState(name=list(JOINTS), position=[float(x) for x in theta], velocity=[0.0, 0.0])
    js.header.stamp = to_stamp(t)
    node.joint_sub.callback(js)
    for k, sub in enumerate(node.temp_subs):
        if JOINTS[k // 2] in temps:
            m = Temperature(temperature=T)
            m.header.stamp = to_stamp(t)
            sub.callback(m)


def rows(node):
    """Return the newest pwm_cmd and controller/state, one row per joint each."""
    return (rows_of(node.cmd.messages[-1], Duties, JOINTS),
            rows_of(node.state.messages[-1], ControllerState, JOINTS))


def statuses(node):
    """Return the newest /diagnostics statuses by name: the node's and one per joint."""
    node.diagnostics.now()
    return {s.name: s for s in node.diag.messages[-1].status}


def test_topics_are_per_joint_and_one_command_carries_both(robot):
    names = set(robot.subs)
    for j in JOINTS:
        assert {f'{j}/setpoint/angle', f'{j}/setpoint/stiffness', f'{j}/setpoint/schedule',
                f'{j}/bundle_1/temperature', f'{j}/bundle_2/temperature'} <= names
    assert 'setpoint/trajectory' in names and 'setpoint/angle' not in names
    robot.subs['elbow/setpoint/angle'].callback(Float64(data=math.radians(3.0)))
    robot.subs['wrist/setpoint/angle'].callback(Float64(data=math.radians(6.0)))
    for k in range(5):
        feed(robot, 100.0 + 0.04 * k)
    assert len(robot.cmd.messages) == 5 and len(robot.state.messages) == 5
    assert robot.cmd.messages[-1].layout.dim[0].label == 'joints:elbow,wrist'
    duties, states = rows(robot)
    assert [s.theta_ref for s in states] == pytest.approx([math.radians(3.0), math.radians(6.0)])
    assert all(max(d.duty_1, d.duty_2) > 0.0 for d in duties)          # both heat
    by_name = statuses(robot)
    assert len(by_name) == 3                                          # the node + one per joint
    assert by_name['/mpc_controller: wrist'].level[0] == OK


def test_stale_temperatures_of_one_joint_zero_only_that_joint(robot):
    for k in range(3):
        feed(robot, 100.0 + 0.04 * k)
    for k in range(3, 25):                     # wrist's temperatures stop (0.9 s > timeout)
        feed(robot, 100.0 + 0.04 * k, temps=('elbow',))
    duties, states = rows(robot)
    assert duties[1] == Duties(0.0, 0.0) and states[1].status_code == 2.0
    assert max(duties[0].duty_1, duties[0].duty_2) > 0.0 and states[0].status_code == 0.0
    by_name = statuses(robot)
    wrist, elbow = by_name['/mpc_controller: wrist'], by_name['/mpc_controller: elbow']
    assert wrist.level[0] == ERROR and 'temperatures missing' in wrist.message
    assert elbow.level[0] == OK
    node = by_name['/mpc_controller']
    assert node.level[0] == ERROR and node.message.startswith('wrist: ')
    for k in range(25, 28):                    # they return: the wrist is controlled again
        feed(robot, 100.0 + 0.04 * k)
    assert rows(robot)[1][1].status_code == 0.0


def test_invalid_sample_of_one_joint_zeroes_only_that_joint(robot):
    for k in range(3):
        feed(robot, 100.0 + 0.04 * k)
    feed(robot, 100.12, theta=(0.0, math.nan))
    duties, states = rows(robot)
    assert duties[1] == Duties(0.0, 0.0) and states[1].status_code == 2.0
    assert states[0].status_code == 0.0 and max(duties[0].duty_1, duties[0].duty_2) > 0.0
    js = JointState(name=['elbow'], position=[0.0], velocity=[0.0])   # the wrist's row missing
    js.header.stamp = to_stamp(100.16)
    robot.joint_sub.callback(js)
    for sub in robot.temp_subs:
        m = Temperature(temperature=30.0)
        m.header.stamp = to_stamp(100.16)
        sub.callback(m)
    duties, states = rows(robot)
    assert duties[1] == Duties(0.0, 0.0) and states[0].status_code == 0.0
    wrist = statuses(robot)['/mpc_controller: wrist']
    assert "without position/velocity of 'wrist'" in wrist.message


def test_a_joint_parameter_reaches_only_that_joint(robot):
    elbow, wrist = (loop.controller for loop in robot.loops)
    before = elbow.values['mpc.weight_du']
    result = robot.set_parameters([Parameter('wrist.mpc.weight_du', value=0.2)])
    assert result[0].successful
    assert wrist.values['mpc.weight_du'] == 0.2 and elbow.values['mpc.weight_du'] == before
    robot.set_parameters([Parameter('mpc.weight_du', value=0.3)])      # shared: every joint
    assert wrist.values['mpc.weight_du'] == 0.3 == elbow.values['mpc.weight_du']
    refused = robot.set_parameters([Parameter('wrist.mpc.N_p', value=5)])
    assert not refused[0].successful and 'read-only' in refused[0].reason
    # the node's own settings are the robot's: no joint has its own (it was taken, never read)
    assert robot.has_parameter('mpc_controller.deadline_fraction')
    assert not robot.has_parameter('wrist.mpc_controller.deadline_fraction')
    with pytest.raises(ParameterNotDeclaredException):
        robot.set_parameters([Parameter('wrist.mpc_controller.deadline_fraction', value=0.5)])


def test_a_trajectory_of_one_joint_leaves_the_other_alone(robot):
    robot.subs['elbow/setpoint/angle'].callback(Float64(data=math.radians(2.0)))
    msg = trajectory(99.0, [math.radians(7.0)] * 200)
    msg.joint_names = ['wrist']
    robot.subs['setpoint/trajectory'].callback(msg)
    for k in range(3):
        feed(robot, 100.0 + 0.04 * k)
    states = rows(robot)[1]
    assert [s.theta_ref for s in states] == pytest.approx([math.radians(2.0), math.radians(7.0)])
    other = trajectory(99.0, [0.1] * 5)
    other.joint_names = ['knee']
    robot.subs['setpoint/trajectory'].callback(other)
    node = statuses(robot)['/mpc_controller']
    assert "do not contain any of ['elbow', 'wrist']" in node.message


def _setpoint(ros, *argv):
    from scp_ros.nodes.setpoint import build_parser, SetpointNode
    node = ros(SetpointNode, {'joints': '[elbow,wrist]'}, build_parser().parse_args(argv))
    return node, {p.topic_name.lstrip('/'): p for p in node.publishers}


def test_setpoint_serves_the_joints_asked_for(ros):
    node, pubs = _setpoint(ros, '--profile', 'composite_sine', '--joints', 'wrist')
    assert 'wrist/setpoint/schedule' in pubs and 'elbow/setpoint/schedule' not in pubs
    traj = Recorded(pubs['setpoint/trajectory'])
    schedule = Recorded(pubs['wrist/setpoint/schedule'])
    node.origin = 0.0
    node._maybe_publish()
    msg = traj.messages[-1]
    assert list(msg.joint_names) == ['wrist'] and len(msg.points[0].positions) == 1
    assert schedule.messages[-1].layout.dim[1].label == 'time_s,temperature_offset_degC'


def test_setpoint_default_is_every_joint_with_its_own_topics(ros):
    node, pubs = _setpoint(ros, '--angle-deg', '4', '--stiffness', '0.4')
    angles = {j: Recorded(pubs[f'{j}/setpoint/angle']) for j in JOINTS}
    node._publish_constant()
    assert all(r.messages[-1].data == pytest.approx(math.radians(4.0)) for r in angles.values())


def test_setpoint_trajectory_has_a_column_per_joint(ros):
    node, pubs = _setpoint(ros, '--profile', 'sine', '--joints', 'elbow,wrist')
    traj = Recorded(pubs['setpoint/trajectory'])
    node.origin = 0.0
    node._maybe_publish()
    point = traj.messages[-1].points[3]
    assert list(traj.messages[-1].joint_names) == list(JOINTS)
    assert point.positions[0] == point.positions[1]                  # the same profile


def test_setpoint_refuses_a_joint_the_params_file_does_not_have(ros):
    from scp_ros.config.spec import ParamError
    with pytest.raises(ParamError, match=r"--joints knee: \['knee'\] not among the joints"):
        _setpoint(ros, '--angle-deg', '4', '--joints', 'knee')


def test_topics_of_a_single_joint_graph_are_todays():
    from scp_ros.nodes.recorder import topics_of
    assert list(topics_of(())) == [
        'joint_states', 'bundle_1/temperature', 'bundle_2/temperature', 'setpoint/angle',
        'setpoint/stiffness', 'setpoint/temperature_offset', 'setpoint/trajectory',
        'setpoint/schedule', 'device/sample', 'pwm_cmd', 'sim/ground_truth', 'controller/state',
        'device/pwm', '/clock', '/diagnostics']


def test_recorder_records_each_joints_topics(ros, tmp_path):
    from rclpy.serialization import serialize_message
    from scp_ros.cli.plot import read_bag
    from scp_ros.nodes.recorder import Recorder
    node = ros(Recorder, {'joints': '[elbow,wrist]', 'recorder.path': str(tmp_path / 'bag')})
    for j in JOINTS:
        assert {f'{j}/bundle_1/temperature', f'{j}/setpoint/schedule'} <= set(node.topics)
    assert 'bundle_1/temperature' not in node.topics
    m = Temperature(temperature=31.5)
    node._on('wrist/bundle_2/temperature', serialize_message(m))
    node.safe_stop()
    topics, values = read_bag(tmp_path / 'bag')
    assert [t.temperature for t in topics['wrist/bundle_2/temperature']] == [31.5]
    assert values['joints'] == list(JOINTS)


def test_no_joint_states_zeroes_every_joint(robot, monkeypatch):
    from scp_ros.nodes import mpc_controller
    for k in range(3):
        feed(robot, 100.0 + 0.04 * k)
    later = robot.last_step_end + 1.0                 # sensor_timeout 0.5 s of silence
    monkeypatch.setattr(mpc_controller.time, 'monotonic', lambda: later)
    robot._check_stale()
    duties, states = rows(robot)
    assert duties == [Duties(0.0, 0.0)] * 2 and [s.status_code for s in states] == [2.0, 2.0]
    by_name = statuses(robot)
    for j in JOINTS:
        status = by_name[f'/mpc_controller: {j}']
        assert status.level[0] == ERROR and 'no joint_states for 0.5 s' in status.message


def test_waiting_for_setpoints_names_the_joints_without_one(ros):
    """With mpc_controller.wait_for_setpoint the node says which joints keep it from ready."""
    from scp_ros.nodes.mpc_controller import MpcController
    node = ros(MpcController, {'joints': '[elbow,wrist]',
                               'mpc_controller.wait_for_setpoint': True})
    node.diag = Recorded(node.pub_diag)
    subs = {s.topic_name.lstrip('/'): s for s in node.subscriptions}
    subs['elbow/setpoint/angle'].callback(Float64(data=0.05))
    status = statuses(node)['/mpc_controller']
    assert status.level[0] == 1 and not node.ready()
    assert status.message == ('waiting for a setpoint of wrist '
                              '(mpc_controller.wait_for_setpoint): not ready'), status.message
    subs['wrist/setpoint/angle'].callback(Float64(data=0.05))
    assert 'waiting for a setpoint' not in statuses(node)['/mpc_controller'].message
