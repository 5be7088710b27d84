"""
Bounded estimators, honest sample clocks and the simulated device's watchdog (issue 11).

Items 6 and 7 of the issue, tested without a ROS graph.
"""
import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.control.controller import JointController
from scp_ros.control.estimator_bounds import observer_bound, tde_bounds, thermal_step_bound
from scp_ros.control.joint_sample import JointSample
from scp_ros.control.model import DiscreteModel
from scp_ros.control.sample_clock import SampleClock
from scp_ros.control.tde import TimeDelayEstimator
from scp_ros.control.temperature_observer import TemperatureObserver
from scp_ros.sim.device_watchdog import DeviceWatchdog

TS = 0.04


@pytest.fixture(scope='module')
def config():
    return load_config()


@pytest.fixture(scope='module')
def dm(config):
    return DiscreteModel.from_params(config.model, TS)


# -- bounds -------------------------------------------------------------------------------------

def test_bounds_follow_the_model_and_leave_healthy_runs_far_inside(dm):
    m = dm.params
    tol = 0.5
    a, b = dm.A[2, 2], dm.B[2, 0]
    expected_thermal = (
        2.0 * (b * min(m.P_max, m.V_supply**2 / m.R) + (1 - a) * 2 * (m.T_max - m.T_amb)) + 4 * tol
    )
    bounds = tde_bounds(dm, tol)
    assert bounds[2] == bounds[3] == pytest.approx(expected_thermal)
    assert thermal_step_bound(dm, tol) == pytest.approx(expected_thermal)
    # the paper's rig: about 3.5 degC per sample; a bundle cannot do more than ~0.4 at full power
    assert 2.0 < bounds[2] < 5.0
    # a healthy run (the four paper experiments offline, measured) peaks at
    # [0.0095 rad, 0.18 rad/s, 0.07, 0.14 degC] per sample: about ten times inside or more
    healthy = np.array([0.0095, 0.184, 0.0696, 0.144])
    assert np.all(bounds >= 9.0 * healthy)
    # ... and the runaway (3.7e128) is far outside
    assert np.all(bounds < 1e3)
    assert observer_bound(dm, 1.0, tol) == pytest.approx(tol)
    assert observer_bound(dm, 0.1, tol) == pytest.approx(9.0 * expected_thermal + tol)
    assert (
        observer_bound(dm, 0.1, tol) > 10.0 * 0.83
    )  # healthy: estimate within 0.83 of its reading


def test_tde_resets_on_an_impossible_estimate_and_counts_it(dm):
    bound = tde_bounds(dm, 0.5)
    tde = TimeDelayEstimator(dm.A, dm.B, alpha=0.5, bound=bound)
    x = np.array([0.05, 0.0, 10.0, 20.0])
    for _ in range(5):
        tde.update(x)
        tde.applied(np.array([5.0, 5.0]))
        x = dm.A @ x + dm.B @ np.array([5.0, 5.0]) + np.array([0.0, 0.0, 0.01, 0.01])
    assert tde.resets == 0 and tde.estimate[2] > 0.0
    tde.update(x + np.array([0.0, 0.0, 40.0, 0.0]))      # a bundle 'warming' 40 degC in 40 ms
    assert tde.resets == 1 and 'beyond what the physics allows' in tde.reset_reason
    np.testing.assert_array_equal(tde.estimate, np.zeros(4))
    tde.applied(np.zeros(2))
    tde.update(x + np.array([0.0, 0.0, 40.0, 0.0]))       # the new level is the base from here on
    assert tde.resets == 1
    tde.applied(np.zeros(2))
    tde.update(np.array([0.0, 0.0, math.nan, 0.0]))
    assert tde.resets == 2 and np.all(np.isfinite(tde.estimate))


