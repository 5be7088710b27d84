"""
The graph's ROS-free pieces.

Setpoint flags -> profiles, and plot's bag reader on a bag written here with rosbags (no node
processes).
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from scp_ros.cli.plot import BagError, runlog_from_bag
from scp_ros.config.schema import defaults
from scp_ros.experiments.metrics import compute_metrics
from scp_ros.layouts import ControllerState, Duties, GroundTruth
from scp_ros.nodes.setpoint import build_parser, profile_from_args
from scp_ros.units import DEG


def _profile(*argv):
    return profile_from_args(build_parser().parse_args(list(argv)))


def test_setpoint_flags_give_the_profiles_of_references():
    assert _profile('--angle-deg', '5', '--stiffness', '0.45') is None       # a constant
    p = _profile('--profile', 'composite_sine')
    assert p.name == 'composite_sine' and p.temperature_offset is not None
    p = _profile(
        '--profile',
        'step',
        '--start-deg',
        '2',
        '--end-deg',
        '8',
        '--at',
        '4',
        '--stiffness',
        '0.4',
    )
    assert p.angle(3.9) == pytest.approx(2 * DEG) and p.angle(4.0) == pytest.approx(8 * DEG)
    assert p.stiffness(0.0) == pytest.approx(0.4)
    p = _profile('--profile', 'multi_step', '--values-deg', '3,6,9', '--period', '10')
    assert p.duration == 30.0 and p.angle(25.0) == pytest.approx(9 * DEG)
    p = _profile(
        '--profile', 'sine', '--offset-deg', '5', '--amplitude-deg', '1', '--frequency', '0.25'
    )
    assert p.angle(1.0) == pytest.approx(6 * DEG)


@pytest.mark.parametrize('bad', ['-1', '0', 'nan', 'abc'])
def test_setpoint_refuses_a_stiffness_that_is_not_positive(bad, capsys):
    with pytest.raises(SystemExit) as refused:
        build_parser().parse_args(['--angle-deg', '5', '--stiffness', bad])
    assert refused.value.code == 2 and 'argument --stiffness' in capsys.readouterr().err


def test_setpoint_flags_refuse_two_kinds_at_once():
    with pytest.raises(SystemExit):
        build_parser().parse_args(['--angle-deg', '5', '--profile', 'angle_steps'])
    with pytest.raises(SystemExit):
        build_parser().parse_args(
            ['--angle-deg', '5', '--stiffness', '0.4', '--temperature-offset', '9']
        )


def _write_bag(path, n, with_state=True, state_row=None):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_JAZZY)
    Arr = ts.types['std_msgs/msg/Float64MultiArray']
    Layout = ts.types['std_msgs/msg/MultiArrayLayout']

    def arr(data):
        return ts.serialize_cdr(
            Arr(layout=Layout(dim=[], data_offset=0), data=np.array(data, float)),
            'std_msgs/msg/Float64MultiArray',
        )
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.set_custom_data('scp_ros.values', json.dumps({'recorder.profile': 'stiffness_hold'}))
        w.set_custom_data('scp_ros.namespace', '/scp')
        topics = ['sim/ground_truth', 'pwm_cmd'] + (['controller/state'] if with_state else [])
        conns = {
            t: w.add_connection(f'/scp/{t}', 'std_msgs/msg/Float64MultiArray', typestore=ts)
            for t in topics
        }
        for k in range(n):
            t = 0.04 * k
            truth = GroundTruth(t=t, theta=0.08, thetadot=0.0, T1=30.0, T2=31.0, stiffness=0.4)
            w.write(conns['sim/ground_truth'], k, arr(truth.to_array()))
            if with_state:
                state = ControllerState(
                    t=t, theta_ref=0.0873, T_sum_target=11.0, stiffness_cmd=0.41, power_1=1.0,
                    power_2=2.0, solve_time=1e-4, status_code=float(k == 3), kappa=2.9,
                    kappa_std=0.1, kappa_excited=1.0, predicting=0.0)
                w.write(conns['controller/state'], k,
                        arr(state.to_array() if state_row is None else state_row(t)))
            w.write(conns['pwm_cmd'], k, arr(Duties(duty_1=0.1, duty_2=0.2).to_array()))


def test_plot_rebuilds_the_run_log_from_a_bag(tmp_path):
    _write_bag(tmp_path / 'bag', 30)
    log = runlog_from_bag(tmp_path / 'bag')
    assert log.t.size == 30 and log.name == 'stiffness_hold'
    np.testing.assert_allclose(log.theta_ref, 0.0873)
    R, V = defaults()['model.R'], defaults()['model.V_supply']
    np.testing.assert_allclose(
        log.duty, [[1.0 * R / V**2, 2.0 * R / V**2]] * 30
    )  # from the powers
    assert log.T_max == defaults()['model.T_max']
    assert log.steady_windows == []       # the 1.2 s run ends before the first window opens
    assert log.fallback_count == 1 and compute_metrics(log)['kappa_final'] == 2.9


def test_plot_leaves_out_a_step_without_a_reference(tmp_path):
    """The stop's zero command (theta_ref nan, a sample of its own) made plot fail on nan."""
    def row(t):
        state = ControllerState(
            t=t, theta_ref=np.nan if t > 1.1 else 0.0873, T_sum_target=11.0, stiffness_cmd=0.41,
            power_1=0.0, power_2=0.0, solve_time=0.0, status_code=2.0 if t > 1.1 else 0.0,
            kappa=2.9, kappa_std=0.1, kappa_excited=1.0, predicting=0.0)
        return state.to_array()
    _write_bag(tmp_path / 'bag', 30, state_row=row)
    log = runlog_from_bag(tmp_path / 'bag')
    assert log.t.size == 28 and np.all(np.isfinite(log.theta_ref))
    assert np.isfinite(compute_metrics(log)['max_abs_error_deg'])


