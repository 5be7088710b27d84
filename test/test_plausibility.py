"""
Plausibility monitor in the safety layer: each check on its own, then a property test.

The property test runs against a true-temperature oracle (the truth plant) with model errors,
noise and random sensor faults.
"""

from dataclasses import replace
import math

from fault_rig import FaultRig, SensorFault, truth_config
from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scp_ros.config.loader import load_config
from scp_ros.config.schema import defaults
from scp_ros.hardware.bridge import SampleProcessor
from scp_ros.safety import plausibility, thermal_box
from scp_ros.safety.energy_ledger import EnergyLedger, span, span_rows
from scp_ros.safety.gain_identifier import GainIdentifier
from scp_ros.safety.identified_envelope import IdentifiedEnvelope
from scp_ros.safety.layer import ERROR, SafetyLayer
from scp_ros.safety.monitor_config import MonitorConfig
from scp_ros.safety.thermal_box import ThermalBox
from tick_rig import run_ticks

T_MAX = defaults()['safety.T_max']


def closed_loop(config, fault, commands, seconds, reset_every=None):
    """
    Run ``commands(t) -> [d1, d2]`` through the safety layer into the faulty rig.

    ``reset_every`` [s]: an operator tries ``reset`` this often while a trip is latched.
    Returns the rig, the layer, the time of the first fault (None) and the duties sent after it.
    """
    rig = FaultRig(config, fault)
    layer = SafetyLayer(config.values)
    proc = SampleProcessor.from_values(config.values)
    detected, after = None, []
    tried = -np.inf
    for _ in range(int(round(seconds * config.values['sample_rate']))):
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        if reset_every is not None and layer.latched() and s.t - tried >= reset_every:
            tried = s.t
            layer.reset(s.t)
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
    assert level == ERROR and 'sensor 2' in message and ('stuck' in message or 'froze' in message)
    assert counters['trip_sensor_2'] == 1 and counters['trip_sensor_1'] == 0


def test_frozen_at_a_hot_state_is_caught_before_the_bundle_overheats():
    # [1, 1] holds both bundles at the cap (~79 degC); then sensor 1 freezes
    rig, layer, detected, _ = closed_loop(truth_config(), SensorFault('frozen', 1, 30.0), full,
                                          40.0)
    assert detected is not None and rig.true_max <= T_MAX + 0.5
    assert 'sensor 1' in layer.status()[1]


def test_noisy_freeze_at_a_hot_state_is_caught_by_the_identification_it_refutes():
    """
    A reading frozen at the cap that keeps its noise is caught; the bundle stops within ~1 degC.

    It passes the envelope (a held bundle) and the stuck check; before, the ceiling renewed
    from the frozen readings let the true bundle reach 82.2 degC in 95 s (83.4 in 125 s),
    uncaught. Now the identification finds no rig that fits the energy let through (here 18 s
    after the onset, the true bundle 0.9 degC above T_max: a ceiling held to T_max from older
    anchors would stop it below, but costs angle_steps 0.08 -> 0.57 deg of angle error).
    """
    rig, layer, detected, after = closed_loop(truth_config(noise=0.25),
                                              SensorFault('frozen', 2, 30.0, 0.25), full, 70.0)
    assert detected is not None and detected - 30.0 <= 30.0, detected
    assert rig.true_max <= T_MAX + 1.0, rig.true_max
    assert 'sensor 2' in layer.status()[1] and 'fits no rig' in layer.status()[1]
    assert np.all(after[1:, 1] == 0.0)


def test_an_identification_that_no_vertex_fits_any_more_is_refuted():
    """A checkpoint that leaves no vertex keeps the old gain and refutes the identification."""
    cfg = MonitorConfig.from_values(defaults())
    ident = GainIdentifier(cfg, ThermalBox(cfg))
    n, K = len(ident.a), 1.0 / cfg.lam
    ident._take(np.tile([0.95 * K, 1.05 * K], (n, 1)))
    first = ident.gain.copy()
    assert not ident.refuted
    ident._take(np.tile([0.8 * K, 0.9 * K], (n, 1)))      # a held reading under more power
    np.testing.assert_array_equal(ident.gain, first)
    assert ident.refuted
    ident.reset()
    assert not ident.refuted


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


@pytest.mark.slow
@pytest.mark.parametrize('corner', [0.8, 1.0, 1.2])
def test_steady_gain_is_identified_from_a_rig_held_hot(corner):
    """
    Identify each bundle's steady gain from a rig held hot by [1, 1] at the cap.

    The energy balance over the held spans gives K = g / lambda to a few %, and the interval
    holds the truth (the truth plant's loss is lambda dT (1 + b dT) in the room the layer
    assumes: K lies in the intervals of the vertices with no ambient error, for its b).
    """
    scale = {p: corner for p in ('R', 'C_th', 'lambda')}
    config = truth_config(scale, noise=0.25)
    _, layer, detected, _ = closed_loop(config, SensorFault(), full, 40.0)
    assert detected is None
    cfg = layer.monitor.cfg
    K = (1.0 / corner) / (cfg.lam * corner)    # true power / model power = 1 / scale R
    x = config.values['plant.convection_beta'] / cfg.convection_beta   # where the truth's b lies
    for b in layer.monitor.bundles:
        (K0_lo, K0_hi), (Kb_lo, Kb_hi) = b.ident.gain[b.ident.a == 0.0]
        assert K0_hi / K0_lo < 1.05 and Kb_hi / Kb_lo < 1.05
        assert K0_lo + x * (Kb_lo - K0_lo) <= K <= K0_hi + x * (Kb_hi - K0_hi)


