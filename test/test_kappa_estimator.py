"""
Online kappa estimate: frozen, bounded, convergent, and driving the stiffness -> sum map.

It is frozen without excitation, bounded to the physical range, converges on data from the
torque balance, and drives the stiffness -> sum map of the controller.
"""
import math

import numpy as np
import pytest

from scp_ros.config.schema import defaults
from scp_ros.control.controller import JointController
from scp_ros.control.joint_sample import JointSample
from scp_ros.control.kappa_estimator import KappaEstimator
from scp_ros.control.kappa_settings import KappaSettings
from scp_ros.control.model import ModelParams

TS = 0.04


def _settings(**kw):
    v = defaults(['mpc'])
    for k, x in kw.items():
        assert f'mpc.{k}' in v, k
        v[f'mpc.{k}'] = x
    return KappaSettings.from_values(v)


def _model():
    return ModelParams.from_values(defaults(['', 'model']))


def _truth_D(m, kappa, theta, S, tau, c1, c2):
    """
    Return the dT2 - dT1 that holds theta at temperature sum S (quasi-static truth balance).

    The stiffening is kappa, the bundle force-per-degC c1, c2 and the load torque tau.
    """
    # r (c2 dT2 - c1 dT1) - r^2 (2 k + kappa S) theta + tau = 0 with dT = (S -+ D) / 2
    return (m.r**2 * (2 * m.k + kappa * S) * theta - tau - m.r * (c2 - c1) * S / 2) / (
        m.r * (c1 + c2) / 2)


def _feed(est, m, kappa, schedule, tau=-0.012, c_ratio=0.93, noise=0.1, lag=0.1, seed=0,
          thermal_s=12.0, b_ratio=1.0):
    """
    Feed segments (seconds, theta, S) of a simulated joint to ``est``.

    The bundle temperatures move with their thermal time
    constant (12 s without power limits; heating at full power is faster) towards what holds
    theta at sum S, the joint follows its torque balance
    (overdamped: ``2 b r^2 thetadot = torque``), the temperatures are read through a first-order
    lag ``lag`` with white noise. The truth's damping is ``b_ratio`` times the model's.
    """
    rng = np.random.default_rng(seed)
    c1, c2 = m.c, m.c * c_ratio
    state = getattr(est, '_test_state', None) or [schedule[0][1], 0.0, 0.0, 0.0, 0.0]
    theta, dT1, dT2, r1, r2 = state
    a_T = TS / thermal_s
    a_ir = -math.expm1(-TS / lag) if lag > 0 else 1.0   # as scp_ros.sim.daq reads it
    h = TS / 20
    for seconds, theta_target, S_target in schedule:
        D_target = _truth_D(m, kappa, theta_target, S_target, tau, c1, c2)
        for _ in range(int(seconds / TS)):
            dT1 += a_T * (0.5 * (S_target - D_target) - dT1)
            dT2 += a_T * (0.5 * (S_target + D_target) - dT2)
            for _ in range(20):
                torque = (m.r * (c2 * dT2 - c1 * dT1)
                          - m.r**2 * (2 * m.k + kappa * (dT1 + dT2)) * theta + tau)
                theta += h * torque / (2 * b_ratio * m.b * m.r**2)
            r1 += a_ir * (dT1 - r1)
            r2 += a_ir * (dT2 - r2)
            n1, n2 = noise * rng.standard_normal(2)
            est.update(theta, r1 + n1, r2 + n2)
    est._test_state = [theta, dT1, dT2, r1, r2]


SWEEP = [(40, 0.09, 25.0), (40, 0.09, 40.0), (40, 0.17, 45.0), (40, 0.17, 60.0),
         (40, 0.05, 30.0), (40, 0.12, 50.0)]


@pytest.mark.parametrize('kappa', [1.5, 5.0])
def test_converges_to_true_kappa_with_bundle_mismatch_and_load(kappa):
    m = _model()
    est = KappaEstimator(m, TS, _settings(kappa_rate_limit=5.0))
    _feed(est, m, kappa, SWEEP)
    assert est.excited
    assert est.value == pytest.approx(kappa, abs=0.2)
    assert est.std < 0.3
    beta_true = -(0.93 - 1.0) * m.c / (2 * m.r)
    assert est.params[1] == pytest.approx(beta_true, rel=0.2)   # the mismatch, told apart


