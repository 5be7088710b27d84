"""Controller core: QP constraints, solver agreement, eq. 10, fallbacks, setpoint handling."""
import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.control import model as mdl
from scp_ros.control.controller import JointController
from scp_ros.control.joint_sample import JointSample
from scp_ros.control.mpc import Backend
from scp_ros.control.thermal_limits import eq10_limits, power_bounds
from scp_ros.units import DEG


def values(**changes):
    v = load_config().values
    v.update({k.replace('__', '.'): x for k, x in changes.items()})
    return v


@pytest.fixture(scope='module')
def controller():
    return JointController(values())


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(-0.4, 0.4), thetadot=st.floats(-2.0, 2.0), T1=st.floats(15.0, 110.0),
       T2=st.floats(15.0, 110.0), ref=st.floats(-0.3, 0.3), T_s=st.floats(-5.0, 60.0),
       horizon_rows=st.booleans())
def test_first_move_respects_every_bound(
    controller, theta, thetadot, T1, T2, ref, T_s, horizon_rows
):
    c = controller
    c.reset()
    c.update({'mpc.horizon_temperature_limit': horizon_rows})
    c.set_angle(ref)
    c.set_temperature_offset(T_s)
    res = c.step(JointSample(0.0, theta, thetadot, T1, T2))
    m = c.model
    assert res.status in ('ok', 'fallback')
    assert np.all(np.isfinite(res.duty)) and np.all((res.duty >= 0.0) & (res.duty <= 1.0))
    bounds = power_bounds(m, c.Ts, (T1, T2), c.margin)
    assert np.all(res.power >= -1e-9)
    assert np.all(res.power <= bounds.upper + 1e-6)
    assert np.all(res.power <= mdl.max_power(m) + 1e-9)
    # the model's next temperatures stay at or below T_max - margin unless already above it
    dT_next = c.dm.A[2:, 2:] @ (np.array([T1, T2]) - m.T_amb) + c.dm.B[2:] @ res.power
    ceiling = m.T_max - c.margin - m.T_amb
    hot = np.array([T1, T2]) - m.T_amb >= ceiling
    assert np.all(hot | (dT_next <= ceiling + 1e-3))
    assert math.isfinite(res.temperature_sum_target)


SOLVERS = ['daqp', 'osqp_direct', 'qpsolvers_daqp', 'qpsolvers_osqp', 'quadprog', 'proxqp']


@pytest.mark.parametrize('T', [(40.0, 60.0), (30.0, 78.5)])
def test_first_move_matches_across_solvers(T):
    moves = {}
    for solver in SOLVERS:
        c = JointController(values(mpc__solver=solver))
        c.set_angle(8 * DEG)
        c.set_temperature_offset(10.0)
        c.step(JointSample(0.0, 5 * DEG, 0.0, *T))
        res = c.step(JointSample(0.04, 5.05 * DEG, 0.01, T[0] + 0.01, T[1] + 0.05))
        assert res.status == 'ok', (solver, res.warnings)
        moves[solver] = res.power
    ref = moves['daqp']
    for solver, p in moves.items():
        np.testing.assert_allclose(p, ref, atol=1e-2, err_msg=solver)


def test_eq10_matches_hand_computation():
    # C_th (T_bound - T_k)/T + lambda (T_k - T_amb), Table I C_th, fan-cooled lambda, 25 Hz
    p_min, p_max = eq10_limits(7.81, 0.651, 0.04, 25.0, 25.0, 79.0, 60.0)
    assert p_max == pytest.approx(7.81 * 19.0 / 0.04 + 0.651 * 35.0)   # 3732.535 W
    assert p_min == pytest.approx(7.81 * -35.0 / 0.04 + 0.651 * 35.0)
    m = load_config().model
    b = power_bounds(m, 0.04, (60.0, 78.95), margin=1.0)
    assert b.upper[0] == pytest.approx(mdl.max_power(m))               # hardware limit wins
    assert b.upper[1] == pytest.approx(7.81 * 0.05 / 0.04 + 0.651 * 53.95)  # 44.88 W
    assert np.all(b.lower == 0.0)
    hot = power_bounds(m, 0.04, (85.0, 79.5), margin=1.0)
    assert np.all(hot.upper == 0.0) and np.all(hot.over_limit)


def test_reading_above_T_max_gives_finite_bounded_output():
    c = JointController(values())
    c.set_angle(10 * DEG)
    c.set_temperature_offset(10.0)
    for k in range(5):
        res = c.step(JointSample(0.04 * k, 0.0, 0.0, 30.0, 95.0 + k))
        assert res.status in ('ok', 'fallback')
        assert np.all(np.isfinite(res.duty)) and np.all((res.duty >= 0) & (res.duty <= 1))
        assert res.power[1] == 0.0
        assert any('bundle 2 reading' in w for w in res.warnings) == (
            k == 0
        )  # once, then throttled


