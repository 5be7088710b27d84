"""Safety layer: rogue commands on the simulated rig, timeouts, cut-off hysteresis, bad input."""
import math

import numpy as np
import pytest

from scp_ros.config.loader import load_config
from scp_ros.config.schema import defaults
from scp_ros.config.spec import ParamError
from scp_ros.layouts import DeviceSample, GroundTruth
from scp_ros.safety.layer import ERROR, OK, SafetyLayer, WARN
from scp_ros.sim.rig import SimulatedRig


def values(**changes):
    """
    Return the defaults with the plausibility monitor off (and ``changes``, '__' for '.').

    These tests feed synthetic readings to test the other protections (the monitor has its own
    tests in test_plausibility.py).
    """
    v = defaults()
    v['safety.plausibility_check'] = False
    v.update({k.replace('__', '.'): x for k, x in changes.items()})
    return v


MONITOR_OFF = 'plausibility monitor off (safety.plausibility_check): readings trusted as they are'


def rogue_run(config, seconds=120.0, duty=(1.0, 1.0)):
    """Rogue command at every sample through the truth plant + IR lag/noise; true max degC."""
    rig = SimulatedRig(config)
    layer = SafetyLayer(config.values)
    true_max = -math.inf
    n = int(round(seconds * config.values['sample_rate']))
    for _ in range(n):
        frame = DeviceSample.from_array(rig.frame())
        layer.observe(frame.ir_1, frame.ir_2, frame.t)
        layer.command(list(duty), frame.t)
        rig.apply(layer.output(frame.t))
        truth = GroundTruth.from_array(rig.ground_truth())
        true_max = max(true_max, truth.T1, truth.T2)
    return true_max, layer


@pytest.mark.parametrize('overrides', [
    {'plant.seed': 0},
    {'plant.seed': 1},
    # a supply strong enough that duty 1 is allowed: 265 W, 34 degC/s, IR lag worth 3 degC
    {'plant.seed': 3, 'model.P_max': 265.0, 'safety.P_max': 265.0},
])
@pytest.mark.slow
def test_rogue_full_duty_never_overheats_true_bundle(overrides):
    config = load_config(overrides=overrides)
    T_max = config.values['model.T_max']
    true_max, layer = rogue_run(config)
    assert true_max <= T_max + 0.5
    assert true_max > T_max - 3.0  # the layer let the bundles work, not merely switched off
    level, _, counters = layer.status()
    assert level == OK
    assert counters['thermal_cap_1'] > 0 and counters['thermal_cap_2'] > 0


def test_zero_heating_before_first_command_and_first_temperatures():
    layer = SafetyLayer(values())
    assert np.all(layer.output(0.0) == 0.0)
    layer.command([0.1, 0.1], 0.0)
    assert np.all(layer.output(0.0) == 0.0)
    assert layer.status()[0] == WARN and 'waiting' in layer.status()[1]
    layer.observe(30.0, 30.0, 0.0)
    assert np.allclose(layer.output(0.0), [0.1, 0.1])
    assert layer.status()[:2] == (WARN, MONITOR_OFF)


def test_temperatures_without_command_give_zero():
    layer = SafetyLayer(values())
    layer.observe(30.0, 30.0, 0.0)
    assert np.all(layer.output(0.0) == 0.0)


def test_command_timeout_zero_within_timeout_plus_one_sample():
    v = values()
    layer = SafetyLayer(v)
    Ts = 1.0 / v['sample_rate']
    timeout = v['safety.command_timeout']
    t_last_command = 2.0
    first_zero = None
    for k in range(200):
        t = k * Ts
        layer.observe(40.0, 40.0, t)
        if t <= t_last_command + 1e-9:
            layer.command([0.2, 0.1], t)
        d = layer.output(t)
        if t < t_last_command:
            assert np.allclose(d, [0.2, 0.1])
        if first_zero is None and t > t_last_command and np.all(d == 0.0):
            first_zero = t
        if first_zero is not None:
            assert np.all(d == 0.0)
    assert first_zero is not None and first_zero <= t_last_command + timeout + Ts
    level, message, counters = layer.status()
    assert level == WARN and 'command timeout' in message
    assert counters['trip_command_timeout'] == 1
    # a fresh command heats again
    layer.command([0.05, 0.05], 200 * Ts)
    assert np.allclose(layer.output(200 * Ts), [0.05, 0.05])