def test_one_angle_cannot_tell_kappa_from_the_bundle_mismatch():
    """
    At one angle only the torque (kappa theta + beta) S is seen.

    The prior splits it and the posterior stays wide; angle changes separate the two.
    """
    m = _model()
    one = KappaEstimator(m, TS, _settings(kappa_rate_limit=5.0))
    _feed(one, m, 5.0, [(s, 0.09, S) for s, _, S in SWEEP])
    two = KappaEstimator(m, TS, _settings(kappa_rate_limit=5.0))
    _feed(two, m, 5.0, SWEEP)
    assert abs(one.fit - 5.0) > 3 * abs(two.fit - 5.0)
    assert one.std > 3 * two.std


def test_sensor_lag_is_undone():
    """Fast heating read through the IR lag: without undoing it the fit is biased."""
    m = _model()
    fast = [(4, 0.09, 25.0), (4, 0.17, 60.0), (4, 0.05, 20.0)] * 8
    est = KappaEstimator(m, TS, _settings(kappa_rate_limit=5.0, kappa_sensor_lag=0.3))
    raw = KappaEstimator(m, TS, _settings(kappa_rate_limit=5.0, kappa_sensor_lag=0.0))
    for e in (est, raw):
        _feed(e, m, 5.0, fast, lag=0.3, noise=0.0, thermal_s=1.0)
    assert abs(est.fit - 5.0) < 0.5 * abs(raw.fit - 5.0)


@pytest.mark.parametrize('b_ratio', [0.7, 1.0, 1.3])
def test_a_wrong_model_damping_is_not_taken_for_stiffening(b_ratio):
    """
    Fast moves on a truth with another damping: fitted, the damping error does not bias kappa.

    With ``model.b`` taken as exact the moving torque the damping leaves unexplained reads as
    stiffening (2.0 or 8.1 for a true 5 at 1.3 or 0.7 times the damping); fitted with its prior
    the estimate stays near the truth whatever the damping.
    """
    m = _model()
    fast = [(4, 0.09, 25.0), (4, 0.17, 60.0), (4, 0.05, 20.0)] * 8
    fitted = KappaEstimator(m, TS, _settings(kappa_rate_limit=5.0, kappa_damping_std=0.3))
    exact = KappaEstimator(m, TS, _settings(kappa_rate_limit=5.0, kappa_damping_std=0.0))
    for e in (fitted, exact):
        _feed(e, m, 5.0, fast, thermal_s=1.0, b_ratio=b_ratio)
    assert fitted.fit == pytest.approx(5.0, abs=0.7)
    assert fitted.params[4] / (2 * m.b) == pytest.approx(b_ratio - 1.0, abs=0.1)
    if b_ratio != 1.0:
        assert abs(exact.fit - 5.0) > 2.0 * abs(fitted.fit - 5.0)


def test_frozen_when_not_excited():
    m = _model()
    est = KappaEstimator(m, TS, _settings())
    _feed(est, m, 5.0, [(200, 0.09, 0.0)])   # nothing heated: nothing to learn
    assert not est.excited
    assert est.value == m.kappa
    assert est.std > 0.9 * _settings().prior_std
    _feed(est, m, 5.0, SWEEP)
    learned = est.value
    assert learned != m.kappa
    _feed(est, m, 5.0, [(400, 0.12, 50.0)])    # held still: the estimate stays where it was
    assert est.value == pytest.approx(learned, abs=0.2)


def test_outside_the_physical_range_is_bounded_and_reported():
    m = _model()
    est = KappaEstimator(m, TS, _settings(kappa_max=6.0, kappa_rate_limit=10.0,
                                          kappa_prior_std=30.0))
    _feed(est, m, 20.0, SWEEP, tau=0.0)
    assert est.fit > 6.0
    assert est.at_bound
    assert est.value == 6.0


def test_rate_limited():
    m = _model()
    est = KappaEstimator(m, TS, _settings(kappa_rate_limit=0.01))
    _feed(est, m, 8.0, SWEEP[:2])
    assert abs(est.value - m.kappa) <= 0.01 * 80.0 + 1e-9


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
    k_cmd = c.target.stiffness_command(0.09)
    c.kappa_estimator.value = 1.5
    s = float(c.sum_target(theta)[0])
    m = c.model
    assert s == pytest.approx(2.0 * s_nominal)
    assert m.r**2 * (2 * m.k + 1.5 * s) == pytest.approx(k_cmd)
    assert math.isfinite(k_cmd)


