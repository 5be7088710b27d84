"""
The reference one step sees: setpoint checks, the horizon window, the schedule, sample pairing.

The node and the offline runner hand their setpoints to the same controller API; these tests
hold what that API does with them.
"""
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.control.controller import JointController
from scp_ros.control.joint_sample import JointSample
from scp_ros.control.reference import Reference
from scp_ros.control.reference_predictor import ReferencePredictor
from scp_ros.control.sample_pairing import SamplePairing
from scp_ros.control.setpoints import Trajectory
from scp_ros.experiments.profiles import named_profile
from scp_ros.experiments.runner import ProfileSetpoints
from scp_ros.layouts import Schedule
from scp_ros.units import DEG

TS = 0.04
OFFSETS = TS * np.arange(21)


def _reference():
    return Reference(OFFSETS, ReferencePredictor(0.5, 0.05, 5e-4, 0.2))


def _controller(**changes):
    v = load_config().values
    v.update(changes)
    return JointController(v)


def _sample(c, t, theta=0.0):
    T = c.model.T_amb + 10.0
    return JointSample(t, theta, 0.0, T, T)


@settings(max_examples=40, deadline=None)
@given(t=st.floats(-1.0, 6.0))
def test_window_is_the_trajectory_over_the_horizon_held_at_the_ends(t):
    r = _reference()
    times, angles = np.array([0.0, 2.0, 5.0]), np.array([0.0, 0.1, -0.05])
    r.set_trajectory(Trajectory(times, angles))
    np.testing.assert_array_equal(r.sample(t)[0], np.interp(t + OFFSETS, times, angles))
    assert r.largest_angle == pytest.approx(np.max(np.abs(np.interp(t + OFFSETS, times, angles))))
    assert r.setpoint_at(t) == pytest.approx(float(np.interp(t, times, angles)))


def test_scalar_replaces_a_trajectory_and_a_trajectory_stops_prediction():
    r = _reference()
    r.set_trajectory(Trajectory([0.0, 1.0], [0.0, 0.1]))
    r.sample(0.5)
    r.set_angle(0.02)
    np.testing.assert_array_equal(r.sample(0.5)[0], np.full(OFFSETS.shape, 0.02))
    assert r.largest_angle == 0.02 and not r.predicting
    for k in range(10):
        r.set_angle(0.001 * k, k * TS)
    assert r.predicting
    r.set_trajectory(Trajectory([0.0, 1.0], [0.05, 0.05]))
    assert not r.predicting and len(r.predictor.values) == 0
    np.testing.assert_array_equal(r.sample(0.4)[0], np.full(OFFSETS.shape, 0.05))


@pytest.mark.parametrize('make, named', [
    (lambda: Trajectory([0.0, 0.0], [0.1, 0.1]), 'strictly increasing'),
    (lambda: Trajectory([0.0, 1.0], [0.1]), 'equal length'),
    (lambda: Trajectory([], []), 'non-empty'),
    (lambda: Trajectory([0.0, math.nan], [0.1, 0.1]), 'times must be finite'),
    (lambda: Trajectory([0.0, 1.0], [0.1, math.inf]), 'non-finite values'),
    (lambda: Trajectory([0.0, 1.0], [0.1, 4.0]), 'beyond +-pi'),
    (lambda: Schedule('stiffness', [0.0, 1.0], [0.4, 0.0]), 'must be positive'),
    (lambda: Schedule('temperature_offset', [0.0, 1.0], [5.0, math.nan]), 'non-finite values'),
    (lambda: Schedule('damping', [0.0], [1.0]), "'damping'"),
])
def test_bad_trajectories_and_schedules_are_refused_by_name(make, named):
    with pytest.raises(ValueError, match=named.replace('+', r'\+')):
        make()


def test_a_refused_trajectory_or_schedule_changes_nothing():
    c = _controller(**{'model.kappa': 0.0})
    c.set_temperature_offset(10.0)
    c.set_trajectory([0.0, 10.0], [0.05, 0.05])
    with pytest.raises(ValueError, match='model.kappa is 0'):
        c.set_trajectory([0.0, 10.0], [0.1, 0.1], Schedule('stiffness', [0.0], [0.45]))
    with pytest.raises(ValueError, match='beyond'):
        c.set_angle(4.0)
    assert c.reference.schedule is None
    res = c.step(_sample(c, 1.0, 0.05))
    assert res.theta_reference == pytest.approx(0.05)


