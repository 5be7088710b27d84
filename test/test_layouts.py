"""
The Float64MultiArray layouts (scp_ros.layouts): pinned field by field, as on the wire.

A recorded bag stays readable only while names, order and length stay; a changed layout must
change this file too. The schedule layout of ``setpoint/schedule`` and its rejections.
"""
import math

from hypothesis import given, strategies as st
import numpy as np
import pytest
from scp_ros.config.loader import load_config
from scp_ros.layouts import (ARRAY_LAYOUTS, ControllerState, DeviceSample, Duties, GroundTruth,
                             LayoutError, Schedule)
from scp_ros.sim.rig import SimulatedRig

PINNED = {
    'device/sample': ['t', 'encoder_counts', 'ir_1', 'ir_2'],
    'pwm_cmd': ['duty_1', 'duty_2'],
    'sim/ground_truth': ['t', 'theta', 'thetadot', 'T1', 'T2', 'stiffness'],
    'controller/state': ['t', 'theta_ref', 'T_sum_target', 'stiffness_cmd', 'power_1',
                         'power_2', 'solve_time', 'status_code', 'kappa', 'kappa_std',
                         'kappa_excited', 'predicting'],
}


def test_every_layout_is_pinned_name_by_name():
    assert {layout.TOPIC: list(layout.names()) for layout in ARRAY_LAYOUTS} == PINNED
    for layout in ARRAY_LAYOUTS:
        table = layout.field_table()
        assert [name for name, _, _ in table] == PINNED[layout.TOPIC]
        assert all(meaning for _, _, meaning in table)          # every field explained
    units = {n: u for n, u, _ in GroundTruth.field_table()}
    assert units == {'t': 's', 'theta': 'rad', 'thetadot': 'rad/s', 'T1': 'degC', 'T2': 'degC',
                     'stiffness': 'N m/rad'}


@pytest.mark.parametrize('layout', ARRAY_LAYOUTS)
def test_arrays_round_trip_and_a_wrong_length_names_topic_and_fields(layout):
    data = [0.5 * k - 1.0 for k in range(len(PINNED[layout.TOPIC]))]
    record = layout.from_array(data)
    assert record.to_array() == data
    assert getattr(record, PINNED[layout.TOPIC][-1]) == data[-1]
    with pytest.raises(LayoutError, match=rf'{layout.TOPIC} has {len(data) + 1} values, '
                                          rf'expected {len(data)}: \[{PINNED[layout.TOPIC][0]}'):
        layout.from_array(data + [0.0])
    columns = layout.columns([data, data])
    assert list(columns) == PINNED[layout.TOPIC]
    np.testing.assert_array_equal(columns[PINNED[layout.TOPIC][1]], [data[1], data[1]])
    with pytest.raises(LayoutError, match=layout.TOPIC):
        layout.columns([data[:-1]])


def test_device_pwm_errors_name_device_pwm():
    with pytest.raises(LayoutError, match=r'device/pwm has 3 values, expected 2: \[duty_1'):
        Duties.from_array([0.1, 0.2, 0.3], 'device/pwm')


def test_the_simulated_rig_produces_the_layouts():
    rig = SimulatedRig(load_config())
    frame = DeviceSample.from_array(rig.frame())
    truth = GroundTruth.from_array(rig.ground_truth())
    assert frame.t == truth.t == 0.0
    assert truth.T1 == pytest.approx(rig.plant.temperatures[0])
    assert truth.stiffness == pytest.approx(rig.plant.joint_stiffness())
    assert ControllerState.describe().startswith('[t s, theta_ref rad, T_sum_target degC')


def _schedule(kind='stiffness', n=3):
    return Schedule(kind, 10.0 + 0.04 * np.arange(n), np.full(n, 0.45))