def test_plot_names_a_bag_of_another_layout(tmp_path):
    """A controller/state of the wrong length: the error names the topic and its fields."""
    _write_bag(tmp_path / 'bag', 5, state_row=lambda t: [t, 0.0873, 11.0, 0.41, 1.0, 2.0, 1e-4, 0])
    with pytest.raises(BagError, match=r'controller/state rows have shape \(5, 8\), expected '
                                       r'\(n, 12\): \[t s, theta_ref rad'):
        runlog_from_bag(tmp_path / 'bag')


def test_plot_names_what_a_bag_lacks(tmp_path):
    _write_bag(tmp_path / 'bag', 5, with_state=False)
    with pytest.raises(BagError, match='controller/state'):
        runlog_from_bag(tmp_path / 'bag')
    with pytest.raises(BagError, match='does not exist'):
        runlog_from_bag(tmp_path / 'nothing')
    (tmp_path / 'not_a_bag').mkdir()
    (tmp_path / 'file.yaml').write_text('a: 1\n')
    for path in (tmp_path / 'not_a_bag', tmp_path / 'file.yaml'):
        with pytest.raises(BagError, match='is not a readable bag'):
            runlog_from_bag(path)


def test_first_trajectory_of_a_sim_time_run_has_a_positive_stamp():
    """Both rclpy's Time.from_msg and rclcpp refuse a negative stamp; 0 would mean 'start now'."""
    from types import SimpleNamespace

    from rclpy.time import Time
    from trajectory_msgs.msg import JointTrajectory

    from scp_ros.nodes.messages import schedule_from_message, schedule_message
    from scp_ros.nodes.setpoint import SetpointNode
    for origin, start in ((0.0, -0.04), (0.0, 0.0), (12.5, -0.04)):
        fake = SimpleNamespace(
            origin=origin,
            Ts=0.04,
            params={'setpoint.preview_s': 1.0},
            profile=_profile('--profile', 'composite_sine'),
            kind='temperature_offset',
            served=['scp_joint'],
            msg_traj=JointTrajectory(),
        )
        msg = SetpointNode.trajectory(fake, start)
        ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        assert msg.header.stamp.sec >= 0 and ns > 0, (origin, msg.header.stamp)
        Time.from_msg(msg.header.stamp)
        first = (ns + msg.points[0].time_from_start.nanosec) * 1e-9 - origin
        assert first <= max(start, 0.0) + 0.04 + 1e-9     # it still covers the next sample
        assert msg.points[0].positions[0] == pytest.approx(fake.profile.angle(first))
        # the angle only; the T_s schedule on setpoint/schedule at the same absolute instants,
        # as the same floats the controller gets from the trajectory (lockstep runs repeat)
        assert list(msg.joint_names) == ['scp_joint']
        absolute = [(ns + p.time_from_start.sec * 10**9 + p.time_from_start.nanosec) * 1e-9
                    for p in msg.points]
        schedule = schedule_from_message(schedule_message(SetpointNode.schedule(fake, start)))
        assert schedule.kind == 'temperature_offset' and schedule.times.tolist() == absolute
        np.testing.assert_allclose(
            schedule.values, fake.profile.temperature_offset(np.array(absolute) - origin))