class FailingBackend:
    name = 'failing'

    def set_hessian(self, H):
        pass

    def solve(self, f, lb, ub, h):
        raise RuntimeError('injected failure')


class WrongBackend(FailingBackend):
    def solve(self, f, lb, ub, h):
        return np.full(lb.shape, 1e6), 'ok'   # violates the bounds: inaccurate


@pytest.mark.parametrize('backend', [FailingBackend, WrongBackend])
def test_failed_solve_falls_back_and_is_counted(backend):
    c = JointController(values())
    c.set_angle(5 * DEG)
    c.set_temperature_offset(10.0)
    good = c.step(JointSample(0.0, 0.0, 0.0, 30.0, 40.0))
    assert good.status == 'ok'
    plan = c.plan.copy()
    c.mpc.backend = backend()
    res = c.step(JointSample(0.04, 0.0, 0.0, 30.0, 40.0))
    assert res.status == 'fallback' and c.fallback_count == 1
    np.testing.assert_allclose(
        res.power, mdl.power_from_duty(c.model, mdl.duty_from_power(c.model, plan[2:4]))
    )
    for k in range(2, 30):   # keeps running on fallbacks, always bounded
        res = c.step(JointSample(0.04 * k, 0.0, 0.0, 30.0, 79.5))
        assert res.status == 'fallback' and np.all(np.isfinite(res.duty))
        seen = np.array([30.0, 79.5]) - c.values['mpc.observer_reading_tolerance']
        assert np.all(res.power <= power_bounds(c.model, c.Ts, seen, c.margin).upper + 1e-9)
    assert c.fallback_count == 29


def test_fallback_without_plan_is_zero():
    c = JointController(values())
    c.mpc.backend = FailingBackend()
    res = c.step(JointSample(0.0, 0.0, 0.0, 30.0, 40.0))
    assert res.status == 'fallback' and np.all(res.duty == 0.0)


@pytest.mark.parametrize(
    'bad', [{'theta': float('nan')}, {'T1': float('inf')}, {'t': float('nan')}]
)
def test_untrusted_sample_gives_zero_heating(bad):
    c = JointController(values())
    s = {'t': 0.0, 'theta': 0.0, 'thetadot': 0.0, 'T1': 30.0, 'T2': 30.0}
    s.update(bad)
    res = c.step(JointSample(**s))
    assert res.status == 'invalid_input' and np.all(res.duty == 0.0)


def test_stiffness_setpoint_maps_through_the_model_and_clamps_with_warning():
    c = JointController(values())
    m = c.model
    c.set_angle(5 * DEG)
    assert c.set_stiffness(0.45) is None
    res = c.step(JointSample(0.0, 5 * DEG, 0.0, 40.0, 60.0))
    assert res.stiffness_command == 0.45
    target = mdl.temperature_sum_for_stiffness(m, 0.45)
    assert (res.temperature_sum_target == pytest.approx(target, abs=1e-9)
            or res.temperature_sum_target > target)  # raised by the load
    fr = mdl.feasible_range(m.replace(T_max=m.T_max - c.margin), 5 * DEG)
    w = c.set_stiffness(10.0)
    assert w is not None and 'clamped' in w
    assert c.target.stiffness == pytest.approx(fr.stiffness_max)
    w = c.set_temperature_offset(-3.0)
    assert w is not None and 'clamped' in w and c.target.T_s == 0.0
    for bad in (0.0, -1.0, float('nan')):
        with pytest.raises(ValueError):
            c.set_stiffness(bad)


def test_paper_T_s_form_sum_target():
    c = JointController(values(mpc__load_aware_sum=False))
    c.set_angle(5 * DEG)
    c.set_temperature_offset(10.0)
    res = c.step(JointSample(0.0, 5 * DEG, 0.0, 40.0, 60.0))
    assert res.temperature_sum_target == pytest.approx(
        mdl.paper_K(c.model) * 5 * DEG + 10.0, rel=1e-6
    )
    assert res.stiffness_command == pytest.approx(
        mdl.joint_stiffness(c.model, res.temperature_sum_target)
    )