def test_sensor_timeout_zero_and_counted():
    v = values()
    layer = SafetyLayer(v)
    layer.observe(40.0, 40.0, 0.0)
    for k in range(50):
        t = 0.04 * k
        layer.command([0.2, 0.2], t)
        d = layer.output(t)
        if t > v['safety.sensor_timeout'] + 1e-9:
            assert np.all(d == 0.0)
    level, message, counters = layer.status()
    assert level == ERROR and 'sensor timeout' in message
    assert counters['trip_sensor_timeout'] == 1


def test_cutoff_latches_per_bundle_until_reset_below_T_reset():
    """
    A bundle's readings above the cut-off latch its trip, and both bundles go off.

    Both, as the device's own trip does: the hot reading may be the other bundle's (sensors
    swapped at bring-up, where only the hotter bundle's cap took the cooler one's reading).
    """
    layer = SafetyLayer(values())
    t = 0.0

    def step(T1, T2):
        nonlocal t
        t += 0.04
        layer.observe(T1, T2, t)
        layer.command([0.01, 0.01], t)
        return layer.output(t)

    assert np.allclose(step(60.0, 60.0), [0.01, 0.01])
    step(80.6, 60.0)   # one hot reading: the mean of the last three is still below the cut-off
    step(80.6, 60.0)
    d = step(80.6, 60.0)
    assert d[0] == 0.0 and d[1] == 0.0
    assert layer.status()[0] == ERROR and 'bundle 1 cut off: both off' in layer.status()[1]
    for T in (75.0, 69.0, 40.0):  # latched: cooling alone does not release it
        assert np.all(step(T, 60.0) == 0.0)
    ok, text = layer.reset(t)
    assert ok and 'bundle 1 cut off' in text
    assert np.allclose(step(40.0, 60.0), [0.01, 0.01])
    assert layer.status()[2]['trip_cutoff_1'] == 1 and layer.status()[2]['trip_cutoff_2'] == 0
    assert any('cut-off' in w for w in layer.pop_warnings())


def test_reset_is_refused_while_the_bundle_is_still_hot():
    layer = SafetyLayer(values())
    for k in range(3):
        layer.observe(81.0, 50.0, 0.04 * k)
    ok, text = layer.reset(0.12)
    assert not ok and 'bundle 1 reads 81.00 degC' in text and 'safety.T_reset' in text
    assert layer.status()[2]['resets_refused'] == 1
    assert layer.reset(0.2) == (False, text)
    for k in range(3):   # bundle 2 is hot but has no trip: it does not hold the reset back
        layer.observe(60.0, 75.0, 0.16 + 0.04 * k)
    assert layer.reset(0.3)[0]
    assert layer.reset(0.34) == (True, 'nothing to reset')


def test_reset_is_refused_while_a_reading_is_still_stuck():
    layer = SafetyLayer(defaults())
    for k in range(20):
        layer.observe(50.0, 25.0 + 0.1 * (k % 2), 0.04 * k)
    assert layer.monitor.faults[0] and 'stuck' in layer.monitor.faults[0]
    ok, text = layer.reset(1.0)
    assert not ok and 'sensor 1 still reads 50.00 degC unchanged' in text
    for k in range(20, 30):
        layer.observe(50.0 - 0.5 * (k - 19), 25.0 + 0.1 * (k % 2), 0.04 * k)   # moving again
    ok, text = layer.reset(1.3)
    assert ok and 'stuck' in text
    assert layer.monitor.faults == (None, None)