def test_a_trajectory_filled_in_place_is_the_message_built_anew():
    """The setpoint node reuses one JointTrajectory: after any fill, equal to a fresh one."""
    from types import SimpleNamespace

    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import JointTrajectory

    from scp_ros.nodes.setpoint import SetpointNode

    def node(preview_s):
        return SimpleNamespace(origin=3.0, Ts=0.04, params={'setpoint.preview_s': preview_s},
                               profile=_profile('--profile', 'composite_sine'),
                               served=['elbow', 'wrist'], msg_traj=JointTrajectory())
    reused = node(2.0)
    for preview_s, start in ((2.0, 1.0), (0.5, 7.32), (3.0, 12.0), (2.0, 1.0)):
        reused.params['setpoint.preview_s'] = preview_s   # fewer points, then more
        filled = SetpointNode.trajectory(reused, start)
        fresh = SetpointNode.trajectory(node(preview_s), start)
        assert len(fresh.points) == int(np.ceil(preview_s / 0.04)) + 1
        assert filled == fresh, (preview_s, start)
        # what goes on the wire (padding bytes aside, which CDR leaves unset)
        assert deserialize_message(serialize_message(filled), JointTrajectory) == fresh


@pytest.mark.slow
def test_plot_combines_the_two_tde_ablation_bags_as_the_offline_experiment(tmp_path):
    """run_experiment.sh tde_ablation: one Python call writes both figures and one metrics.json."""
    from scp_ros.cli.plot import main
    from scp_ros.experiments.metrics import tde_ablation_metrics
    _write_bag(tmp_path / 'run', 30)
    _write_bag(tmp_path / 'run_without_tde', 30, state_row=lambda t: ControllerState(
        t=t, theta_ref=0.0, T_sum_target=11.0, stiffness_cmd=0.41, power_1=1.0, power_2=2.0,
        solve_time=1e-4, status_code=0.0, kappa=2.9, kappa_std=0.1, kappa_excited=1.0,
        predicting=0.0).to_array())
    out = tmp_path / 'out'
    assert main([str(tmp_path / 'run'), '--without-tde', str(tmp_path / 'run_without_tde'),
                 '--out', str(out), '--name', 'tde_ablation']) == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    a = compute_metrics(runlog_from_bag(tmp_path / 'run'))
    b = compute_metrics(runlog_from_bag(tmp_path / 'run_without_tde'))
    assert metrics == json.loads(json.dumps(tde_ablation_metrics(a, b)))
    # true angle 0.08 rad against references 0.0873 (with) and 0 (without)
    assert metrics['improvement_ratio'] == pytest.approx(0.08 / (0.0873 - 0.08))
    assert sorted(p.name for p in out.iterdir()) == [
        'metrics.json', 'tde_ablation.npz', 'tde_ablation.png', 'tde_ablation_without_tde.npz',
        'tde_ablation_without_tde.png']
