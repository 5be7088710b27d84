"""DAQP's C route (scp_ros.control.daqp_direct) against DAQP's Python Model, and its guards."""
import importlib.metadata

import daqp
import numba
import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.control import daqp_direct, step_core
from scp_ros.control.controller import JointController
from scp_ros.control.daqp_direct import DaqpDirect
from scp_ros.control.joint_sample import JointSample


def random_qps(ctrl, count, seed):
    """Yield QPs of the controller's shape: random linear terms, bounds and horizon rows' sides."""
    rng = np.random.default_rng(seed)
    n = ctrl.mpc.H.shape[0]
    rows = ctrl.mpc.G.shape[0]
    for _ in range(count):
        f = rng.normal(0.0, 50.0, n)
        lb = np.zeros(n)                      # U = 0 feasible, as in the controller's QPs
        ub = np.full(n, ctrl.p_max)
        ub[:2] = rng.uniform(0.0, ctrl.p_max, 2)
        bu = np.concatenate([ub, rng.uniform(0.0, 40.0, rows)])
        bl = np.concatenate([lb, np.full(rows, -1e30)])
        yield f, bu, bl


@pytest.mark.parametrize('rows', [True, False])
def test_the_c_route_answers_as_daqps_model_bit_for_bit(rows):
    ctrl = JointController(load_config(overrides={'mpc.horizon_temperature_limit': rows}).values)
    H, G = ctrl.mpc.H, ctrl.mpc.G
    qps = list(random_qps(ctrl, 200, 1))
    f, bu, bl = (np.array(a) for a in qps[0])
    direct = DaqpDirect(H, G, f, bu, bl)
    model = daqp.Model()
    model.setup(np.ascontiguousarray(H), qps[0][0], np.ascontiguousarray(G), qps[0][1], qps[0][2])
    active = 0
    for fq, buq, blq in qps:
        f[:], bu[:], bl[:] = fq, buq, blq
        flag = direct.solve()
        model.update(f=fq, bupper=buq, blower=blq)
        x, _, expected, _ = model.solve()
        assert flag == expected == 1
        np.testing.assert_array_equal(direct.x, x)
        active += int(np.any(np.isclose(x, buq[:x.size])))
    assert active > 50      # the bounds were active in many of them: not only interior optima
    assert direct.result[daqp_direct.SOLVE_TIME_WORD] > 0.0     # DAQP's own timer


def test_a_controller_steps_through_one_compiled_call_on_the_c_route():
    ctrl = JointController(load_config().values)
    assert ctrl.mpc.backend.route.startswith('C API')
    assert ctrl.mpc.backend.direct is not None and ctrl._state is not None
    ctrl.set_temperature_offset(10.0)
    res = ctrl.step(JointSample(0.0, 0.0, 0.0, 30.0, 30.0))
    assert res.status == 'ok' and res.duty.max() > 0.0
    assert res.solve_time_s > 0.0            # DAQP's own timer


def test_an_unknown_daqp_release_keeps_the_python_route(monkeypatch):
    """A DAQP whose C layout scp_ros does not know is never called through it."""
    real = importlib.metadata.version
    monkeypatch.setattr(importlib.metadata, 'version',
                        lambda name: '9.9.9' if name == 'daqp' else real(name))
    daqp_direct.unavailable.cache_clear()
    try:
        reason = daqp_direct.unavailable()
        assert reason is not None and 'daqp 9.9.9' in reason
        ctrl = JointController(load_config().values)
        assert ctrl.mpc.backend.direct is None and ctrl._state is None
        assert 'Python API' in ctrl.mpc.backend.route and '9.9.9' in ctrl.mpc.backend.route
        ctrl.set_temperature_offset(10.0)
        res = ctrl.step(JointSample(0.0, 0.0, 0.0, 30.0, 30.0))
        assert res.status == 'ok' and res.duty.max() > 0.0
    finally:
        monkeypatch.undo()
        daqp_direct.unavailable.cache_clear()
    assert daqp_direct.unavailable() is None


def test_a_c_route_that_disagrees_with_daqps_model_is_refused(monkeypatch):
    """The layout check at first use: a wrong answer to the known QP keeps the Python route."""
    solve = DaqpDirect.solve

    def off_by_a_bit(self):
        flag = solve(self)
        self.x[0] = np.nextafter(self.x[0], np.inf)
        return flag
    monkeypatch.setattr(DaqpDirect, 'solve', off_by_a_bit)
    daqp_direct.unavailable.cache_clear()
    try:
        reason = daqp_direct.unavailable()
        assert reason is not None and 'daqp.Model' in reason
    finally:
        daqp_direct.unavailable.cache_clear()


def test_an_infeasible_qp_on_the_c_route_falls_back_with_daqps_flag():
    ctrl = JointController(load_config().values)
    ctrl.set_temperature_offset(10.0)
    ctrl.step(JointSample(0.0, 0.0, 0.0, 30.0, 30.0))
    ctrl.mpc.lb[5], ctrl.mpc.ub[5] = 2.0, 1.0      # no input can hold this move
    res = ctrl.step(JointSample(0.04, 0.0, 0.0, 30.0, 30.0))
    assert res.status == 'fallback' and ctrl.fallback_count == 1
    assert any('daqp exit flag' in w for w in res.warnings), res.warnings
    assert np.all(np.isfinite(res.duty)) and np.all((res.duty >= 0.0) & (res.duty <= 1.0))