def test_disarmed_layer_sends_zero_and_says_so():
    layer = SafetyLayer(values(), armed=False)
    layer.observe(30.0, 30.0, 0.0)
    layer.command([0.1, 0.1], 0.0)
    assert np.all(layer.output(0.0) == 0.0)
    assert layer.status()[0] == WARN and 'disarmed' in layer.status()[1]
    assert layer.arm(True, 0.0) == 'armed: heating allowed'
    assert np.allclose(layer.output(0.0), [0.1, 0.1])
    assert 'already' in layer.arm(True, 0.0)
    layer.arm(False, 0.04)
    assert np.all(layer.output(0.04) == 0.0)


def test_two_commanders_mean_zero_heating_until_one_is_left():
    layer = SafetyLayer(values())
    layer.observe(30.0, 30.0, 0.0)
    layer.command([0.1, 0.1], 0.0)
    layer.set_commanders(2, 0.0)
    assert np.all(layer.output(0.0) == 0.0)
    level, message, counters = layer.status()
    assert level == ERROR and '2 publishers on pwm_cmd' in message
    layer.set_commanders(3, 0.02)
    assert np.all(layer.output(0.02) == 0.0) and '3 publishers' in layer.status()[1]
    layer.set_commanders(1, 0.04)
    layer.command([0.1, 0.1], 0.04)
    assert np.allclose(layer.output(0.04), [0.1, 0.1])
    assert layer.status()[2]['trip_commanders'] == 1


@pytest.mark.parametrize('bad, counter', [
    ([math.nan, 0.1], 'dropped_nonfinite'),
    ([0.1, math.inf], 'dropped_nonfinite'),
    ([0.1], 'dropped_wrong_size'),
    ([], 'dropped_wrong_size'),
    ([0.1, 0.1, 0.1], 'dropped_wrong_size'),
    ('ab', 'dropped_wrong_size'),
    (None, 'dropped_wrong_size'),
])
def test_malformed_commands_dropped_and_counted(bad, counter):
    layer = SafetyLayer(values())
    layer.observe(30.0, 30.0, 0.0)
    layer.command([0.1, 0.2], 0.0)
    error = layer.command(bad, 0.1)
    assert isinstance(error, str) and 'dropped' in error
    assert layer.status()[2][counter] == 1
    assert np.allclose(layer.output(0.1), [0.1, 0.2])  # the last valid command stands
    # a dropped command does not keep the command watchdog alive
    for k in range(20):
        layer.command(bad, 0.1 + 0.04 * k)
        layer.observe(30.0, 30.0, 0.1 + 0.04 * k)
    assert np.all(layer.output(0.1 + 0.04 * 19) == 0.0)
    assert layer.status()[2][counter] == 21


def test_clamp_warns_throttled():
    v = values()
    layer = SafetyLayer(v)
    duty_max = v['model.P_max'] * v['model.R'] / v['model.V_supply'] ** 2
    assert layer.duty_max == pytest.approx(duty_max)
    for k in range(25):
        layer.observe(30.0, 30.0, 0.04 * k)
        assert layer.command([-0.5, 2.0], 0.04 * k) is None
    assert np.allclose(layer.output(0.96), [0.0, duty_max])
    warnings = layer.pop_warnings()
    assert len(warnings) == 1 and 'clamped' in warnings[0]
    assert layer.status()[2]['clamped'] == 25
    layer.command([-0.5, 2.0], 2.5)
    assert 'suppressed' in layer.pop_warnings()[0]
    assert layer.pop_warnings() == []


def test_each_message_has_its_level_a_trip_is_an_error():
    """A clamped command warns, what gives zero heating is an error, the operator's acts not."""
    layer = SafetyLayer(values())
    layer.observe(30.0, 30.0, 0.0)
    layer.command([0.0, 2.0], 0.0)
    layer.observe(30.0, math.nan, 0.04)
    layer.arm(False, 0.08)
    levels = {text.split(' ')[0]: level for level, text in layer.pop_messages()}
    assert levels == {'pwm_cmd': WARN, 'temperature': ERROR, 'disarmed:': OK}, levels
    layer = SafetyLayer(values(safety__plausibility_check=True))
    for k in range(200):                   # a frozen reading while heating: a latched trip
        layer.observe(40.0, 30.0 + 0.1 * (k % 2), 0.04 * k)
        layer.command([0.2, 0.0], 0.04 * k)
        layer.output(0.04 * k)
    trips = [(level, text) for level, text in layer.pop_messages() if 'until ~/reset' in text]
    assert trips and all(level == ERROR for level, _ in trips), trips