def test_schedule_layout_is_rows_by_time_and_value():
    s = _schedule()
    assert s.dims() == [('samples', 3, 6), ('time_s,stiffness_Nm_per_rad', 2, 2)]
    assert s.to_array() == [10.0, 0.45, 10.04, 0.45, 10.08, 0.45]
    back = Schedule.from_array(s.dims(), s.to_array())
    assert back.kind == 'stiffness'
    np.testing.assert_array_equal(back.times, s.times)
    t = Schedule('temperature_offset', [1.0], [-3.0])
    assert t.dims()[1][0] == 'time_s,temperature_offset_degC'


@given(st.sampled_from(['stiffness', 'temperature_offset']),
       st.lists(st.floats(0.01, 1e3), min_size=1, max_size=50))
def test_schedule_round_trips_through_the_std_msgs_message(kind, steps):
    from scp_ros.nodes.messages import schedule_from_message, schedule_message
    times = 1e4 + np.cumsum(steps)
    s = Schedule(kind, times, np.linspace(0.1, 1.0, len(steps)))
    msg = schedule_message(s)
    assert [d.label for d in msg.layout.dim] == ['samples', s.dims()[1][0]]
    back = schedule_from_message(msg)
    assert back.kind == kind
    assert back.times.tolist() == s.times.tolist() and back.values.tolist() == s.values.tolist()


@pytest.mark.parametrize('dims, data, named', [
    ([('samples', 2, 4)], [0.0, 1.0, 1.0, 1.0], '1 dimensions'),
    ([('rows', 2, 4), ('time_s,stiffness_Nm_per_rad', 2, 2)], [0.0, 1.0, 1.0, 1.0],
     "dimensions 'rows'"),
    ([('samples', 2, 4), ('time_s,stiffness', 2, 2)], [0.0, 1.0, 1.0, 1.0],
     "'time_s,stiffness'"),
    ([('samples', 2, 4), ('time_s,stiffness_Nm_per_rad', 3, 3)], [0.0] * 6, r'\(size 3\)'),
    ([('samples', 2, 2), ('time_s,stiffness_Nm_per_rad', 2, 2)], [0.0, 1.0, 1.0, 1.0],
     'strides'),
    ([('samples', 2, 4), ('time_s,stiffness_Nm_per_rad', 2, 2)], [0.0, 1.0, 1.0],
     '3 values for 2 rows'),
    ([('samples', 2, 4), ('time_s,stiffness_Nm_per_rad', 2, 2)], [0.0, 1.0, math.nan, 1.0],
     'non-finite times'),
    ([('samples', 2, 4), ('time_s,stiffness_Nm_per_rad', 2, 2)], [1.0, 1.0, 1.0, 1.0],
     'strictly increasing'),
    ([('samples', 2, 4), ('time_s,temperature_offset_degC', 2, 2)], [0.0, 1.0, 1.0, math.inf],
     'non-finite values'),
    ([('samples', 2, 4), ('time_s,stiffness_Nm_per_rad', 2, 2)], [0.0, 0.4, 1.0, 0.0],
     'stiffness must be positive'),
    ([('samples', 0, 0), ('time_s,stiffness_Nm_per_rad', 2, 2)], [], 'at least one'),
])
def test_bad_schedules_are_rejected_by_name(dims, data, named):
    with pytest.raises(LayoutError, match=named) as info:
        Schedule.from_array(dims, data)
    assert str(info.value).startswith('setpoint/schedule')


def test_a_schedule_with_a_data_offset_is_rejected():
    s = _schedule()
    with pytest.raises(LayoutError, match='data_offset 1'):
        Schedule.from_array(s.dims(), [0.0] + s.to_array(), data_offset=1)


