"""The per-joint bookkeeping of mpc_controller, without ROS: JointLoop and trajectory columns."""
import math

import numpy as np
import pytest
from scp_ros.control.joint_loop import ERROR, JointLoop, OK, WARN
from scp_ros.control.trajectory_columns import joint_columns
from scp_ros.layouts import Duties

NS = 1_000_000_000


class Log:
    """Stands in for an rclpy logger: keeps (level, text)."""

    def __init__(self):
        self.lines = []

    def __getattr__(self, level):
        return lambda text, throttle_duration_sec=0.0: self.lines.append((level, text))


@pytest.fixture
def loop():
    errors = []
    lp = JointLoop('wrist', 'wrist/', Log(), errors.append)
    lp.configure({})
    lp.errors = errors
    lp.set_scalar('temperature_offset', 10.0)
    lp.set_angle(math.radians(5.0), 0.0)
    return lp


def sample(lp, k, theta=0.0, temps=True, T=30.0):
    """Hold sample ``k`` (period 40 ms) and, with ``temps``, both its temperatures."""
    ns = 100 * NS + k * 40_000_000
    lp.hold(ns, theta, 0.0)
    if temps:
        lp.pairing.add(0, ns, T)
        lp.pairing.add(1, ns, T)
    return ns


def test_a_paired_sample_steps_and_heats(loop):
    sample(loop, 0)
    assert loop.ready()
    duty, state, solve = loop.step(0.5)
    assert max(duty.duty_1, duty.duty_2) > 0.0 and state.status_code == 0.0
    assert state.theta_ref == pytest.approx(math.radians(5.0)) and solve > 0.0
    assert loop.status == 'ok' and not loop.stale and loop.counters['unpaired_samples'] == 0


def test_stale_temperatures_give_zero_heating_until_fresh_ones(loop):
    sample(loop, 0)
    loop.step(0.5)
    sample(loop, 20, temps=False)             # 0.8 s after the newest temperatures
    assert not loop.ready()                   # it waits for them (the node's timer ends that)
    duty, state, _ = loop.step(0.5)
    assert duty == Duties(0.0, 0.0) and state.status_code == 2.0 and loop.stale
    assert loop.counters == {**loop.counters, 'stale_zero_commands': 1, 'unpaired_samples': 1}
    assert loop.errors[-1].startswith('wrist: temperatures missing or older than 0.5 s')
    sample(loop, 21)
    duty, state, _ = loop.step(0.5)
    assert state.status_code == 0.0 and not loop.stale
    assert ('info', 'wrist/fresh sensor data again: control resumed') in loop.log.lines


def test_an_invalid_sample_is_zero_heating_named(loop):
    loop.hold(100 * NS, None, None, "joint_states without position/velocity of 'wrist'")
    assert loop.ready()                       # nothing to wait for
    duty, state, _ = loop.step(0.5)
    assert duty == Duties(0.0, 0.0) and state.status_code == 2.0
    assert loop.counters['invalid_samples'] == 1 and 'without position' in loop.error
    sample(loop, 1, theta=math.nan)           # a NaN angle: the controller refuses it
    duty, _, _ = loop.step(0.5)
    assert duty == Duties(0.0, 0.0) and loop.status == 'invalid_input'
    assert loop.counters['invalid_samples'] == 2 and 'non-finite values' in loop.error


def test_bad_setpoints_are_refused_by_topic_and_the_old_ones_kept(loop):
    loop.set_angle(math.radians(400.0), 1.0)
    loop.set_scalar('stiffness', -1.0)
    assert loop.counters['rejected_setpoints'] == 2
    assert loop.errors[0].startswith('wrist: wrist/setpoint/angle rejected')
    assert 'wrist/setpoint/stiffness -1.0 rejected' in loop.errors[1]
    sample(loop, 0)
    _, state, _ = loop.step(0.5)
    assert state.theta_ref == pytest.approx(math.radians(5.0))


def test_a_trajectory_is_checked_before_it_is_taken(loop):
    times = 100.0 + 0.04 * np.arange(50)
    with pytest.raises(ValueError, match="non-finite positions in column 'wrist'"):
        loop.check_trajectory(times, np.full(50, math.nan))
    with pytest.raises(ValueError, match='increasing'):
        loop.check_trajectory(times[::-1], np.zeros(50))
    loop.set_trajectory(times, np.full(50, math.radians(8.0)))
    sample(loop, 0)
    assert loop.step(0.5)[1].theta_ref == pytest.approx(math.radians(8.0))


def test_joint_columns_take_any_subset_of_the_joints():
    cols = joint_columns(['knee', 'wrist'], [1.0, 2.0], [[0.1, 0.2], [0.3, 0.4]],
                         ['elbow', 'wrist'])
    assert list(cols) == ['wrist'] and list(cols['wrist']) == [0.2, 0.4]
    with pytest.raises(ValueError, match=r"do not contain any of \['elbow', 'wrist'\]"):
        joint_columns(['knee'], [1.0], [[0.1]], ['elbow', 'wrist'])
    with pytest.raises(ValueError, match="do not contain 'elbow'"):
        joint_columns(['knee'], [1.0], [[0.1]], ['elbow'])
    with pytest.raises(ValueError, match='no points'):
        joint_columns(['elbow'], [], [], ['elbow'])
    with pytest.raises(ValueError, match='every point needs 2 positions'):
        joint_columns(['elbow', 'wrist'], [1.0], [[0.1]], ['elbow'])
    with pytest.raises(ValueError, match='non-finite times'):
        joint_columns(['elbow'], [math.inf], [[0.1]], ['elbow'])
    with pytest.raises(ValueError, match="column 'wrist/stiffness'"):
        joint_columns(['elbow', 'wrist/stiffness'], [1.0], [[0.1, 0.4]], ['elbow', 'wrist'])


def test_health_says_what_the_joint_needs():
    lp = JointLoop('elbow', '', Log())
    assert lp.health() == (WARN, 'not configured')
    lp.configure({})
    assert lp.health() == (WARN, 'waiting for joint_states')
    sample(lp, 0)
    lp.step(0.5)
    assert lp.health() == (OK, 'last step: ok')
    lp.set_scalar('stiffness', math.nan)
    level, message = lp.health()
    assert level == WARN and message.startswith('setpoint/stiffness nan rejected')
    lp.mark_stale('no joint_states for 0.5 s: zero heating', again=False)
    lp.mark_stale('another reason', again=False)          # already stale: counted, not re-said
    assert lp.health() == (ERROR, 'no joint_states for 0.5 s: zero heating')
    assert lp.counters['stale_zero_commands'] == 2


def test_a_joint_says_when_daqp_is_not_called_through_its_c_functions(monkeypatch):
    """The Python route works, costs a few us per step more, and the log says why it is used."""
    from scp_ros.control import daqp_direct
    quiet = JointLoop('wrist', '', Log())
    quiet.configure({})
    assert not [line for line in quiet.log.lines if line[0] == 'warning']
    monkeypatch.setattr(daqp_direct, 'unavailable', lambda: 'daqp 9.9.9 is not a known release')
    lp = JointLoop('wrist', '', Log())
    lp.configure({})
    assert ('warning', 'wrist: DAQP is called through its Python API: daqp 9.9.9 is not a '
                       'known release') in lp.log.lines
