"""Linear model, ZOH discretisation and steady-state maps, checked against independent maths."""
import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

from scp_ros.config.loader import load_config
from scp_ros.control import model as mdl


@pytest.fixture
def m(config_path):
    return load_config(config_path).model


def test_poles_match_the_design_notes(m):
    A, _ = mdl.continuous_matrices(m)
    poles = np.sort(np.linalg.eigvals(A).real)
    assert poles[0] == pytest.approx(-1840, rel=0.01)
    assert -1.9 < poles[-2] < -1.7 or -1.9 < poles[-3] < -1.7
    assert poles[-1] == pytest.approx(-m.lam / m.C_th)


def test_zoh_matches_scipy_cont2discrete(m):
    A, B = mdl.continuous_matrices(m)
    Ad, Bd = mdl.zoh(A, B, 0.04)
    Ad2, Bd2, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 2))), 0.04, method='zoh')
    np.testing.assert_allclose(Ad, Ad2, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(Bd, Bd2, rtol=1e-10, atol=1e-14)


def test_zoh_matches_a_stiff_ode_integration(m):
    A, B = mdl.continuous_matrices(m)
    dm = mdl.DiscreteModel.from_params(m, 0.04)
    x0 = np.array([0.05, -0.1, 10.0, 20.0])
    u = np.array([12.0, 30.0])
    sol = solve_ivp(
        lambda t, x: A @ x + B @ u, (0, 0.04), x0, method='Radau', rtol=1e-11, atol=1e-13
    )
    np.testing.assert_allclose(dm.step(x0, u), sol.y[:, -1], rtol=1e-7, atol=1e-9)


def test_steady_state_angle_formula(m):
    dm = mdl.DiscreteModel.from_params(m, 0.04)
    x = np.zeros(4)
    u = np.array([5.0, 15.0])
    for _ in range(8000):  # 320 s >> tau = 12 s
        x = dm.step(x, u)
    dT1, dT2 = u / m.lam
    assert x[2:] == pytest.approx([dT1, dT2], rel=1e-6)
    assert x[0] == pytest.approx(m.c * (dT2 - dT1) / (2 * m.k * m.r), rel=1e-6)
    assert x[0] == pytest.approx(mdl.angle_from_temperature_difference(m, dT2 - dT1), rel=1e-6)


@pytest.mark.slow
@given(theta=st.floats(-0.25, 0.25), s=st.floats(0.0, 100.0))
@settings(max_examples=50, deadline=None)
def test_maps_invert(theta, s):
    m = load_config().model
    d = mdl.temperature_difference_for_angle(m, theta)
    assert mdl.angle_from_temperature_difference(m, d) == pytest.approx(theta, abs=1e-12)
    k = mdl.joint_stiffness(m, s)
    assert mdl.temperature_sum_for_stiffness(m, k) == pytest.approx(s, abs=1e-9)
    dT1, dT2 = mdl.steady_temperatures(m, theta, s)
    assert dT1 + dT2 == pytest.approx(s) and dT2 - dT1 == pytest.approx(d)
    assert mdl.duty_from_power(m, mdl.power_from_duty(m, 0.3)) == pytest.approx(0.3)


def test_max_duty_is_the_power_limit_or_full_duty(m):
    assert mdl.max_duty(m) == pytest.approx(m.P_max * m.R / m.V_supply**2)  # 75 W of 265 W
    assert mdl.max_duty(m) < 1.0
    weak_supply = m.replace(V_supply=10.0)  # 29 W at full duty
    assert mdl.max_duty(weak_supply) == pytest.approx(1.0)
    assert mdl.power_from_duty(weak_supply, mdl.max_duty(weak_supply)) == pytest.approx(
        mdl.max_power(weak_supply))


def test_stiffness_formula_and_paper_K(m):
    assert mdl.joint_stiffness(m, 0.0) == pytest.approx(0.39875)
    assert mdl.joint_stiffness(m, 10.0) - mdl.joint_stiffness(m, 0.0) == pytest.approx(0.01875)
    assert mdl.paper_K(m) == pytest.approx(199.87, rel=1e-4)


def test_feasible_range(m):
    r = mdl.feasible_range(m, 0.0)
    assert math.degrees(r.theta_max) == pytest.approx(15.77, abs=0.01)
    assert (r.sum_min, r.sum_max) == (0.0, pytest.approx(110.0))
    r5 = mdl.feasible_range(m, math.radians(5))
    assert r5.sum_min == pytest.approx(mdl.temperature_difference_for_angle(m, math.radians(5)))
    assert r5.sum_max == pytest.approx(110.0 - r5.sum_min)
    assert r5.stiffness_min == pytest.approx(mdl.joint_stiffness(m, r5.sum_min))
    assert math.isnan(mdl.feasible_range(m, math.radians(20)).sum_min)
    # Table I's printed c cannot reach the paper's 10 deg
    t1 = load_config(mdl.__file__.replace('scp_ros/control/model.py', 'config/table_i.yaml')).model
    assert math.degrees(mdl.feasible_range(t1).theta_max) == pytest.approx(5.9, abs=0.05)