def _getter(name):
    """Return a compiled function returning the field ``name`` of a StepState (numba reads it)."""
    namespace = {}
    exec(f'def get(state):\n    return state.{name}\n', namespace)
    return numba.njit(namespace['get'])


GETTERS = {name: _getter(name) for name, _ in step_core.STATE_FIELDS}


def state_fields(ctrl):
    """Return the compiled step's arrays, by name, as its StepState holds them."""
    return {name: get(ctrl._state) for name, get in GETTERS.items()}


def expected_fields(ctrl):
    direct = ctrl.mpc.backend.direct
    arrays = (*ctrl._step_arrays(), direct.handle, direct.result, direct.x, ctrl.mpc.G_transposed,
              ctrl._plan, ctrl._found)
    return dict(zip((name for name, _ in step_core.STATE_FIELDS), arrays))


def assert_state_is_current(ctrl):
    held, expected = state_fields(ctrl), expected_fields(ctrl)
    for name, array in expected.items():
        assert held[name].ctypes.data == array.ctypes.data, name
        assert held[name].shape == array.shape, name


@pytest.mark.parametrize('change', [
    {'mpc.weight_theta': 2.0e5}, {'mpc.horizon_temperature_limit': False},
    {'mpc.tde_filter_alpha': 0.5}, {'mpc.temperature_observer_gain': 0.5},
    {'mpc.kappa_estimation': False}, {'mpc.temperature_margin': 3.0},
    {'mpc.observer_reading_tolerance': 2.0},
    {'mpc.solver_tolerance': 1e-5},
])
def test_the_compiled_step_always_works_on_the_controllers_own_arrays(change):
    """After any run-time change, a reset or a fallback, the step's state is the live arrays."""
    ctrl = JointController(load_config().values)
    ctrl.set_temperature_offset(10.0)
    assert_state_is_current(ctrl)
    for k in range(5):
        ctrl.step(JointSample(0.04 * k, 0.0, 0.0, 30.0, 31.0))
    ctrl.update(change)
    assert_state_is_current(ctrl)
    ctrl.reset()
    ctrl.step(JointSample(float('nan'), 0.0, 0.0, 30.0, 31.0))    # zero heating, invalidated
    res = ctrl.step(JointSample(1.0, 0.0, 0.0, 30.0, 31.0))
    assert res.status == 'ok'
    assert_state_is_current(ctrl)
    assert state_fields(ctrl)['c'][step_core.SOLVER_TOLERANCE] == ctrl.mpc.tolerance


@pytest.mark.parametrize('setpoint', [('temperature_offset', 12.0), ('stiffness', 0.45)])
def test_the_compiled_step_reports_what_the_python_objects_hold(setpoint):
    """Stiffness command, kappa's deviation and the angle now, as the step's objects give them."""
    ctrl = JointController(load_config().values)
    ctrl.set_trajectory([0.0, 2.0], [0.0, 0.1])
    kind, value = setpoint
    (ctrl.set_stiffness if kind == 'stiffness' else ctrl.set_temperature_offset)(value)
    for k in range(30):
        res = ctrl.step(JointSample(0.04 * k, 0.002 * k, 0.05, 35.0 + 0.1 * k, 36.0))
        assert res.status == 'ok'
        assert res.theta_reference == ctrl.reference.setpoint_at(0.04 * k)
        assert res.stiffness_command == ctrl.target.stiffness_command(res.theta_reference)
        assert res.kappa_std == ctrl.kappa_estimator.std
        assert res.kappa == ctrl.kappa


def test_settings_changed_on_the_objects_themselves_reach_the_compiled_step():
    """The estimators keep their arrays in place: the step never works on orphaned ones."""
    ctrl = JointController(load_config().values)
    ctrl.set_temperature_offset(10.0)
    for k in range(5):
        ctrl.step(JointSample(0.04 * k, 0.0, 0.0, 30.0, 31.0))
    ctrl.kappa_estimator.reset()
    ctrl.tde.set_alpha(0.5)
    ctrl.tde.set_bound(7.0)
    ctrl.step(JointSample(0.2, 0.0, 0.0, 30.0, 31.0))
    assert_state_is_current(ctrl)
    assert np.all(state_fields(ctrl)['alpha'] == 0.5)


def test_a_backend_bound_to_another_mpcs_arrays_is_not_called_compiled():
    """Another controller's DAQP workspace (another N, other arrays) takes the Python route."""
    ctrl = JointController(load_config().values)
    other = JointController(load_config(overrides={'mpc.N_p': 30}).values)
    ctrl.set_temperature_offset(10.0)
    ctrl.step(JointSample(0.0, 0.0, 0.0, 30.0, 31.0))
    ctrl.mpc.backend = other.mpc.backend
    res = ctrl.step(JointSample(0.04, 0.0, 0.0, 30.0, 31.0))
    assert ctrl._state is None                   # not bound to this MPC: no compiled call
    assert res.status == 'fallback'              # its Python route refuses the shapes
    assert np.all(np.isfinite(res.duty)) and np.all((res.duty >= 0.0) & (res.duty <= 1.0))