CORNERS = [0.8, 1.0, 1.2]   # truth/model factor on R, C_th and lambda: hot corner, nominal, cold


def corner(scale, noise=0.25, **overrides):
    """Return the config of a truth rig with R, C_th and lambda at ``scale`` x the model."""
    over = {'plant.ir.noise_sigma_c': noise, **overrides}
    over.update({f'plant.scale.{p}': scale for p in ('R', 'C_th', 'lambda')})
    return load_config(overrides=over)


@pytest.mark.slow
@pytest.mark.parametrize('scale', CORNERS)
@pytest.mark.parametrize('rate', [1.0, 5.0])
def test_falling_reading_at_a_hot_state_is_caught_with_the_identified_gain(scale, rate):
    """
    Catch a reading drifting down at 1 or 5 degC/s from a held hot state, bundle kept cool.

    The cap would let more power through to hold the reading, which the identified gain cannot
    explain: the ceiling from the readings before the onset holds the power the identified
    bundle can take, the reading falls under it and leaves the identified envelope (before: 5
    degC/s caught in 0.88 s at 80.71 degC nominal, 1.48 s at 86.09 on the hot corner; 1 degC/s
    not caught, 93.4 degC).
    """
    fault = SensorFault('falling', 2, 25.0, rate)
    rig, layer, detected, _ = closed_loop(corner(scale), fault, full, 35.0)
    assert detected is not None and detected - 25.0 < 4.0
    assert rig.true_max <= T_MAX + 0.5
    # under the held ceiling's power the lag check's slope may see it first (5 degC/s, nominal)
    message = layer.status()[1]
    assert 'below the lowest' in message or 'drifts or froze' in message, message


@pytest.mark.slow
@pytest.mark.parametrize('scale', CORNERS)
@pytest.mark.parametrize('lag', [3.0, 10.0])
def test_lagging_reading_at_a_hot_state_keeps_the_bundle_below_the_limit(scale, lag):
    """
    Hold the true bundle at or below T_max + 0.5 when its reading starts lagging 3-10 s.

    The lagging reading would make the cap overshoot the hold (before: 80.16 degC nominal,
    81.44 on the hot corner); the ceiling from the identified gain holds the power at what the
    bundle can take from the readings before the onset, or the identified envelope catches it.
    """
    fault = SensorFault('lagged', 2, 25.0, lag)
    rig, layer, detected, _ = closed_loop(corner(scale), fault, full, 45.0)
    assert rig.true_max <= T_MAX + 0.5
    if scale <= 1.0:   # where the cap overshot before: caught, or held by the ceiling
        assert detected is not None or layer.status()[2]['ceiling_cap_2'] > 0


@pytest.mark.parametrize('scale', CORNERS)
def test_heating_coefficient_is_identified_from_the_first_seconds(scale):
    """
    Identify h = g / C_th from a cold start: the interval holds the truth, far inside the box.

    The box allows 0.69-1.56 x the model's h; two seconds of full duty from cold narrow it (the
    end the ambient error allows least: the fast rigs' lower end).
    """
    config = corner(scale)
    _, layer, detected, _ = closed_loop(config, SensorFault(), lambda t: (0.0, 1.0), 2.5)
    assert detected is None
    cfg, box = layer.monitor.cfg, layer.monitor.box
    h = (1.0 / scale) / (cfg.C_th * scale)    # true power / model power = 1 / scale R
    h_lo, h_hi = layer.monitor.bundles[1].heat.heat
    print(f'h {h:.4f} in [{h_lo:.4f}, {h_hi:.4f}], box [{box.g_lo / box.C_hi:.4f}, '
          f'{box.g_hi / box.C_lo:.4f}]')
    assert h_lo <= h <= h_hi
    assert 1.2 * h_hi / h_lo < (box.g_hi / box.C_lo) / (box.g_lo / box.C_hi)


@pytest.mark.parametrize('lag', [3.0, 10.0])
def test_lagging_reading_from_cold_on_one_bundle_is_caught_on_the_hot_corner(lag):
    """
    Catch a reading that starts lagging 2 s into full duty on one bundle of a hot-corner rig.

    The fastest rig of the box with a lagging reading looks like a slow one; the heating
    coefficient from the first two seconds rules the slow ones out (before: a 3 s lag caught
    after 5.2 s with the true bundle at 101.3 degC).
    """
    fault = SensorFault('lagged', 2, 2.0, lag)
    rig, layer, detected, _ = closed_loop(corner(0.8), fault, lambda t: (0.0, 1.0), 12.0)
    assert detected is not None and rig.true_max <= T_MAX + 0.5
    assert 'sensor 2' in layer.status()[1]