def test_duty_max_parameter_tightens_the_model_bound():
    layer = SafetyLayer(values(safety__duty_max=0.1))
    assert layer.duty_max == 0.1


def test_thermal_cap_is_exact_for_the_model_and_eq10_is_more_conservative():
    v = values(safety__sensor_lag_max=0.0, safety__sensor_lag=0.0)
    layer = SafetyLayer(v)
    Ts = 1.0 / v['sample_rate']
    C, lam, T_amb = v['model.C_th'], v['model.lambda'], v['model.T_amb']
    T_lim = v['model.T_max'] - v['safety.thermal_margin']
    a = math.exp(-lam * Ts / C)
    for T in (T_lim - 0.1, T_lim - 0.02):
        d = layer.thermal_cap(0, T)
        assert 0.0 < d < layer.duty_max
        P = d * layer.power_per_duty
        dT_next = a * (T - T_amb) + (1.0 - a) * P / lam
        assert dT_next + T_amb == pytest.approx(T_lim, abs=1e-9)
        P_eq10 = C * (T_lim - T) / Ts + lam * (T - T_amb)
        assert P_eq10 <= P
    assert layer.thermal_cap(0, T_lim + 0.5) == 0.0  # above the limit: no heating, never negative


@pytest.mark.parametrize('bad', [math.nan, math.inf, -273.15, 4.9])
def test_untrusted_temperature_gives_zero_heating(bad):
    layer = SafetyLayer(values())
    layer.command([0.1, 0.1], 0.0)
    layer.observe(30.0, bad, 0.0)  # a dead sensor must not look like a cold bundle
    assert np.all(layer.output(0.0) == 0.0)
    level, message, counters = layer.status()
    assert level == ERROR and 'not trusted' in message and counters['bad_temperature'] == 1
    assert any('sensor fault' in w for w in layer.pop_warnings())
    layer.observe(30.0, 30.0, 0.04)
    assert np.allclose(layer.output(0.04), [0.1, 0.1])


def test_bad_threshold_relation_names_the_parameter():
    with pytest.raises(ParamError, match='safety.T_reset'):
        SafetyLayer(values(safety__T_reset=90.0))


def test_params_file_carries_the_safety_section():
    config = load_config()
    v = config.values
    assert v['safety.T_cutoff'] <= v['safety.T_max'] == v['model.T_max']
    assert {k for k in defaults() if k.startswith('safety.')} <= set(v)
    assert ((v['safety.R'], v['safety.V_supply'], v['safety.P_max'])
            == (v['model.R'], v['model.V_supply'], v['model.P_max']))


@pytest.mark.parametrize('changes, named', [
    ({'model.R': 34.0}, "'model.R'"),
    ({'model.P_max': 1e5}, "'model.P_max'"),
    ({'model.V_supply': 10.0}, "'model.V_supply'"),
    ({'model.lambda': 0.03}, "'model.lambda'"),
    ({'model.T_max': 150.0}, "'model.T_max'"),
    ({'model.T_amb': 40.0}, "'model.T_amb'"),
    ({'safety.T_cutoff': 85.0}, "'safety.T_cutoff'"),
    ({'safety.sensor_lag': 0.5}, "'safety.sensor_lag'"),
])
def test_model_and_safety_sections_are_cross_checked(write_params, changes, named):
    with pytest.raises(ParamError, match=named):
        load_config(write_params(changes))


def test_limits_come_from_the_safety_section_not_the_model():
    v = values(model__R=3.6)    # within the cross-check tolerance: the safety layer ignores it
    layer = SafetyLayer(v)
    assert layer.duty_max == pytest.approx(75.0 * 3.4 / 900.0)
    assert layer.T_limit == v['safety.T_max'] - v['safety.thermal_margin']
    tight = SafetyLayer(values(safety__P_max=50.0, model__P_max=50.0))
    assert tight.duty_max == pytest.approx(50.0 * 3.4 / 900.0)
