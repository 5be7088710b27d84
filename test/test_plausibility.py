"""
Plausibility monitor in the safety layer: each check on its own, then a property test.

The property test runs against a true-temperature oracle (the truth plant) with model errors,
noise and random sensor faults.
"""

from fault_rig import FaultRig, SensorFault, truth_config
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scp_ros.config.schema import defaults
from scp_ros.hardware.bridge import SampleProcessor
from scp_ros.safety.layer import ERROR, SafetyLayer

T_MAX = defaults()['safety.T_max']


def closed_loop(config, fault, commands, seconds):
    """
    Run ``commands(t) -> [d1, d2]`` through the safety layer into the faulty rig.

    Returns the rig, the layer, the time of the first fault (None) and the duties sent after it.
    """
    rig = FaultRig(config, fault)
    layer = SafetyLayer(config.values)
    proc = SampleProcessor.from_values(config.values)
    detected, after = None, []
    for _ in range(int(round(seconds * config.values['sample_rate']))):
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        layer.command(list(commands(s.t)), s.t)
        duty = layer.output(s.t)
        if detected is None and any(layer.monitor.faults):
            detected = s.t
        if detected is not None:
            after.append(list(duty))
        rig.apply(duty)
    return rig, layer, detected, np.array(after)


def full(t):
    return (1.0, 1.0)


def test_healthy_rig_under_full_duty_is_capped_not_tripped():
    rig, layer, detected, _ = closed_loop(truth_config(noise=0.25), SensorFault(), full, 60.0)
    assert detected is None
    assert T_MAX - 3.0 < rig.true_max <= T_MAX + 0.5
    assert layer.status()[:2] == (0, 'ok')


def test_frozen_reading_while_heating_is_caught_and_that_bundle_stops():
    rig, layer, detected, after = closed_loop(truth_config(), SensorFault('frozen', 2, 3.0), full,
                                              20.0)
    assert detected is not None and detected - 3.0 < 0.5
    assert rig.true_max <= T_MAX + 0.5
    assert np.all(after[1:, 1] == 0.0) and np.any(after[:, 0] > 0.0)   # the other one works on
    level, message, counters = layer.status()
    assert level == ERROR and 'sensor 2' in message and 'stuck' in message
    assert counters['trip_sensor_2'] == 1 and counters['trip_sensor_1'] == 0


def test_frozen_at_a_hot_state_is_caught_before_the_bundle_overheats():
    # [1, 1] holds both bundles at the cap (~79 degC); then sensor 1 freezes
    rig, layer, detected, _ = closed_loop(truth_config(), SensorFault('frozen', 1, 30.0), full,
                                          40.0)
    assert detected is not None and rig.true_max <= T_MAX + 0.5
    assert 'sensor 1' in layer.status()[1]


def test_half_gain_reading_from_cold_is_caught():
    rig, layer, detected, after = closed_loop(truth_config(), SensorFault('scaled', 2, 0.0, 0.5),
                                              full, 20.0)
    assert detected is not None and rig.true_max <= T_MAX + 0.5
    assert np.all(after[1:] == 0.0)   # same power, different rise: ambiguous, both off
    assert 'disagree' in layer.status()[1]


def test_half_gain_at_a_hot_state_is_caught_at_once():
    _, layer, detected, _ = closed_loop(truth_config(), SensorFault('scaled', 2, 30.0, 0.5), full,
                                        32.0)
    assert detected is not None and detected - 30.0 < 0.2
    assert 'below the lowest' in layer.status()[1]


def test_reading_falling_faster_than_a_bundle_cools_is_caught():
    rig, layer, detected, _ = closed_loop(truth_config(), SensorFault('falling', 1, 30.0, 40.0),
                                          lambda t: (0.0, 0.0) if t < 30.0 else (1.0, 0.0), 33.0)
    assert detected is not None and detected - 30.0 < 0.3
    assert rig.true_max <= T_MAX + 0.5


@pytest.mark.parametrize('corner', [0.8, 1.0, 1.2])
def test_steady_gain_is_identified_from_a_rig_held_hot(corner):
    """
    Identify each bundle's steady gain from a rig held hot by [1, 1] at the cap.

    The energy balance over the held spans gives K = g / lambda to a few %, and the interval
    holds the truth (the truth plant's loss is lambda dT (1 + b dT): K lies in the interval for
    its b).
    """
    scale = {p: corner for p in ('R', 'C_th', 'lambda')}
    config = truth_config(scale, noise=0.25)
    _, layer, detected, _ = closed_loop(config, SensorFault(), full, 40.0)
    assert detected is None
    cfg = layer.monitor.cfg
    K = (1.0 / corner) / (cfg.lam * corner)    # true power / model power = 1 / scale R
    x = config.values['plant.convection_beta'] / cfg.convection_beta   # where the truth's b lies
    for b in layer.monitor.bundles:
        K0_lo, K0_hi, Kb_lo, Kb_hi = b.ident.gain[:4]
        assert K0_hi / K0_lo < 1.05 and Kb_hi / Kb_lo < 1.05
        assert K0_lo + x * (Kb_lo - K0_lo) <= K <= K0_hi + x * (Kb_hi - K0_hi)