@pytest.mark.slow
@pytest.mark.parametrize('scale', CORNERS)
@pytest.mark.parametrize('pattern', ['switched', 'full'])
def test_healthy_sensor_at_the_slowest_lag_is_capped_and_does_not_trip(scale, pattern):
    """
    Run a rig with a 0.3 s IR lag (safety.sensor_lag_max) under [1, 1], steady or switched off.

    Right after the power is cut the truth still leads the lagging reading by the lag times the
    rate it had: the anchor's lead is taken at the powers averaged over the lag, not at the
    sample's own (before: every such run tripped within 2.3 s, 'above the highest'). The thermal
    cap adds that lead for the slowest healthy lag at the highest rate the rig can have (before:
    the nominal lag at the nominal rate: 81.5-81.6 degC on the hot corner).
    """
    config = corner(scale, **{'plant.ir.lag_s': 0.3})
    commands = full if pattern == 'full' else (
        lambda t: (1.0, 1.0) if int(t / 1.5) % 2 == 0 else (0.0, 0.0))
    rig, layer, detected, _ = closed_loop(config, SensorFault(), commands, 40.0)
    assert detected is None, layer.status()[1]
    assert rig.true_max <= T_MAX + 0.5
    if pattern == 'full':
        assert rig.true_max > T_MAX - 3.0    # capped, not shut down


def sent_under_full_duty(config, before=None, after=None, samples=500):
    """
    Return the duties sent and the hottest true bundle under [1, 1], one output per sample.

    ``before(layer, t)`` runs after the reading and before the command, ``after(layer, t)``
    after the output (the bridge's other outputs on the wall clock).
    """
    rig, layer = FaultRig(config), SafetyLayer(config.values)
    proc = SampleProcessor.from_values(config.values)
    duties = []
    for _ in range(samples):
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        if before is not None:
            before(layer, s.t)
        layer.command([1.0, 1.0], s.t)
        duties.append(layer.output(s.t))
        if after is not None:
            after(layer, s.t)
        rig.apply(duties[-1])
    return np.array(duties), rig.true_max


def test_the_caps_lead_follows_time_not_the_number_of_outputs():
    """
    Compute the output three times per sample, as the bridge does on the wall clock.

    The node computes an output per device frame, per pwm_cmd and per watchdog tick; the lead of
    the truth over a lagging reading is the power low-passed over time, so the duties sent stay
    those of one output per sample (before: the filter stepped per call, ran ~2.4x too fast and
    a hot-corner rig with a 0.3 s lag reached 80.2-80.3 degC under [1, 1]).
    """
    config = corner(0.8, **{'plant.ir.lag_s': 0.3})
    once, _ = sent_under_full_duty(config)
    thrice, hottest = sent_under_full_duty(
        config, before=lambda layer, t: (layer.output(t), layer.output(t)))
    assert np.array_equal(once, thrice)
    assert hottest <= T_MAX


def test_a_look_at_the_output_changes_nothing_the_layer_counts_on():
    """
    Look at the output between samples (the bridge's watchdog, which sends only on a change).

    The device holds what was last sent, so the layer must go on counting on that: the
    committed outputs are the same with or without the looks in between.
    """
    config = corner(0.8, **{'plant.ir.lag_s': 0.3})
    plain, _ = sent_under_full_duty(config)
    looked, _ = sent_under_full_duty(
        config, after=lambda layer, t: layer.output(t + 0.02, commit=False))
    assert np.array_equal(plain, looked)


@pytest.mark.parametrize('phase, seed', [(0.93, 1), (0.93, 4), (0.93, 5), (0.93, 3),
                                         (0.3, 3), (0.68, 3), (0.78, 3)])
def test_the_bridges_timing_trips_no_healthy_rig_at_any_phase_of_the_commander(phase, seed):
    """
    Command [1, 1] at the sample rate on the hot corner, sent as the bridge sends (OutputTiming).

    At 0.93 Ts after each tick of a rig that takes duties at its tick, an output sent at once
    reached the device before or after its next tick at random, so the time average the layer
    counts was up to ~1 % off the energy the rig took over 15 s: the identified gain came out
    wrong and the healthy bundle tripped the identified envelope (before 2026-12-24: in 13 of 16
    such runs of 30 s, seeds 1, 4 and 5 among them; on the wall clock about 1 graph test in 20).
    The bridge holds such an output until the next frame. Tried and not kept, each tripping this
    healthy rig: answering every frame as well (two different outputs in each sample at the
    thermal cap, of which a ticking rig takes only the later: at 0.68 in 4 of 4 runs), and
    holding at the edge without the hysteresis (a commander jittering around the edge's start,
    0.74-0.8, held every other time: 5 of 16 runs).
    """
    config = corner(0.8, **{'plant.ir.lag_s': 0.3})
    rig, layer, trips = run_ticks(config, phase, 30.0, seed=seed, bridge=True)
    assert trips == []
    assert rig.true_max <= T_MAX
    assert all(b.env.gain is not None for b in layer.monitor.bundles)


