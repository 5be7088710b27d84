"""Time delay estimation, eq. 11, and its filter."""
import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.control.model import DiscreteModel
from scp_ros.control.tde import TimeDelayEstimator


def test_raw_estimate_recovers_a_constant_disturbance():
    dm = DiscreteModel.from_params(load_config().model, 0.04)
    d = np.array([1e-4, -2e-3, 0.01, -0.02])
    tde = TimeDelayEstimator(dm.A, dm.B, alpha=1.0)
    x = np.array([0.05, 0.0, 10.0, 20.0])
    rng = np.random.default_rng(0)
    for _ in range(5):
        tde.update(x)
        u = rng.uniform(0, 50, 2)
        tde.applied(u)
        x = dm.A @ x + dm.B @ u + d
    np.testing.assert_allclose(tde.update(x), d, rtol=1e-9, atol=1e-12)


def test_filter_converges_to_the_raw_estimate_and_tde_holds_without_pair():
    dm = DiscreteModel.from_params(load_config().model, 0.04)
    d = np.array([1e-4, 0.0, 0.01, 0.01])
    tde = TimeDelayEstimator(dm.A, dm.B, alpha=np.array([0.2, 0.2, 0.05, 0.05]))
    x = np.zeros(4)
    first = None
    for k in range(400):
        est = tde.update(x)
        if k == 1:
            first = est.copy()
        tde.applied(np.zeros(2))
        x = dm.A @ x + d
    np.testing.assert_allclose(first, [0.2e-4, 0.0, 0.05 * 0.01, 0.05 * 0.01], rtol=1e-9)
    np.testing.assert_allclose(tde.estimate, d, rtol=1e-6, atol=1e-15)   # 0 to rounding
    held = tde.estimate.copy()
    tde.invalidate()
    np.testing.assert_allclose(tde.update(x + 1.0), held)   # no previous pair: estimate kept


@pytest.mark.parametrize('alpha', [0.0, 1.5, -0.1])
def test_bad_alpha_is_refused(alpha):
    dm = DiscreteModel.from_params(load_config().model, 0.04)
    with pytest.raises(ValueError):
        TimeDelayEstimator(dm.A, dm.B, alpha)