def test_the_graph_docs_list_the_layouts_of_the_code():
    """docs/graph.md's layout tables are the code's field_table(), field by field."""
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / 'docs' / 'graph.md').read_text()
    documented = text.split('<!-- layouts:begin -->\n')[1].split('<!-- layouts:end -->')[0]
    topics = {Duties: '`pwm_cmd`, `device/pwm`'}
    blocks = []
    for layout in ARRAY_LAYOUTS:
        rows = [f'| {i} | `{name}` | {unit} | {meaning} |'
                for i, (name, unit, meaning) in enumerate(layout.field_table())]
        blocks.append('\n'.join([
            f"{topics.get(layout, f'`{layout.TOPIC}`')} (`{layout.__name__}`)", '',
            '| # | field | unit | meaning |', '|---|---|---|---|', *rows]) + '\n')
    assert documented == '\n'.join(blocks)


def test_rows_of_several_joints_round_trip_and_a_single_joint_is_todays_message():
    from scp_ros.layouts import pack_rows, unpack_rows
    a, b = Duties(0.1, 0.2), Duties(0.3, 0.4)
    dims, data = pack_rows([a, b], ('elbow', 'wrist'))
    assert dims == [('joints:elbow,wrist', 2, 4), ('fields', 2, 2)]
    assert data == [0.1, 0.2, 0.3, 0.4]
    assert unpack_rows(Duties, dims, data, ('elbow', 'wrist')) == [a, b]
    assert pack_rows([a], ()) == ([], [0.1, 0.2])
    assert unpack_rows(Duties, [], [0.1, 0.2], ()) == [a]


def test_rows_of_field_values_are_the_same_messages_without_the_objects():
    from array import array

    from scp_ros.layouts import pack_rows, pack_values, unpack_rows, unpack_values
    rows = [ControllerState(*[k + 0.5 * i for i in range(12)]) for k in range(3)]
    joints = ('a', 'b', 'c')
    dims, data = pack_rows(rows, joints)
    assert pack_values([r.to_array() for r in rows], joints) == (dims, data)
    assert pack_values([rows[0].to_array()], ()) == pack_rows(rows[:1], ())
    wire = array('d', data)   # what a received message's data is
    values = unpack_values(ControllerState, dims, wire, joints)
    assert values == [r.to_array() for r in rows]
    assert all(type(x) is float for row in values for x in row)
    assert [ControllerState(*v) for v in values] == unpack_rows(ControllerState, dims, wire,
                                                                joints)
    assert unpack_values(Duties, [], array('d', [0.1, 0.2]), ()) == [[0.1, 0.2]]
    with pytest.raises(LayoutError, match='one layout per message'):
        pack_values([[0.1, 0.2], [0.1, 0.2, 0.3]], ('a', 'b'))
    with pytest.raises(LayoutError, match='device/sample has 3 values, expected 4'):
        DeviceSample.values_of([0.0, 1.0, 2.0])
    # the simulated robot shifts a row's time as its first field
    assert DeviceSample.names()[0] == GroundTruth.names()[0] == 't'


@pytest.mark.parametrize('dims, data, joints, named', [
    ([('joints:elbow,wrist', 2, 4), ('fields', 2, 2)], [0.0] * 4, ('elbow', 'thumb'),
     r"dimensions \['joints:elbow,wrist', 'fields'\], expected \['joints:elbow,thumb'"),
    ([], [0.0, 0.0], ('elbow', 'wrist'), 'a single-joint message on a graph of the joints'),
    ([('joints:elbow', 1, 2), ('fields', 2, 2)], [0.0, 0.0], (), 'multi-joint message'),
    ([('joints:elbow,wrist', 2, 4), ('fields', 2, 2)], [0.0] * 3, ('elbow', 'wrist'),
     'with 3 values, expected 2 joints x 2 fields'),
    ([('joints:elbow,wrist', 2, 6), ('fields', 3, 3)], [0.0] * 6, ('elbow', 'wrist'),
     'expected 2 joints x 2 fields'),
])
def test_rows_with_another_layout_or_other_joints_are_refused_by_name(dims, data, joints, named):
    from scp_ros.layouts import unpack_rows
    with pytest.raises(LayoutError, match=named) as info:
        unpack_rows(Duties, dims, data, joints)
    assert str(info.value).startswith('pwm_cmd')