def test_trajectory_is_interpolated_and_validated():
    c = JointController(values())
    c.set_trajectory([0.0, 1.0], [0.0, 0.1])
    np.testing.assert_allclose(c.reference.angles(np.array([0.5, 2.0])), [0.05, 0.1])
    for times, pos in (
        ([0.0, 0.0], [1, 2]),
        ([0.0], [1.0, 2.0]),
        ([], []),
        ([0.0, 1.0], [0.0, float('nan')]),
    ):
        with pytest.raises(ValueError):
            c.set_trajectory(times, pos)
    with pytest.raises(ValueError):
        c.set_angle(float('inf'))


def test_update_changes_weights_and_refuses_structural():
    c = JointController(values())
    H0 = c.mpc.H.copy()
    c.update({'mpc.weight_theta': 2 * c.values['mpc.weight_theta']})
    assert not np.allclose(H0, c.mpc.H)
    with pytest.raises(ValueError, match='N_p'):
        c.update({'mpc.N_p': 10})
    with pytest.raises(ValueError, match='model.c'):
        c.update({'model.c': 0.05})
    with pytest.raises(ValueError, match='tde_filter_alpha'):
        c.update({'mpc.tde_filter_alpha': 0.0})
    assert c.values['mpc.tde_filter_alpha'] == load_config().values['mpc.tde_filter_alpha']


def _step_figures(c, steps=60):
    """Step ``c`` through a hot, moving sample sequence; return each step's numbers."""
    c.set_angle(0.1)
    c.set_temperature_offset(10.0)
    c.kappa_estimator.value = 1.0      # an estimate off the model's: the kappa switch shows
    out = []
    for k in range(steps):
        sample = JointSample(k * c.Ts, 0.1 * math.sin(k / 5), 0.02 * math.cos(k / 5),
                             60.0 + 15.0 * math.sin(k / 7), 72.0 + 7.5 * math.cos(k / 9))
        r = c.step(sample)
        out.append([*r.duty, *r.power, r.temperature_sum_target, r.kappa])
    return np.array(out)


@pytest.mark.parametrize('name, value', [
    ('mpc.temperature_margin', 4.0), ('mpc.tde', False), ('mpc.load_aware_sum', False),
    ('mpc.kappa_estimation', False), ('mpc.observer_reading_tolerance', 0.05),
])
def test_an_update_takes_effect_on_the_next_step(name, value):
    """The step reads these values once per update: an updated one is used from then on."""
    built_with = _step_figures(JointController(values(**{name.replace('.', '__'): value})))
    updated = JointController(values())
    updated.update({name: value})
    np.testing.assert_array_equal(_step_figures(updated), built_with)
    assert not np.array_equal(_step_figures(JointController(values())), built_with)


def test_angle_converges_without_offset_on_the_nominal_plant():
    from scp_ros.experiments.runner import run_profile
    from scp_ros.experiments.profiles import constant
    # noise-free readings hold still like a stuck sensor: the safety layer's plausibility
    # monitor (in the loop, as in the graph) would latch zero heating
    cfg = load_config(overrides={'plant.nominal': True, 'safety.plausibility_check': False})
    r = run_profile(cfg, constant(6 * DEG, temperature_offset=10.0, duration=30.0))
    err = np.degrees(r.log.theta - r.log.theta_ref)
    assert abs(err[-1]) < 1e-3
    assert np.max(np.abs(err[-100:])) < 1e-3
    S = r.log.T1 + r.log.T2 - 2 * r.log.T_amb
    assert S[-1] == pytest.approx(r.log.T_sum_target[-1], abs=0.5)
    assert r.log.fallback_count == 0


def test_unreachable_angle_is_reported():
    c = JointController(values())
    c.set_angle(25 * DEG)    # needs about 87 degC of difference; a bundle may rise 54 degC
    c.set_temperature_offset(5.0)
    res = c.step(JointSample(0.0, 0.0, 0.0, 25.0, 25.0))
    assert res.status == 'ok'
    assert any('not reachable' in w for w in res.warnings)


def test_reading_jump_above_T_max_cuts_heating_at_once_despite_the_observer():
    c = JointController(values())
    c.set_angle(10 * DEG)
    c.set_temperature_offset(10.0)
    for k in range(20):
        c.step(JointSample(0.04 * k, 0.1, 0.0, 26.0, 70.0))
    res = c.step(JointSample(0.8, 0.1, 0.0, 26.0, 80.5))  # observer alone would still say about 71
    assert res.power[1] == 0.0


def test_unexpected_error_inside_a_step_gives_zero_heating():
    c = JointController(values())
    c.target = None   # anything that breaks inside the step
    res = c.step(JointSample(0.0, 0.0, 0.0, 30.0, 30.0))
    assert res.status == 'fallback' and np.all(res.duty == 0.0) and c.fallback_count == 1


