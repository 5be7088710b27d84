"""
The lag check of the plausibility monitor on its own, then in closed loop on the truth plant.

The unit tests drive :class:`~scp_ros.safety.lag_check.LagCheck` with a first-order bundle of
the tolerance box seen through a first-order sensor lag and Gaussian noise; the closed loops run
the whole safety layer on the truth plant with the fault rig's lagging sensor.
"""

import math

from fault_rig import SensorFault
import numpy as np
import pytest
from scp_ros.config.schema import defaults
from scp_ros.safety.lag_check import LagCheck
from scp_ros.safety.monitor_config import MonitorConfig
from scp_ros.safety.thermal_box import ThermalBox
from test_plausibility import closed_loop, corner, T_MAX

CFG = MonitorConfig.from_values(defaults())
BOX = ThermalBox(CFG)
# a bundle's truth/model factor on R, C_th and lambda: the box's hot corner, nominal, cold corner
RIGS = [0.8, 1.0, 1.2]


def run(scale, lag, powers, seconds, onset=None, freeze=None, noise=0.25, seed=0, T0=None,
        cfg=CFG):
    """
    Feed a LagCheck the readings of a bundle at ``scale`` under ``powers(t)`` [model W].

    The sensor lags ``lag`` s (from ``onset`` s on, before that it is exact) and freezes at
    ``freeze`` s. Returns (time of the first evidence or None, the evidence, hottest truth).
    """
    rng = np.random.default_rng(seed)
    check = LagCheck(cfg, ThermalBox(cfg))
    Ts, T_amb = cfg.Ts, cfg.T_amb
    C, lam, g = cfg.C_th * scale, cfg.lam * scale, 1.0 / scale
    T = y = T_amb if T0 is None else T0
    P, hottest = 0.0, T
    for k in range(int(round(seconds / Ts))):
        t = k * Ts
        if k:
            # exact step of C dT' = g P - lam (T - T_amb) over the sample, then the sensor
            a = math.exp(-Ts * lam / C)
            T = T_amb + g * P / lam + (T - T_amb - g * P / lam) * a
            hottest = max(hottest, T)
            lagging = onset is not None and t >= onset
            if freeze is not None and t >= freeze:
                pass
            elif lagging and lag > 0.0:
                y += (1.0 - math.exp(-Ts / lag)) * (T - y)
            else:
                y = T
        text = check.add(t, y + noise * rng.standard_normal(), P, P, P)
        if text is not None:
            return t, text, hottest
        P = powers(t)
    return None, None, hottest


def full_from(t0, P=75.0):
    return lambda t: P if t >= t0 else 0.0


@pytest.mark.parametrize('scale', RIGS)
@pytest.mark.parametrize('lag', [0.0, 0.1, 0.3])
@pytest.mark.parametrize('seed', [0, 1, 2])
def test_healthy_reading_under_steps_and_held_power_gives_no_evidence(scale, lag, seed):
    # from cold, full power at 1 s, off at 9 s, half power at 15 s, full again at 22 s
    def powers(t):
        return 75.0 if 1.0 <= t < 9.0 or t >= 22.0 else 37.5 if t >= 15.0 else 0.0
    found, text, _ = run(scale, lag, powers, 30.0, onset=0.0, seed=seed)
    assert found is None, text


@pytest.mark.parametrize('scale, lag', [(0.8, 0.6), *((s, x) for s in RIGS for x in (1.0, 2.0))])
def test_a_reading_lagging_from_the_start_is_caught_within_the_fit_of_the_first_step(scale, lag):
    # 0.6 s only on the hot corner: on slower rigs such a lag costs less than the margin (before
    # this check, one bundle heated alone from cold in closed loop, the nominal rig reached
    # 79.17 degC with a 0.5 s lag from the start and 80.25 with 0.7 s from 0.5 s on)
    found, text, hottest = run(scale, lag, full_from(0.5), 10.0, onset=0.0)
    assert found is not None and found <= 0.5 + 2.1, (found, text)
    assert 'lags the power step' in text and hottest < 60.0


@pytest.mark.parametrize('scale', RIGS)
@pytest.mark.parametrize('lag', [0.6, 1.0, 2.0])
def test_a_reading_that_starts_to_lag_under_held_power_is_caught_by_its_slope(scale, lag):
    found, text, _ = run(scale, lag, full_from(0.0), 12.0, onset=4.0)
    assert found is not None and 4.0 < found <= 4.0 + 1.3, (found, text)
    assert 'slowed' in text