def test_falling_reading_at_a_hot_state_is_caught_with_the_identified_gain():
    """
    Catch a reading drifting down at 5 degC/s from a held hot state.

    The cap lets more power through to hold the reading, which the identified gain cannot
    explain (before the identification: 1.52 s, 82.97 degC).
    """
    fault = SensorFault('falling', 2, 25.0, 5.0)
    rig, layer, detected, _ = closed_loop(truth_config(noise=0.25), fault, full, 30.0)
    assert detected is not None and detected - 25.0 < 1.0
    assert rig.true_max <= T_MAX + 1.0
    assert 'below the lowest' in layer.status()[1]


def test_idle_rig_at_ambient_with_a_constant_reading_is_not_stuck():
    layer = SafetyLayer(defaults())
    for k in range(200):
        layer.observe(25.0, 25.0, 0.04 * k, 0.0)
        layer.output(0.04 * k)
    assert layer.monitor.faults == (None, None)


def test_constant_reading_away_from_ambient_is_stuck_even_at_zero_power():
    layer = SafetyLayer(defaults())
    for k in range(50):
        layer.observe(60.0, 25.0 + 0.2 * (k % 2), 0.04 * k, 0.0)
    assert layer.monitor.faults[0] and 'stuck' in layer.monitor.faults[0]
    assert layer.monitor.faults[1] is None


def test_reading_below_the_room_is_a_fault():
    # e.g. bridge.temperature_gain 0.5 on the absolute reading: 12.5 degC at 25 degC
    layer = SafetyLayer(defaults())
    for k in range(5):
        layer.observe(12.5 + 0.1 * (k % 2), 25.0 + 0.1 * (k % 2), 0.04 * k)
    assert layer.monitor.faults[0] and 'below the ambient' in layer.monitor.faults[0]


def test_angle_that_contradicts_the_readings_trips_both():
    """
    An encoder angle that contradicts plausible readings trips both bundles.

    Bundle 2 heats as the thermal model says (its reading is plausible), but the encoder does
    not move the way that temperature difference would move it: one of the two sensors (or the
    mechanics) is wrong, which one is not known.
    """
    v = defaults()
    layer = SafetyLayer(v)
    rng = np.random.default_rng(0)
    C, lam, T_amb = v['safety.C_th'], v['safety.lambda'], v['safety.T_amb']
    dT, duty = 0.0, [0.0, 0.0]
    for k in range(500):
        t = 0.04 * k
        dT += 0.04 * (duty[1] * layer.power_per_duty - lam * dT) / C
        layer.observe(T_amb + rng.normal(0, 0.1), T_amb + dT + rng.normal(0, 0.1), t, 0.0)
        layer.command([0.0, 0.1 if t > 4.0 else 0.0], t)
        duty = list(layer.output(t))
    faults = layer.monitor.faults
    assert faults[0] and faults[0] == faults[1] and 'encoder' in faults[0], faults
    assert np.all(layer.output(20.0) == 0.0)


def test_evidence_names_sensor_and_numbers():
    _, layer, _, _ = closed_loop(truth_config(), SensorFault('stuck', 1, 2.0, 40.0), full, 5.0)
    message = layer.status()[1]
    assert 'sensor 1' in message and '40.00 degC' in message


def test_suspect_reading_is_held_by_the_older_bound():
    """
    A reading that repeats is held by the bound from older readings.

    Bundle 2 heats at full power (readings from the model), then its reading repeats: until
    the stuck check decides, the cap comes from the bound on the true temperature, from readings
    older than the repeat.
    """
    v = defaults()
    layer = SafetyLayer(v)
    C, lam, T_amb = v['safety.C_th'], v['safety.lambda'], v['safety.T_amb']
    dT, duty, k, y = 0.0, [0.0, 0.0], 0, T_amb
    while y < 77.0:
        dT += 0.04 * (duty[1] * layer.power_per_duty - lam * dT) / C
        y = T_amb + dT + 0.1 * (k % 2)
        layer.observe(T_amb + 0.1 * (k % 2), y, 0.04 * k)
        layer.command([0.0, 1.0], 0.04 * k)
        duty = list(layer.output(0.04 * k))
        k += 1
    assert not layer.monitor.suspect(1) and duty[1] == layer.duty_max
    layer.observe(T_amb + 0.1 * (k % 2), y, 0.04 * k)   # the same reading again
    layer.command([0.0, 1.0], 0.04 * k)
    duty = list(layer.output(0.04 * k))
    assert layer.monitor.suspect(1) and not layer.monitor.suspect(0)
    assert layer.monitor.faults == (None, None)
    assert 0.0 < duty[1] == layer.bound_cap(1) < layer.thermal_cap(y, layer.duty_max)
    assert layer.status()[2]['bound_cap_2'] == 1