@settings(max_examples=40, deadline=None)
@given(x=st.lists(st.floats(-50.0, 50.0), min_size=4, max_size=4),
       d=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4),
       ceiling=st.floats(0.0, 80.0), horizon_rows=st.booleans())
@pytest.mark.slow
def test_fused_step_data_equal_the_textbook_terms(x, d, ceiling, horizon_rows):
    """The one-product linear term and horizon right side equal eq. 7's terms written out."""
    c = JointController(values(mpc__horizon_temperature_limit=horizon_rows))
    mpc = c.mpc
    N = mpc.N
    x0, dd = np.array(x), np.array(d)
    theta_ref = np.linspace(0.0, 0.2, N)
    sum_ref = np.linspace(10.0, 30.0, N)
    u_prev = np.array([1.0, 2.0])
    seen = {}

    class Spy(Backend):
        name = 'spy'

        def solve(self, f, lb, ub, h):
            seen.update(f=f.copy(), h=h.copy())
            return None, 'spy'

    mpc.backend = Spy(mpc.H, mpc.G)
    mpc.solve(x0, dd, theta_ref, sum_ref, u_prev, np.zeros(2 * N), np.full(2 * N, 5.0), ceiling)
    free = mpc.free_response(x0, dd)
    np.testing.assert_allclose(seen['f'], mpc.linear_term(free, theta_ref, sum_ref, u_prev),
                               rtol=1e-9, atol=1e-6 * (1 + np.abs(seen['f']).max()))
    expected_h = np.maximum(ceiling - free[mpc._T_rows], 0.0) if horizon_rows else np.zeros(0)
    np.testing.assert_allclose(seen['h'], expected_h, rtol=1e-9, atol=1e-9)


def test_sum_clamp_warns_once_when_it_starts_then_again_after_release():
    c = JointController(values())
    c.set_angle(5 * DEG)
    c.set_temperature_offset(0.0)
    c.target.T_s = 500.0   # past what any bundle can hold (set_temperature_offset would clamp it)
    warned = [
        any(
            'temperature-sum target' in w
            for w in c.step(JointSample(0.04 * k, 5 * DEG, 0.0, 40.0, 50.0)).warnings
        )
        for k in range(5)
    ]
    assert warned == [True, False, False, False, False]
    c.target.T_s = 5.0
    assert not any(
        'temperature-sum target' in w
        for w in c.step(JointSample(0.2, 5 * DEG, 0.0, 40.0, 50.0)).warnings
    )
    c.target.T_s = 500.0
    quiet = c.step(JointSample(0.24, 5 * DEG, 0.0, 40.0, 50.0)).warnings  # within 10 s: throttled
    late = c.step(JointSample(12.0, 5 * DEG, 0.0, 40.0, 50.0)).warnings
    c.target.T_s = 5.0
    c.step(JointSample(12.04, 5 * DEG, 0.0, 40.0, 50.0))
    c.target.T_s = 500.0
    assert not any('temperature-sum target' in w for w in quiet)
    assert not any('temperature-sum target' in w for w in late)   # still clamped since 0.24 s
    again = c.step(JointSample(23.0, 5 * DEG, 0.0, 40.0, 50.0)).warnings
    assert any('temperature-sum target' in w for w in again)


@pytest.mark.parametrize('overrides', [{}, {'mpc.tde': False, 'mpc.kappa_estimation': False},
                                       {'mpc.horizon_temperature_limit': False}])
def test_the_compiled_step_is_its_python_source(monkeypatch, overrides):
    """
    The step's compiled call gives what its source run by Python gives, sample for sample.

    The compiled run is one call per step with DAQP's C route (:func:`step_core.step_direct`).
    Then every compiled piece is swapped for its Python function (``py_func``) and DAQP is
    called through its Python ``Model`` (the C calls cannot run in Python); a closed loop with a
    stiffness schedule, the TDE and the kappa fit on (and off) is run both ways.
    """
    from scp_ros.control import (daqp_direct, feasibility, kappa_estimator, mpc, step_core,
                                 sum_target, tde, thermal_limits)
    from scp_ros.experiments.profiles import stiffness_hold
    from scp_ros.experiments.runner import run_profile
    config = load_config(overrides=overrides)
    assert JointController(config.values).mpc.backend.direct is not None
    compiled = run_profile(config, stiffness_hold(), duration=20.0)
    for module, name in [(step_core, 'before_qp'), (step_core, 'observe_pair'),
                         (step_core, '_fit_sample'), (step_core, 'tde_step'),
                         (step_core, 'sum_target_into'), (step_core, 'sum_bounds'),
                         (step_core, 'keep_headroom'), (step_core, 'first_move_pair'),
                         (step_core, 'qp_data'), (step_core, 'take_plan'),
                         (step_core, 'record_input'), (step_core, '_power_of_duty'),
                         (step_core, '_duty_of_power'), (step_core, 'clip_into'),
                         (sum_target, 'stiffness_command_at'), (kappa_estimator, '_posterior'),
                         (feasibility, 'bounds_pair'), (thermal_limits, 'eq10_limits'),
                         (mpc, 'violation'), (mpc, 'refusal'), (tde, 'record_input')]:
        monkeypatch.setattr(module, name, getattr(module, name).py_func)
    monkeypatch.setattr(daqp_direct, 'unavailable', lambda: 'the Python route, for this test')
    assert JointController(config.values).mpc.backend.direct is None
    by_python = run_profile(config, stiffness_hold(), duration=20.0)
    np.testing.assert_allclose(compiled.log.duty, by_python.log.duty, rtol=1e-9, atol=1e-12)
    assert compiled.metrics['stiffness_error_pct'] == pytest.approx(
        by_python.metrics['stiffness_error_pct'], rel=1e-9)