def test_observer_restarts_from_the_readings_when_it_diverges(dm):
    a, b = np.diag(dm.A)[2:], np.diag(dm.B[2:])
    obs = TemperatureObserver(a, b, gain=0.1, bound=observer_bound(dm, 0.1, 0.5))
    obs.update([10.0, 10.0], None)
    obs.update([10.0, 10.0], [0.0, 0.0], [0.0, 0.0])
    assert obs.resets == 0
    est = obs.update([10.0, 10.0], [0.0, 0.0], [1e6, 0.0])  # a runaway disturbance fed in
    assert obs.resets == 1 and 'restarted from the readings' in obs.reset_reason
    np.testing.assert_allclose(est, [10.0, 10.0])


def _alternating_graphs(controller, n=200):
    """
    Reproduce the issue: two graphs on one namespace.

    The controller sees the samples of two rigs in turn (one cold and still, one hot and moving),
    each with its own clock.
    """
    for k in range(n):
        if k % 2 == 0:
            s = JointSample(k * TS, 0.0, 0.0, 26.0, 26.0)
        else:
            s = JointSample(k * TS + 7.3, 0.15, 0.4, 74.0, 40.0)
        yield controller.step(s)


def test_two_rigs_on_one_controller_keep_every_estimate_within_the_physics(config):
    c = JointController(config.values)
    c.set_temperature_offset(10.0)
    bounds = tde_bounds(c.dm, config.values['mpc.observer_reading_tolerance'])
    warned = []
    for res in _alternating_graphs(c):
        assert np.all(np.abs(c.tde.estimate) <= bounds)
        assert np.all(np.isfinite(res.duty)) and np.all((0.0 <= res.duty) & (res.duty <= 1.0))
        warned += [w for w in res.warnings if 'physics allows' in w or 'restarted' in w]
    assert c.tde_resets > 10
    assert warned


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-50, 50), st.floats(-100, 200),
                          st.floats(-100, 200)), min_size=2, max_size=40))
@pytest.mark.slow
def test_any_sample_stream_keeps_the_estimates_bounded(samples):
    config = load_config()
    c = JointController(config.values)
    c.set_temperature_offset(10.0)
    bounds = tde_bounds(c.dm, config.values['mpc.observer_reading_tolerance'])
    for k, (theta, thetadot, T1, T2) in enumerate(samples):
        res = c.step(JointSample(k * TS, theta, thetadot, T1, T2))
        assert np.all(np.abs(c.tde.estimate) <= bounds + 1e-12)
        assert np.all(np.isfinite(res.duty))
        off = np.abs(c.observer.estimate - (np.array([T1, T2]) - config.model.T_amb))
        assert np.all(off <= c.observer.bound + 1e-9)


# -- sample clock -------------------------------------------------------------------------------

def test_sample_clock_flags_backwards_repeated_and_jumping_times():
    clock = SampleClock(TS, 5.0)
    assert clock.check(100.0) is None
    assert clock.check(100.04) is None
    assert clock.check(100.2) is None                   # 4 periods: lost samples, still fine
    assert 'went back' in clock.check(3.0)              # a device reboot without re-sync
    assert clock.check(3.04) is None                    # the new clock is the base from here on
    assert 'repeated' in clock.check(3.04)
    assert 'jumped ahead' in clock.check(3.5)           # 11.5 periods
    clock.reset()
    assert clock.check(0.0) is None
    with pytest.raises(ValueError):
        SampleClock(TS, 1.0)


# -- device watchdog ----------------------------------------------------------------------------

def test_device_watchdog_zeroes_stale_duties_and_counts_each_expiry():
    w = DeviceWatchdog(0.25)
    np.testing.assert_array_equal(w.duty(0.0), [0.0, 0.0])
    assert w.trips == 0                                 # nothing commanded yet: no trip
    w.command([0.6, 0.1], 1.0)
    np.testing.assert_array_equal(w.duty(1.2), [0.6, 0.1])
    np.testing.assert_array_equal(w.duty(1.3), [0.0, 0.0])
    np.testing.assert_array_equal(w.duty(5.0), [0.0, 0.0])
    assert w.trips == 1 and w.expired
    w.command([0.3, 0.3], 5.0)
    assert not w.expired
    np.testing.assert_array_equal(w.duty(5.1), [0.3, 0.3])
    w.duty(6.0)
    assert w.trips == 2