def test_a_raised_sum_keeps_headroom_for_the_angle_loop():
    """
    An estimate below model.kappa raises the sum, but not into the last headroom.

    The headroom is the last mpc.kappa_sum_headroom degC the bundles can hold; the model's own
    target stays as it was. Read from a step at 0.17 rad (the TDE without a pair: no load).
    """
    c = JointController({})
    c.set_temperature_offset(15.0)
    c.set_angle(0.17)
    theta, d = np.full(c.N, 0.17), np.zeros(4)

    def held_sum():
        """Return the sum target [degC] over the horizon a fresh step clips to."""
        c.reset()
        c.step(JointSample(0.0, 0.17, 0.0, 30.0, 30.0))
        return c._sums[4].copy()
    s_model = held_sum()
    c.kappa_estimator.value = 1.0
    s = held_sum()
    D = c.sum_limits.bounds(theta, d, c._dT_max)[0]     # |the difference the angle needs|
    hi = 2.0 * c._dT_max - D
    headroom = c.values['mpc.kappa_sum_headroom']
    assert np.all(s > s_model)
    assert np.all(s <= hi - headroom + 1e-9)
    c.update({'mpc.kappa_sum_headroom': 0.0})
    assert np.all(held_sum() == pytest.approx(hi))
    c.kappa_estimator.value = 6.0       # a lower sum is never held back
    assert np.all(held_sum() < s_model)


@pytest.mark.slow
def test_stiffness_hold_with_a_softer_truth_meets_the_stiffness_target():
    """
    Closed loop on the truth plant (plant.kappa 1.5, model 3): stiffness error under 5 %.

    The estimate brings the stiffness error under 5 % where the model's kappa leaves it above,
    the angle still held.
    """
    from scp_ros.experiments.runner import run_experiment
    from scp_ros.config.loader import load_config

    on = run_experiment('stiffness_hold', load_config(overrides={'plant.kappa': 1.5}))['metrics']
    off = run_experiment('stiffness_hold', load_config(overrides={
        'plant.kappa': 1.5, 'mpc.kappa_estimation': False}))['metrics']
    assert off['stiffness_error_pct'] > 5.0
    assert on['stiffness_error_pct'] <= 5.0
    assert 1.2 <= on['kappa_final'] <= 2.4
    assert on['max_abs_error_deg'] <= 0.1
    assert on['temperature_limit_violations'] == 0


@pytest.mark.parametrize('damping_std', [0.3, 0.0])
def test_the_compiled_update_gives_what_python_running_it_gives(monkeypatch, damping_std):
    """The per-sample kernel, compiled, follows its own source run by Python over a sweep."""
    from scp_ros.control import kappa_estimator as ke
    m = _model()
    settings = _settings(kappa_rate_limit=5.0, kappa_damping_std=damping_std)
    compiled = KappaEstimator(m, TS, settings)
    _feed(compiled, m, 3.0, SWEEP[:3])
    monkeypatch.setattr(ke, '_fit_sample', ke._fit_sample.py_func)
    monkeypatch.setattr(ke, '_posterior', ke._posterior.py_func)
    by_python = KappaEstimator(m, TS, settings)
    _feed(by_python, m, 3.0, SWEEP[:3])
    assert compiled.excited and by_python.excited
    np.testing.assert_allclose(compiled.params, by_python.params, rtol=1e-9)
    assert compiled.value == pytest.approx(by_python.value, rel=1e-12)
    assert compiled.std == pytest.approx(by_python.std, rel=1e-9)


def test_a_sample_the_fit_cannot_use_freezes_it_without_an_exception():
    """A non-finite sample leaves the fit unexcited and the value where it was (no fit from it)."""
    est = KappaEstimator(_model(), TS, _settings())
    est.update(0.1, 1.0, 2.0)
    value = est.value
    assert est.update(math.nan, 1.0, 2.0) == value
    assert not est.excited and math.isnan(est.fit)