def test_a_model_without_stiffening_follows_its_temperature_offset():
    """
    model.kappa 0 (the sum sets no stiffness): no step fails, the angle is held as well.

    Before, the T_s target's kappa ratio divided 0 by 0 in every step: zero heating throughout.
    """
    from scp_ros.experiments.profiles import composite_sine
    from scp_ros.experiments.runner import run_profile
    config = load_config(overrides={'model.kappa': 0.0, 'plant.kappa': 0.0})
    result = run_profile(config, composite_sine(), duration=20.0)
    assert not [w for w in result.warnings if 'failed' in w], result.warnings[:3]
    stiffening = run_profile(load_config(), composite_sine(), duration=20.0)
    assert result.metrics['rms_error_deg'] <= 1.1 * stiffening.metrics['rms_error_deg']


def test_an_overflowing_reading_costs_its_own_sample_not_the_loop():
    """A reading of 1e200 degC (finite) poisoned the kappa fit's sums; the loop goes on after."""
    c = JointController(values())
    c.set_temperature_offset(10.0)
    for k in range(10):
        c.step(JointSample(0.04 * k, 0.0, 0.0, 30.0, 30.0))
    c.step(JointSample(0.4, 0.0, 0.0, 1e200, 30.0))
    later = [c.step(JointSample(0.44 + 0.04 * k, 0.0, 0.0, 30.0, 30.0)) for k in range(20)]
    assert later[-1].status == 'ok' and later[-1].duty.max() > 0.0, later[-1].warnings
    assert not c.kappa_estimator.excited


def test_a_solution_against_a_bound_that_is_not_finite_is_refused():
    """The check refuses what it cannot check: a nan bound gives a nan violation."""
    from scp_ros.control.mpc import violation
    u, Gt = np.ones(4), np.ones((4, 1))     # one row G = [1 1 1 1], transposed
    lb, ub, h = np.zeros(4), np.full(4, 2.0), np.array([5.0])
    assert violation(u, lb, ub, Gt, h) == -1.0
    h[0] = 3.5
    assert violation(u, lb, ub, Gt, h) == 0.5           # the row: 4 against 3.5
    h[0] = 5.0
    for bad in (lb, ub, h):
        bad[0] = math.nan
        assert math.isnan(violation(u, lb, ub, Gt, h))
        bad[0] = 0.0 if bad is lb else (2.0 if bad is ub else 5.0)


def test_horizon_rows_switched_on_the_mpc_itself_are_written_every_step():
    """The rows' right side follows the MPC's own rows, not a copy of the setting."""
    c = JointController(values(mpc__horizon_temperature_limit=False))
    c.mpc.set_horizon_temperature_limit(True)
    c.set_temperature_offset(10.0)
    c.step(JointSample(0.0, 0.0, 0.0, 30.0, 30.0))
    n = 2 * c.N
    np.testing.assert_array_equal(c.mpc.h, np.maximum(c.mpc._fh[n:], 0.0))


def test_an_observer_without_a_bound_restarts_on_a_non_finite_estimate():
    """Without a bound a nan estimate restarts from the readings and says so (no format error)."""
    from scp_ros.control.temperature_observer import TemperatureObserver
    obs = TemperatureObserver([0.99, 0.99], [0.01, 0.01], gain=0.5)
    obs.update((10.0, 10.0), None)
    np.testing.assert_array_equal(obs.update((10.0, 10.0), (1.0, 1.0), (math.nan, 0.0)),
                                  [10.0, 10.0])
    assert obs.resets == 1 and 'no bound' in obs.reset_reason