@pytest.mark.parametrize('period', [0.1, 0.24])
def test_a_slow_commander_is_capped_on_every_sample(period):
    """
    Command [1, 1] every ``period`` s (within safety.command_timeout) on the hot corner.

    The cap holds a bundle for one sample: the bridge answers each frame that brought no
    command (before: the capped duty was held until the next command; at 0.24 s the true bundle
    reached 81.2 degC in this loop, limit 80.5).
    """
    config = corner(0.8, **{'plant.ir.lag_s': 0.3})
    rig, layer, trips = run_ticks(config, 0.5, 30.0, seed=0, bridge=True, period=period)
    assert trips == []
    assert rig.true_max <= T_MAX


def test_the_sample_edge_is_the_last_and_first_part_of_a_sample_period():
    """The edge spans safety.output_edge of Ts on each side of the next expected reading."""
    layer = SafetyLayer(defaults())
    Ts = layer.Ts
    assert layer.edge == pytest.approx(0.2 * Ts)
    assert not layer.at_sample_edge(0.0)        # no reading yet: nothing expected
    layer.observe(30.0, 30.0, 1.0)
    inside = [1.0 + Ts - layer.edge, 1.0 + Ts, 1.0 + Ts + 0.99 * layer.edge]
    outside = [1.0, 1.0 + 0.5 * Ts, 1.0 + Ts - 1.01 * layer.edge, 1.0 + Ts + layer.edge]
    assert [layer.at_sample_edge(t) for t in inside] == [True] * 3
    assert [layer.at_sample_edge(t) for t in outside] == [False] * 4
    assert layer.at_sample_edge(1.0 + Ts - 1.5 * layer.edge, lead=2.0)   # holding: further back
    assert not layer.at_sample_edge(1.0 + Ts - 2.01 * layer.edge, lead=2.0)
    off = SafetyLayer({**defaults(), 'safety.output_edge': 0.0})
    off.observe(30.0, 30.0, 1.0)
    assert not off.at_sample_edge(1.0 + Ts)


@pytest.mark.slow
@pytest.mark.parametrize('offset', [4.5, -4.5])
def test_ambient_off_by_less_than_its_tolerance_does_not_trip(offset):
    """
    A cold-corner rig at full duty with safety.T_amb off by 4.5 degC (tolerance 5) runs on.

    Its bundle heats slower than the box allows from the wrong room (it cools more than
    lambda dT, from the true room): the box propagates the ambient error (before: a trip after
    4.6 s, 'below the lowest').
    """
    config = corner(1.2, **{'safety.T_amb': 25.0 + offset})
    rig, layer, detected, _ = closed_loop(config, SensorFault(), full, 60.0)
    assert detected is None, layer.status()[1]
    assert T_MAX - 3.0 < rig.true_max <= T_MAX + 0.5


@pytest.mark.slow
def test_an_idle_bundle_at_the_room_does_not_trip_the_slope_test_at_100_hz():
    """
    Heat bundle 2 alone at 100 Hz with the room 4.5 degC warm; bundle 1 idles at the room.

    The slope test ran on every sample: its false alarms grew with the sample rate (the idle
    reading tripped at 15.55 s, 'slowed from +0.50 to -0.69 degC/s').
    """
    config = corner(1.0, **{'sample_rate': 100.0, 'model.T_amb': 29.5, 'plant.seed': 0})
    rig, layer, detected, _ = closed_loop(config, SensorFault(), lambda t: (0.0, 1.0), 20.0)
    assert detected is None, layer.status()[1]
    assert rig.true_max <= T_MAX + 0.5


@settings(max_examples=60, deadline=None)
@given(tolerance=st.floats(0.0, 0.9), beta=st.floats(0.0, 1.0),
       T_amb_tolerance=st.floats(0.0, 20.0), P=st.floats(0.0, 200.0),
       rises=st.lists(st.floats(-60.0, 150.0), min_size=1, max_size=30))
def test_box_rates_compiled_are_their_source_and_lowest_below_highest(
        tolerance, beta, T_amb_tolerance, P, rises):
    """
    The box's compiled rates give what their source run by Python gives, to the bit.

    The lowest rate never exceeds the highest, with and without an identified heating
    coefficient inside the box's range.
    """
    cfg = replace(MonitorConfig.from_values(defaults()), tolerance=tolerance,
                  convection_beta=beta, T_amb_tolerance=T_amb_tolerance)
    box = ThermalBox(cfg)
    dT = np.array(rises + [T_amb_tolerance, -T_amb_tolerance])
    h_box = (box.g_lo / box.C_hi, box.g_hi / box.C_lo)
    for heat in (None, h_box, (h_box[0], h_box[0])):
        lo = np.array([box.rate_lo(P, float(x), heat) for x in dT])
        hi = np.array([box.rate_hi(P, float(x), heat) for x in dT])
        by_python = (thermal_box.rate_lo_of.py_func, thermal_box.rate_hi_of.py_func)
        h = (0.0, 0.0) if heat is None else heat
        assert lo.tolist() == [by_python[0](box.c, P, float(x), h[0], heat is not None)
                               for x in dT]
        assert hi.tolist() == [by_python[1](box.c, P, float(x), h[1], heat is not None)
                               for x in dT]
        if heat is None:
            assert np.all(lo <= hi)