def test_schedule_is_taken_at_each_sample_time_until_a_scalar_replaces_it():
    c = _controller(**{'mpc.load_aware_sum': False, 'mpc.kappa_estimation': False})
    c.set_trajectory([0.0, 10.0], [5 * DEG, 5 * DEG],
                     Schedule('temperature_offset', [0.0, 1.0, 2.0], [4.0, 8.0, 12.0]))
    for t, T_s in ((0.0, 4.0), (0.5, 6.0), (1.5, 10.0), (3.0, 12.0)):
        res = c.step(_sample(c, t, 5 * DEG))
        assert res.temperature_sum_target == pytest.approx(c.K * 5 * DEG + T_s, rel=1e-9), t
    assert c.set_temperature_offset(7.0) is None
    assert c.reference.schedule is None
    res = c.step(_sample(c, 0.5, 5 * DEG))
    assert res.temperature_sum_target == pytest.approx(c.K * 5 * DEG + 7.0, rel=1e-9)


def test_a_scheduled_value_beyond_reach_is_clamped_with_a_warning_once():
    c = _controller(**{'mpc.kappa_estimation': False})
    c.set_trajectory([0.0, 10.0], [5 * DEG, 5 * DEG], Schedule('stiffness', [0.0], [10.0]))
    first = c.step(_sample(c, 0.0, 5 * DEG))
    assert any('outside the reachable range' in w for w in first.warnings)
    again = c.step(_sample(c, TS, 5 * DEG))
    assert not any('reachable range' in w for w in again.warnings)
    assert first.stiffness_command == again.stiffness_command < 10.0


def test_runner_hands_the_profile_over_as_the_setpoint_node_publishes_it():
    profile = named_profile('stiffness_hold')
    c = _controller()
    ProfileSetpoints(profile, c, TS, 30.0)
    times = 12.0 + OFFSETS
    np.testing.assert_allclose(c.reference.sample(12.0)[0], profile.angle(times), atol=1e-12)
    assert c.reference.schedule.kind == 'stiffness'
    assert c.reference.schedule.at(12.0) == pytest.approx(float(profile.stiffness(12.0)))
    s = _controller()
    scalars = ProfileSetpoints(profile, s, TS, 30.0, scalars=True)
    scalars.apply(12.0)
    assert s.reference.setpoint_at(12.0) == pytest.approx(float(profile.angle(12.0)))
    assert s.reference.schedule is not None


def test_pairing_matches_stamps_in_any_order_and_restarts_a_stream_that_goes_back():
    p = SamplePairing(keep=3)
    p.add(1, 200, 31.0)
    assert not p.complete(200)
    p.add(0, 200, 30.0)
    assert p.complete(200) and p.paired(200) == (30.0, 31.0)
    for ns in (300, 400, 500):
        p.add(0, ns, 30.5)
    assert 200 not in p.buffers[0] and len(p.buffers[0]) == 3
    p.add(0, 100, 29.0)                        # bundle 1's clock went back: another clock
    assert p.buffers[0] == {100: 29.0}
    assert p.newest_pair(int(0.5e9), 1.0) == (29.0, 31.0, False)
    assert p.newest_pair(int(2e9), 1.0)[2]      # older than the timeout: stale
    p.drop_after(150)
    assert p.buffers[1] == {} and p.newest[1] is None
    T1, T2, stale = p.newest_pair(300, 1.0)
    assert math.isnan(T2) and stale


def test_held_sample_is_released_paired_or_with_the_newest_readings():
    p = SamplePairing()
    p.hold(1_000, 'first')
    assert not p.ready()
    p.add(0, 1_000, 30.0)
    p.add(1, 1_000, 31.0)
    assert p.ready()
    assert p.take(1.0) == (1_000, 'first', 30.0, 31.0, True, False)
    assert p.pending is None
    p.hold(2_000, 'second')                  # its temperatures never come
    assert p.take(1.0) == (2_000, 'second', 30.0, 31.0, False, False)
    p.hold(int(5e9), 'late')
    assert p.take(1.0)[4:] == (False, True)  # the newest readings are 5 s old: stale