def test_a_reading_that_freezes_under_held_power_is_caught_by_its_slope():
    found, text, _ = run(1.0, 0.1, full_from(0.0), 12.0, onset=0.0, freeze=3.0)
    assert found is not None and 3.0 < found <= 3.8 and 'froze' in text


@pytest.mark.parametrize('seed', [0, 5])
def test_an_idle_reading_at_100_hz_gives_no_evidence(seed):
    """
    Hold a bundle at the room at zero power for 100 s at 100 Hz, noise at safety.ir_noise.

    The slope test ran on every sample: at 100 Hz its windows shift by a hundredth of their
    evidence per test, which multiplied its false alarms (2 per hour here, 0.05 at 10 Hz; these
    seeds at 68.76 and 95.26 s); every SLOPE_EVERY s it is about 0.1 per hour at either rate.
    """
    cfg = MonitorConfig.from_values({**defaults(), 'sample_rate': 100.0})
    found, text, _ = run(1.0, 0.0, lambda t: 0.0, 100.0, seed=seed, cfg=cfg)
    assert found is None, text


@pytest.mark.parametrize('rate', [10.0, 100.0])
def test_a_freeze_and_a_lag_under_held_power_are_caught_by_the_slope_at_any_rate(rate):
    cfg = MonitorConfig.from_values({**defaults(), 'sample_rate': rate})
    found, text, _ = run(1.0, 0.1, full_from(0.0), 12.0, onset=0.0, freeze=3.0, cfg=cfg)
    assert found is not None and 3.0 < found <= 3.8 and 'froze' in text
    found, text, _ = run(1.0, 1.0, full_from(0.0), 12.0, onset=4.0, cfg=cfg)
    assert found is not None and 4.0 < found <= 4.0 + 1.3, (found, text)


def test_a_step_cut_short_by_a_zero_sample_is_still_fitted():
    # the layer's bound cap zeroes single samples while a reading looks suspect: the energy let
    # through, not a held power, is what the step is fitted with
    def powers(t):
        return 0.0 if t < 0.5 or 1.0 <= t < 1.04 or 1.6 <= t < 1.64 else 75.0
    found, text, _ = run(0.8, 1.0, powers, 6.0, onset=0.0)
    assert found is not None and 'lags the power step' in text


def test_a_healthy_reading_cooling_at_zero_power_from_hot_gives_no_evidence():
    found, text, _ = run(0.8, 0.3, lambda t: 0.0, 30.0, onset=0.0, T0=79.0)
    assert found is None, text


@pytest.mark.parametrize('lag', [1.0, 2.0])
@pytest.mark.parametrize('scale', [0.8, 1.0])
@pytest.mark.parametrize('onset', [0.0, 0.5])
def test_one_bundle_heated_alone_from_cold_with_a_lagging_reading_stays_below_the_limit(
        lag, scale, onset):
    """
    Catch a 1-2 s lag with one bundle heated alone from cold, before the bundle overheats.

    Before the lag check, with the fault from the start, the hot corner reached 84.96 and
    94.24 degC (caught at 6.4 and 6.9 s, by the envelope at the cap), the nominal rig 81.57
    degC with a 1 s lag (not caught); from 0.5 s on, 85.59 / 86.14 and 81.80 degC.
    """
    fault = SensorFault('lagged', 2, onset, lag)
    rig, layer, detected, after = closed_loop(corner(scale), fault, lambda t: (0.0, 1.0), 15.0)
    assert detected is not None and detected <= 2.1
    assert rig.true_max <= T_MAX + 0.5
    assert 'sensor 2' in layer.status()[1] and np.all(after[1:, 1] == 0.0)


@pytest.mark.parametrize('rate', [3.0, 5.0])
def test_a_slow_downward_drift_under_full_power_from_cold_is_caught_by_the_slope(rate):
    """
    Catch a 3-5 degC/s drift down from 1 s into full duty, one bundle of a hot-corner rig.

    Before the slope check such a reading looked like a slower rig of the box until the bundle
    settled: 106.9 and 115.1 degC true, caught after 10-11 s.
    """
    fault = SensorFault('falling', 2, 1.0, rate)
    rig, layer, detected, _ = closed_loop(corner(0.8), fault, lambda t: (0.0, 1.0), 15.0)
    assert detected is not None and detected <= 1.0 + 0.6
    assert rig.true_max <= T_MAX + 0.5 and 'slowed' in layer.status()[1]