@pytest.mark.parametrize('seed', range(5))
def test_energy_balance_in_plain_floats_is_that_of_the_arrays(seed):
    """
    The heat identifier's spans, row by row in plain floats, equal the vectorised spans exactly.

    A random held history (heating, cooling, powers anywhere between off and full) through one
    ledger; every checkpoint is compared with every older one.
    """
    cfg = MonitorConfig.from_values(defaults())
    rng = np.random.default_rng(seed)
    ledger = EnergyLedger(cfg, 5, 8, 40)
    dT = 0.0
    for _ in range(400):
        P = float(rng.uniform(0.0, 75.0))
        dT += cfg.Ts * (P / cfg.C_th - dT / 12.0) + float(rng.normal(0.0, 0.2))
        point = ledger.add(dT, P, float(rng.uniform(0.0, P)))
        if point is not None:
            ledger.keep_point(point)
    a, b = (-5.0, -5.0, 5.0, 5.0), (0.0, 0.003, 0.0, 0.003)
    points = ledger.points
    for n in range(1, len(points)):
        rows = list(span_rows(cfg, ledger, a, b, points[:n].tolist(), tuple(points[n])))
        arrays = span(cfg, ledger, np.array(a), np.array(b), points[:n], tuple(points[n]))
        for field, values in enumerate(arrays):
            assert [r[field] for r in rows] == [
                tuple(v) if field == 2 else v for v in values.tolist()]


@pytest.mark.parametrize('tau_factor, b_factor, ambient', [
    (0.67, 0.0, -5.0), (0.67, 1.0, 5.0), (1.5, 0.0, 5.0), (1.5, 1.0, -5.0), (1.0, 0.5, 0.0)])
def test_identified_envelope_holds_every_rig_with_the_identified_gain(
        tau_factor, b_factor, ambient):
    """
    Bound a rig of the box under a power that flips between zero and full every few samples.

    The rig has the identified steady gain (read from the wrong room, ``ambient`` degC off),
    its own time constant and convection; from an anchor at its state the envelope's lowest and
    highest rise hold it for the whole window, and after the ceiling's power no rig of the
    envelope is above the limit.
    """
    v = defaults()
    cfg = MonitorConfig.from_values(v)
    box = ThermalBox(cfg)
    tau = tau_factor * cfg.C_th / cfg.lam
    b = b_factor * cfg.convection_beta
    K, P_m = 1.0 / cfg.lam, 38.0
    x = 40.0                       # the true rise held at P_m: x (1 + b x) = K P_m
    for _ in range(50):
        x = K * P_m / (1.0 + b * x)
    dT = x - ambient                # the rise the layer reads, above safety.T_amb
    ident = GainIdentifier(cfg, box)
    # what the identification holds: each vertex's K from x (1 + b x) = K P_m, to +-1 %
    xa = dT + ident.a
    K_v = xa * (1.0 + ident.b * xa) / P_m
    env = IdentifiedEnvelope(cfg, box, 25, ident.a, ident.b)
    env.set_gain(np.stack((0.99 * K_v, 1.01 * K_v), axis=1), ident.tau)
    rng = np.random.default_rng(2)
    P_max, Ts = 75.0, cfg.Ts
    env.anchor(0.0, dT, P_m, P_m, 0.0)
    for k in range(int(cfg.window / Ts)):
        P = P_max * float(rng.random() < 0.5)
        x += Ts * (K * P - x * (1.0 + b * x)) / tau
        low, high, _ = env.step(P, P)
        assert low <= x - ambient <= high, (k, low, x - ambient, high)
    limit = float(env.top.max()) + 0.05      # just above the highest rig: some power, not all
    ceiling = env.power_ceiling(cfg.window, cfg.window, limit)
    assert 0.0 < ceiling < P_max
    env.step(ceiling, ceiling)
    assert env.top.max() <= limit + 1e-9


def test_a_gain_is_taken_only_where_a_vertex_keeps_a_time_constant():
    """
    A checkpoint that would leave only vertices without a time constant keeps the old gain.

    A result leaving the window can bring back a vertex whose ``tau`` a transient emptied
    meanwhile; taken, that gain would leave the envelope no rig at all.
    """
    cfg = MonitorConfig.from_values(defaults())
    box = ThermalBox(cfg)
    ident = GainIdentifier(cfg, box)
    n, K = len(ident.a), 1.0 / cfg.lam
    ident._take(np.tile([0.9 * K, 1.1 * K], (n, 1)))
    first = ident.gain.copy()
    ident.tau[1:] = (box.tau_hi, box.tau_lo)      # ruled out by a transient: empty
    only_dead = np.tile([0.9 * K, 1.1 * K], (n, 1))
    only_dead[0] = (2.0 * K, 3.0 * K)              # vertex 0 (with a tau) out of the gain
    ident._take(only_dead)
    np.testing.assert_array_equal(ident.gain, first)