def test_a_stalled_bridge_is_not_taken_for_a_sensor_fault():
    """
    A stalled bridge is not taken for a sensor fault.

    The node stalls for 0.2 s (less than the sensor timeout) while heating; the device's
    watchdog held zero meanwhile and the queued frames arrive at once: the cooling they show is
    no fault, and the least power of those samples is taken as zero.
    """
    v = defaults()
    layer = SafetyLayer(v)
    C, lam, T_amb, Ts = v['safety.C_th'], v['safety.lambda'], v['safety.T_amb'], 0.04
    rng = np.random.default_rng(1)
    dT, duty = 20.0, [0.0, 0.0]
    stall = range(200, 205)                     # samples taken while the node stood still
    for k in range(400):
        applied = 0.0 if k in stall else duty[0]
        dT += Ts * (applied * layer.power_per_duty - lam * dT) / C
        now = (stall[-1] + 0.5) * Ts if k in stall else k * Ts   # they arrive together, late
        layer.observe(T_amb + dT + rng.normal(0, 0.1), T_amb + rng.normal(0, 0.1), now)
        if k == stall[-1]:
            held = layer.monitor.bundles[0].powers[-len(stall):]
            assert [p[0] for p in held] == [0.0] * len(stall)
        if k not in stall:
            layer.command([0.15, 0.0], now)
            duty = list(layer.output(now))
    assert layer.monitor.faults == (None, None)
    assert layer.monitor.samples == 400   # no restart: the history was kept


def test_monitor_costs_little_per_sample():
    """
    Print the layer's cost per sample on a healthy rig under full duty (plain floats).

    No timed assert: the machine is shared.
    """
    import time
    config = truth_config()
    rig = FaultRig(config)
    layer = SafetyLayer(config.values)
    proc = SampleProcessor.from_values(config.values)
    spent, n = 0.0, 1500
    for _ in range(n):
        s = proc.process(rig.frame())
        t0 = time.perf_counter()
        layer.observe(s.T1, s.T2, s.t, s.theta)
        layer.command([1.0, 1.0], s.t)
        duty = layer.output(s.t)
        spent += time.perf_counter() - t0
        rig.apply(duty)
    print(f'safety layer with plausibility monitor: {1e6 * spent / n:.0f} us per sample')
    assert layer.monitor.faults == (None, None) and len(layer.monitor.bundles[0].anchors) == 25


# -- property test ----------------------------------------------------------------------------

THERMAL = ('R', 'C_th', 'lambda', 'c')


@st.composite
def truths(draw):
    """
    Draw the truth's scale on the model per parameter anywhere in the +-20 % box.

    Bundle 2 lies within 5 % of bundle 1 and inside the box too.
    """
    scale = {p: draw(st.floats(0.8, 1.2)) for p in ('R', 'C_th', 'lambda', 'c', 'k')}
    mismatch = {p: draw(st.floats(max(0.8, 0.95 * scale[p]), min(1.2, 1.05 * scale[p]))) / scale[p]
                for p in THERMAL}
    return scale, mismatch


segment = st.tuples(st.floats(0.3, 12.0),
                    st.one_of(st.just((1.0, 1.0)),
                              st.tuples(st.sampled_from([0.0, 1.0]), st.sampled_from([0.0, 1.0])),
                              st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0))))
DURATION = 60.0


@st.composite
def sensor_faults(draw):
    kind = draw(st.sampled_from(['none', 'stuck', 'frozen', 'scaled', 'lagged', 'falling']))
    bundle = draw(st.sampled_from([1, 2]))
    onset = draw(st.floats(0.0, DURATION))
    if kind == 'stuck':
        value = draw(st.floats(20.0, 85.0))
    elif kind == 'scaled':
        value = draw(st.one_of(st.floats(0.0, 0.5), st.floats(2.0, 3.0)))
    elif kind == 'lagged':
        value = draw(st.floats(2.0, 30.0))
        onset = draw(st.floats(0.0, 3.0))   # from cold (a lag from a hot state: docs/hardware.md)
    elif kind == 'falling':
        # faster than any bundle of the box can cool (~8 degC/s)
        value = draw(st.floats(40.0, 100.0))
    else:
        value = 0.0
    return SensorFault(kind, bundle, onset, value)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(truth=truths(), noise=st.floats(0.1, 0.25), seed=st.integers(0, 1000),
       segments=st.lists(segment, min_size=1, max_size=12), fault=sensor_faults())
def test_no_fault_overheats_a_bundle_and_no_healthy_run_trips(truth, noise, seed, segments, fault):
    config = truth_config(*truth, noise, seed)
    starts = np.cumsum([0.0] + [s[0] for s in segments[:-1]])

    def commands(t):
        return segments[int(np.searchsorted(starts, t, side='right')) - 1][1]

    rig, layer, detected, after = closed_loop(config, fault, commands, DURATION)
    assert rig.true_max <= T_MAX + 0.5, (rig.true_max, layer.status()[1])
    if fault.kind == 'none':
        assert detected is None and not any(layer._cut), layer.status()[1]
    if detected is not None:
        faulty = [i for i, f in enumerate(layer.monitor.faults) if f]
        assert np.all(after[1:, faulty] == 0.0)
