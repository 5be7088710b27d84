"""Online kappa estimate: frozen without excitation, bounded to the physical range, converges on
data from the torque balance, and drives the stiffness -> sum map of the controller."""
import math

import numpy as np
import pytest

from scp_ros.controller import JointController
from scp_ros.kappa_estimator import KappaEstimator, KappaSettings
from scp_ros.params import ModelParams, defaults

TS = 0.04


def _settings(**kw):
    v = defaults(['mpc'])
    for k, x in kw.items():
        assert f'mpc.{k}' in v, k
        v[f'mpc.{k}'] = x
    return KappaSettings.from_values(v)


def _model():
    return ModelParams.from_values(defaults(['', 'model']))


def _steady_D(m, kappa, theta, S, tau0=0.0):
    """dT2 - dT1 that holds theta with stiffening kappa and load torque tau0 (truth balance)."""
    return (m.r**2 * (2 * m.k + kappa * S) * theta - tau0) / (m.c * m.r)


def _feed(est, m, kappa, schedule, tau0=0.0, noise=0.0, seed=0):
    """Quasi-steady samples: (seconds, theta, S) segments."""
    rng = np.random.default_rng(seed)
    for seconds, theta, S in schedule:
        D = _steady_D(m, kappa, theta, S, tau0)
        for _ in range(int(seconds / TS)):
            n1, n2 = noise * rng.standard_normal(2)
            est.update(theta, 0.5 * (S - D) + n1, 0.5 * (S + D) + n2)


def test_converges_to_true_kappa_with_a_constant_load():
    m = _model()
    est = KappaEstimator(m, TS, _settings())
    sched = [(30, 0.09, 20.0), (30, 0.09, 30.0), (30, 0.17, 40.0), (30, 0.09, 25.0)] * 2
    _feed(est, m, 5.0, sched, tau0=2e-3, noise=0.1)
    assert est.excited
    assert est.value == pytest.approx(5.0, abs=0.15)
    assert est.std < 0.3


def test_frozen_when_not_excited():
    m = _model()
    est = KappaEstimator(m, TS, _settings())
    _feed(est, m, 5.0, [(200, 0.09, 25.0)], noise=0.1)   # S theta constant: nothing to learn
    assert not est.excited
    assert est.value == m.kappa
    # excited once, then held still for long: the estimate stays where it was
    _feed(est, m, 5.0, [(30, 0.09, 35.0), (30, 0.09, 20.0), (30, 0.09, 35.0)], noise=0.1)
    learned = est.value
    assert learned != m.kappa
    _feed(est, m, 5.0, [(400, 0.09, 35.0)])    # held still: excitation forgotten, value kept
    assert not est.excited
    assert est.value == pytest.approx(learned, abs=0.02)
    learned = est.value
    _feed(est, m, 1.0, [(400, 0.09, 35.0)], tau0=5e-3)   # load and truth change, no excitation
    assert not est.excited
    assert est.value == learned


def test_outside_the_physical_range_is_bounded_and_reported():
    m = _model()
    est = KappaEstimator(m, TS, _settings(kappa_max=6.0, kappa_rate_limit=10.0))
    _feed(est, m, 20.0, [(30, 0.09, 20.0), (30, 0.09, 35.0)] * 3)
    assert est.fit > 6.0
    assert est.at_bound
    assert est.value == 6.0


def test_rate_limited():
    m = _model()
    est = KappaEstimator(m, TS, _settings(kappa_rate_limit=0.01))
    _feed(est, m, 8.0, [(30, 0.09, 20.0), (30, 0.09, 35.0)])
    assert abs(est.value - m.kappa) <= 0.01 * 60.0 + 1e-9


def test_settings_reject_an_empty_range():
    with pytest.raises(ValueError, match='mpc.kappa_min'):
        _settings(kappa_min=5.0, kappa_max=4.0)


def test_controller_maps_stiffness_with_the_estimate_and_can_switch_it_off():
    c = JointController({})
    c.set_stiffness(0.45)
    s_model = float(c.sum_target(np.array([0.05]))[0])
    c.kappa_estimator.value = 2 * c.model.kappa
    s_est = float(c.sum_target(np.array([0.05]))[0])
    m = c.model
    assert m.r**2 * (2 * m.k + 2 * m.kappa * s_est) == pytest.approx(0.45)
    assert s_est < s_model
    c.update({'mpc.kappa_estimation': False})
    assert float(c.sum_target(np.array([0.05]))[0]) == pytest.approx(s_model)
    assert c.kappa == m.kappa


def test_temperature_offset_stands_for_the_model_stiffness():
    c = JointController({})
    c.set_temperature_offset(10.0)
    theta = np.array([0.09])
    s_nominal = float(c.sum_target(theta)[0])
    k_cmd = c.stiffness_command(0.09)
    c.kappa_estimator.value = 1.5
    s = float(c.sum_target(theta)[0])
    m = c.model
    assert s == pytest.approx(2.0 * s_nominal)
    assert m.r**2 * (2 * m.k + 1.5 * s) == pytest.approx(k_cmd)
    assert math.isfinite(k_cmd)