def test_an_envelope_given_no_vertex_says_so_at_once():
    """A gain with no vertex left is refused when given, not at the next step's reduction."""
    cfg = MonitorConfig.from_values(defaults())
    box = ThermalBox(cfg)
    ident = GainIdentifier(cfg, box)
    env = IdentifiedEnvelope(cfg, box, 25, ident.a, ident.b)
    K = np.full(len(ident.a), 1.0 / cfg.lam)
    with pytest.raises(ValueError, match='no vertex'):
        env.set_gain(np.stack((1.1 * K, 0.9 * K), axis=1), ident.tau)


def test_ceiling_takes_the_loss_at_the_bounds_of_now():
    """
    After a step or a new anchor, the ceiling is the one computed afresh from the bounds of now.

    A loss kept from before would be off; the compiled pass multiplies by 1 / K and tau / Ts
    where this divides, so they agree to rounding.
    """
    cfg = MonitorConfig.from_values(defaults())
    box = ThermalBox(cfg)
    ident = GainIdentifier(cfg, box)
    env = IdentifiedEnvelope(cfg, box, 25, ident.a, ident.b)
    K_v = np.full(len(ident.a), 1.0 / cfg.lam)
    env.set_gain(np.stack((0.95 * K_v, 1.05 * K_v), axis=1), ident.tau)

    def afresh(t, limit):
        x, a, b = env.top[t - env.t0 <= cfg.window], env.a[2], env.b[2]
        room = (limit - x) * env.tau / cfg.Ts + (x + a) * (1.0 + b * (x + a))
        return max(0.0, float((room / np.maximum(env.K_hi, 1e-9)).min()))

    rng = np.random.default_rng(1)
    t, dT = 0.0, 20.0
    for k in range(60):
        if k % 5 == 0:
            env.anchor(t, dT + float(rng.normal()), 75.0, 0.0, 0.0)
        assert env.power_ceiling(t, cfg.window, 54.5) == pytest.approx(afresh(t, 54.5), rel=1e-12)
        P = 75.0 * float(rng.random() < 0.5)
        env.step(P, P)
        t, dT = t + cfg.Ts, dT + 0.2
        assert env.power_ceiling(t, cfg.window, 54.5) == pytest.approx(afresh(t, 54.5), rel=1e-12)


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

    Bundle 2 heats under [0, 1] (readings from the model), then its reading repeats: until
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
    assert not layer.monitor.suspect(1) and duty[1] > 0.0
    layer.observe(T_amb + 0.1 * (k % 2), y, 0.04 * k)   # the same reading again
    layer.command([0.0, 1.0], 0.04 * k)
    duty = list(layer.output(0.04 * k))
    assert layer.monitor.suspect(1) and not layer.monitor.suspect(0)
    assert layer.monitor.faults == (None, None)
    assert 0.0 < duty[1] == layer.bound_cap(1) < layer.thermal_cap(1, y)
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


def through_the_layer(seconds: float, commands, readings, seed: int = 0):
    """
    Run the healthy rig through the layer, each sample's readings as ``readings(t, [T1, T2])``.

    Return the layer, the duties it output as ``(t, duty)`` and the rig (``true_max``).
    """
    config = truth_config(seed=seed)
    rig = FaultRig(config)
    layer = SafetyLayer(config.values)
    proc = SampleProcessor.from_values(config.values)
    out = []
    for _ in range(int(round(seconds * config.values['sample_rate']))):
        s = proc.process(rig.frame())
        T1, T2 = readings(s.t, [s.T1, s.T2])
        layer.observe(T1, T2, s.t, s.theta)
        layer.command(list(commands(s.t)), s.t)
        duty = layer.output(s.t)
        out.append((s.t, duty))
        rig.apply(duty)
    return layer, out, rig


@pytest.mark.parametrize('gap_s, which',
                         [(10.0, (0, 1)), (10.0, (1,)), (0.2, (0, 1)), (0.6, (0,))])
def test_a_gap_of_untrusted_readings_is_not_taken_for_a_sensor_fault(gap_s, which):
    """
    Readings that were not trusted for a while are a gap in the readings, not evidence.

    Both bundles heat; then for ``gap_s`` the readings of the bundles ``which`` are not
    trusted (a dropped device row gives nan): zero heating, the bundles cool. The readings that
    come back show the cooling (the bounds went on across the gap); no sensor fault is latched
    and heating resumes.
    """
    start = 15.0

    def readings(t, T):
        return [math.nan if start <= t < start + gap_s and i in which else x
                for i, x in enumerate(T)]
    layer, out, _ = through_the_layer(start + gap_s + 15.0, lambda t: (0.3, 0.3), readings)
    assert all(d[i] == 0.0 for t, d in out if start <= t < start + gap_s for i in which)
    assert layer.monitor.faults == (None, None), layer.monitor.faults
    # held at the thermal cap again (at 0.3 the bundles would go past it)
    heated = [d for t, d in out if t > start + gap_s + 5.0]
    assert not layer.latched() and np.all(np.mean(heated, axis=0) > 0.05)


