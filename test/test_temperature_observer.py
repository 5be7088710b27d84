"""Model-based temperature observer in front of the MPC."""
import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.control.model import DiscreteModel
from scp_ros.control.temperature_observer import TemperatureObserver


def _thermal():
    dm = DiscreteModel.from_params(load_config().model, 0.04)
    return np.diag(dm.A)[2:], np.diag(dm.B[2:])


def test_gain_one_passes_readings_through():
    obs = TemperatureObserver(*_thermal(), gain=1.0)
    obs.update([1.0, 2.0], None)
    np.testing.assert_allclose(obs.update([5.0, 7.0], [10.0, 0.0]), [5.0, 7.0])


def test_observer_tracks_the_model_and_averages_noise():
    a, b = _thermal()
    obs = TemperatureObserver(a, b, gain=0.1)
    rng = np.random.default_rng(1)
    T = np.zeros(2)
    u = np.array([20.0, 40.0])
    errs_obs, errs_raw = [], []
    obs.update(T, None)
    for k in range(2000):
        T = a * T + b * u
        y = T + 0.15 * rng.standard_normal(2)
        est = obs.update(y, u)
        if k > 200:
            errs_obs.append(est - T)
            errs_raw.append(y - T)
    errs_obs, errs_raw = np.array(errs_obs), np.array(errs_raw)
    assert abs(errs_obs.mean()) < 0.02                      # no bias
    assert errs_obs.std() < 0.4 * errs_raw.std()            # much less noise than the reading


@pytest.mark.parametrize('gain', [0.0, 1.2])
def test_bad_gain_is_refused(gain):
    with pytest.raises(ValueError):
        TemperatureObserver(*_thermal(), gain=gain)
