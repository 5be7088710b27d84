"""``plot BAG`` of a two-joint bag: one log, metrics.json and figure per joint (no ROS)."""
import json

import numpy as np
import pytest
from scp_ros.cli.plot import BagError, main, runlog_from_bag, runlogs_from_bag
from scp_ros.layouts import ControllerState, GroundTruth, pack_rows

JOINTS = ('elbow', 'wrist')


def _write_bag(path, n, joints=JOINTS, label=None):
    """
    Write a bag of ``n`` samples: joint i holds 0.05 (i + 1) rad with kappa 3 + i.

    ``label`` replaces the joints label of every message (a bag of another graph).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_typestore, Stores
    ts = get_typestore(Stores.ROS2_JAZZY)
    Arr = ts.types['std_msgs/msg/Float64MultiArray']
    Layout = ts.types['std_msgs/msg/MultiArrayLayout']
    Dim = ts.types['std_msgs/msg/MultiArrayDimension']

    def arr(rows):
        dims, data = pack_rows(rows, joints)
        if label is not None:
            dims[0] = (label, *dims[0][1:])
        msg = Arr(layout=Layout(dim=[Dim(label=lb, size=s, stride=st) for lb, s, st in dims],
                                data_offset=0), data=np.array(data, float))
        return ts.serialize_cdr(msg, 'std_msgs/msg/Float64MultiArray')
    values = {'joints': list(joints), 'recorder.profile': 'stiffness_hold',
              'wrist.model.T_max': 70.0}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        w.set_custom_data('scp_ros.values', json.dumps(values))
        w.set_custom_data('scp_ros.namespace', '/robot')
        conns = {t: w.add_connection(f'/robot/{t}', 'std_msgs/msg/Float64MultiArray',
                                     typestore=ts)
                 for t in (GroundTruth.TOPIC, ControllerState.TOPIC)}
        for k in range(n):
            t = 0.04 * k
            w.write(conns[GroundTruth.TOPIC], k, arr([
                GroundTruth(t=t, theta=0.05 * (i + 1), thetadot=0.0, T1=30.0, T2=31.0,
                            stiffness=0.4) for i in range(len(joints))]))
            w.write(conns[ControllerState.TOPIC], k, arr([
                ControllerState(t=t, theta_ref=0.05 * (i + 1), T_sum_target=11.0,
                                stiffness_cmd=0.41, power_1=1.0, power_2=2.0, solve_time=1e-4,
                                status_code=0.0, kappa=3.0 + i, kappa_std=0.1,
                                kappa_excited=1.0, predicting=0.0)
                for i in range(len(joints))]))


def test_a_two_joint_bag_gives_a_log_per_joint_with_its_own_values(tmp_path):
    _write_bag(tmp_path / 'bag', 20)
    logs = runlogs_from_bag(tmp_path / 'bag')
    assert list(logs) == list(JOINTS)
    elbow, wrist = logs['elbow'], logs['wrist']
    assert elbow.name == 'stiffness_hold_elbow' and wrist.t.size == 20
    np.testing.assert_allclose(elbow.theta, 0.05)
    np.testing.assert_allclose(wrist.theta_ref, 0.10)
    assert wrist.T_max == 70.0 != elbow.T_max                      # the joint's own value
    with pytest.raises(BagError, match=r"a run of the joints \['elbow', 'wrist'\]"):
        runlog_from_bag(tmp_path / 'bag')


def test_plot_writes_metrics_and_a_figure_per_joint(tmp_path):
    _write_bag(tmp_path / 'bag', 20)
    assert main([str(tmp_path / 'bag'), '--out', str(tmp_path / 'out')]) == 0
    for i, j in enumerate(JOINTS):
        metrics = json.loads((tmp_path / 'out' / j / 'metrics.json').read_text())
        assert metrics['kappa_final'] == 3.0 + i
        assert (tmp_path / 'out' / j / f'stiffness_hold_{j}.png').stat().st_size > 0
    assert not (tmp_path / 'out' / 'metrics.json').exists()


def test_a_bag_of_other_joints_is_named(tmp_path):
    _write_bag(tmp_path / 'bag', 3, label='joints:elbow,knee')
    with pytest.raises(BagError, match="'joints:elbow,wrist'"):
        runlogs_from_bag(tmp_path / 'bag')