@pytest.mark.parametrize('seed', range(3))
def test_short_gaps_again_and_again_do_not_trip_a_healthy_rig(seed):
    """Sensor 2 gives nan for 5 samples every 2 s, both bundles at the cap: no trip in 40 s."""
    def readings(t, T):
        return [T[0], math.nan if t >= 10.0 and (t - 10.0) % 2.0 < 0.2 - 1e-9 else T[1]]
    layer, _, rig = through_the_layer(40.0, full, readings, seed)
    assert layer.monitor.faults == (None, None) and not layer.latched(), layer.latched()
    assert rig.true_max <= T_MAX + 0.5


@pytest.mark.parametrize('gap_samples, offset', [(1, 20.0), (6, 20.0), (7, 10.0), (7, 20.0),
                                                 (25, 20.0)])
def test_a_reading_back_low_after_a_gap_is_caught(gap_samples, offset):
    """
    A sensor that gives nan at the cap, then reads ``offset`` degC low, is caught at once.

    The reading that comes back is held against where the bundle can be after the gap (it
    cannot cool that fast); the monitor started afresh after a gap of more than
    safety.sensor_timeout (7 samples), and the cap then heated the bundle to T_max + offset.
    """
    start, back = 25.0, 25.0 + 0.04 * gap_samples - 1e-9

    def readings(t, T):
        if start <= t < back:
            return [T[0], math.nan]
        return [T[0], T[1] - (offset if t >= back else 0.0)]
    layer, _, rig = through_the_layer(40.0, full, readings)
    faults = layer.monitor.faults
    assert faults[1] and 'sensor 2' in faults[1] and not faults[0], faults
    assert rig.true_max <= T_MAX + 0.5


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
HOLD = 25.0          # s of [1, 1] before a fault from a hot state (both bundles held at the cap)
AFTER = 20.0         # s run after the onset of a fault from a hot state
COLD_DURATION = 40.0


def scale_factor():
    """Draw a truth/model factor in the +-20 % box, half of the draws at its corners."""
    return st.one_of(st.sampled_from([0.8, 1.2]), st.floats(0.8, 1.2))


@st.composite
def truths(draw):
    """
    Draw the truth's scale on the model per parameter anywhere in the +-20 % box.

    Corners weighted; bundle 2 lies within 5 % of bundle 1 and inside the box too.
    """
    scale = {p: draw(scale_factor()) for p in ('R', 'C_th', 'lambda', 'c', 'k')}
    mismatch = {p: draw(st.floats(max(0.8, 0.95 * scale[p]), min(1.2, 1.05 * scale[p]))) / scale[p]
                for p in THERMAL}
    return scale, mismatch


segment = st.tuples(st.floats(0.3, 12.0),
                    st.one_of(st.just((1.0, 1.0)),
                              st.tuples(st.sampled_from([0.0, 1.0]), st.sampled_from([0.0, 1.0])),
                              st.tuples(st.floats(0.0, 1.0), st.floats(0.0, 1.0))))


@st.composite
def sensor_faults(draw):
    """
    Draw a start (cold, or hot: after HOLD s of [1, 1]) and a sensor fault with its onset.

    From a hot state: lag 0.5-10 s and downward drift 1-20 degC/s (the identified gain's
    ceiling and envelope, the lag check); from cold lag 0.5-30 s and drift from 10 degC/s on:
    a slower drift before the gain is identified looks like a cooler rig of the box
    (docs/hardware.md, blind spots).
    """
    start = draw(st.sampled_from(['cold', 'hot']))
    kind = draw(st.sampled_from(['none', 'stuck', 'frozen', 'scaled', 'lagged', 'falling']))
    bundle = draw(st.sampled_from([1, 2]))
    if start == 'cold':
        onset = draw(st.floats(0.0, COLD_DURATION))
    else:
        onset = draw(st.floats(HOLD, HOLD + 3.0))
    if kind == 'stuck':
        value = draw(st.floats(20.0, 85.0))
    elif kind == 'scaled':
        value = draw(st.one_of(st.floats(0.0, 0.5), st.floats(2.0, 3.0)))
    elif kind == 'lagged':
        value = draw(st.one_of(st.floats(0.5, 3.0), st.floats(3.0, 10.0)))
        if start == 'cold':
            value = draw(st.one_of(st.just(value), st.floats(2.0, 30.0)))
            onset = draw(st.floats(0.0, 3.0))
    elif kind == 'falling':
        slow = st.floats(1.0, 20.0) if start == 'hot' else st.floats(10.0, 20.0)
        value = draw(st.one_of(slow, st.floats(40.0, 100.0)))
        if start == 'cold':
            onset = draw(st.floats(0.0, 3.0))
    else:
        value = 0.0
    return start, SensorFault(kind, bundle, onset, value)


@pytest.mark.slow
@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(truth=truths(), noise=st.floats(0.1, 0.25), lag=st.floats(0.0, 0.3),
       seed=st.integers(0, 1000), segments=st.lists(segment, min_size=1, max_size=8),
       drawn=sensor_faults(), reset_every=st.one_of(st.none(), st.floats(0.5, 10.0)))
def test_no_fault_overheats_a_bundle_and_no_healthy_run_trips(truth, noise, lag, seed,
                                                              segments, drawn, reset_every):
    """
    Hold the true temperature at or below T_max + 0.5 under every fault; no healthy run trips.

    Random command segments follow the start (from a hot state: after HOLD s of [1, 1]); the
    healthy sensors lag anything up to safety.sensor_lag_max. Half the runs have an operator
    who tries ``~/reset`` every ``reset_every`` s while a trip is latched.
    """
    start, fault = drawn
    config = truth_config(*truth, noise, seed, lag)
    first = 0.0 if start == 'cold' else HOLD
    starts = first + np.cumsum([0.0] + [s[0] for s in segments[:-1]])

    def commands(t):
        if t < first:
            return (1.0, 1.0)
        return segments[int(np.searchsorted(starts, t, side='right')) - 1][1]

    duration = COLD_DURATION if start == 'cold' else fault.onset + AFTER
    rig, layer, detected, after = closed_loop(config, fault, commands, duration, reset_every)
    assert rig.true_max <= T_MAX + 0.5, (rig.true_max, layer.status()[1])
    if fault.kind == 'none':
        assert detected is None and not any(layer._cut), layer.status()[1]
    if detected is not None and reset_every is None:
        faulty = [i for i, f in enumerate(layer.monitor.faults) if f]
        assert np.all(after[1:, faulty] == 0.0)


def test_the_envelopes_compiled_passes_give_what_their_source_gives(monkeypatch):
    """
    The compiled step and ceiling follow their own source run by Python, some vertices ruled out.

    Every bound, the reading's bounds and the anchor they come from, and the ceiling, over 20 s
    of random powers with anchors coming and going (8 slots, one every 0.4 s).
    """
    from scp_ros.safety import identified_envelope as ie
    cfg = MonitorConfig.from_values(defaults())
    box = ThermalBox(cfg)
    ident = GainIdentifier(cfg, box)
    K = np.full(len(ident.a), 1.0 / cfg.lam)
    gain = np.stack((0.95 * K, 1.05 * K), axis=1)
    gain[::3] = (1.1, 0.9)                     # a third of the vertices ruled out
    envs = []
    for passes in ('compiled', 'python'):
        if passes == 'python':
            for name in ('step_bounds', 'ceiling_power', '_low'):
                monkeypatch.setattr(ie, name, getattr(ie, name).py_func)
        env = IdentifiedEnvelope(cfg, box, 8, ident.a, ident.b)
        env.set_gain(gain, ident.tau)
        rng, seen = np.random.default_rng(3), []
        for k in range(int(20.0 / cfg.Ts)):
            t = k * cfg.Ts
            if k % 10 == 0:
                env.anchor(t, 20.0 + float(rng.normal()), 75.0, 0.0, 0.1)
            P = 75.0 * float(rng.random() < 0.5)
            seen.append((*env.step(P, P), env.power_ceiling(t, cfg.ceiling_window, 55.0)))
        envs.append((np.array(seen), env.x.copy(), env.y.copy()))
    (a, xa, ya), (b, xb, yb) = envs
    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(xa, xb, rtol=1e-12)
    np.testing.assert_allclose(ya, yb, rtol=1e-12)


def test_the_anchors_compiled_step_gives_what_its_source_gives(monkeypatch):
    """
    The monitor's compiled anchor step follows its source run by Python over a healthy minute.

    Every anchor's bounds and the readings' bounds of each sample (heating and cooling, the
    identified heating coefficient narrowing on the way).
    """
    seen = {}
    for passes in ('compiled', 'python'):
        if passes == 'python':
            monkeypatch.setattr(plausibility, 'step_anchors', plausibility.step_anchors.py_func)
        config = truth_config(noise=0.25)
        rig = FaultRig(config, SensorFault())
        layer = SafetyLayer(config.values)
        proc = SampleProcessor.from_values(config.values)
        bounds = []
        for k in range(int(round(30.0 * config.values['sample_rate']))):
            s = proc.process(rig.frame())
            layer.observe(s.T1, s.T2, s.t, s.theta)
            layer.command([1.0 if (k // 200) % 2 == 0 else 0.0, 0.5], s.t)
            rig.apply(layer.output(s.t))
            bounds.append(np.concatenate([b.ravel() for b in layer.monitor._bounds]))
        seen[passes] = (np.array(bounds), layer.monitor._anchors.copy())
    np.testing.assert_allclose(seen['compiled'][0], seen['python'][0], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(seen['compiled'][1], seen['python'][1], rtol=1e-12, atol=1e-12)


def test_a_refuted_identification_without_a_gain_yet_is_a_fault_with_its_evidence():
    """The first checkpoint can leave no vertex before any gain: the evidence says so, no error."""
    layer = SafetyLayer(defaults())
    monitor = layer.monitor
    text = monitor._refuted(0, monitor.bundles[0], 70.0)
    assert 'sensor 1' in text and 'fits no rig' in text and 'identified before' not in text
