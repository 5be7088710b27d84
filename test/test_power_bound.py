"""
The power-only bound of the safety layer: resets of sensor faults and the probation after them.

An operator who resets a faulty sensor each time it trips must not be able to heat the bundle
past T_max: the layer takes such a reset only once the power let through alone allows the
bundle to be below safety.T_reset, and then heats it only as far as that power proves safe
until the sensor has earned trust again.
"""

from fault_rig import FaultRig, SensorFault, truth_config
import numpy as np
import pytest
from scp_ros.config.schema import defaults
from scp_ros.hardware.bridge import SampleProcessor
from scp_ros.layouts import GroundTruth
from scp_ros.safety.layer import SafetyLayer
from test_plausibility import corner, T_MAX

T_AMB = defaults()['safety.T_amb']


def hammered(config, fault, commands, seconds, every):
    """
    Run the layer on the faulty rig with a reset tried every ``every`` s while a trip is latched.

    Returns the rig, the layer and the number of resets taken.
    """
    rig = FaultRig(config, fault)
    layer = SafetyLayer(config.values)
    proc = SampleProcessor.from_values(config.values)
    taken, last = 0, -np.inf
    for _ in range(int(round(seconds * config.values['sample_rate']))):
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        if layer.latched() and s.t - last >= every:
            last = s.t
            taken += layer.reset(s.t)[0]
        layer.command(list(commands(s.t)), s.t)
        rig.apply(layer.output(s.t))
    return rig, layer, taken


FULL = (lambda t: (1.0, 1.0))
ALONE = (lambda t: (0.0, 1.0))


@pytest.mark.parametrize('scale, fault, commands', [
    (1.0, SensorFault('scaled', 2, 0.0, 0.5), FULL),       # before: 117.0 degC, 43 resets
    (0.8, SensorFault('scaled', 2, 0.0, 0.5), FULL),       # 133.1 degC
    (0.8, SensorFault('lagged', 2, 1.0, 16.0), FULL),      # lag from the heating's start
    (0.8, SensorFault('falling', 2, 1.0, 3.0), ALONE),     # 139.6 degC, 9 resets
])
def test_resetting_a_faulty_sensor_each_time_it_trips_cannot_overheat_the_bundle(
        scale, fault, commands):
    rig, layer, taken = hammered(corner(scale), fault, commands, 90.0, every=2.0)
    assert rig.true_max <= T_MAX + 0.5
    assert taken >= 1 and layer.counters['resets_refused'] >= 1


def test_the_bound_holds_every_rig_of_the_box_under_random_power():
    rng = np.random.default_rng(3)
    for scale in (0.8, 1.0, 1.2):
        config = truth_config({p: scale for p in ('R', 'C_th', 'lambda')}, noise=0.25, seed=1)
        rig = FaultRig(config)
        layer = SafetyLayer(config.values)
        proc = SampleProcessor.from_values(config.values)
        command = [0.0, 0.0]
        for k in range(int(60 * 25)):
            s = proc.process(rig.frame())
            layer.observe(s.T1, s.T2, s.t, s.theta)
            truth = GroundTruth.from_array(rig.rig.ground_truth())
            for i, T in enumerate((truth.T1, truth.T2)):
                assert T <= T_AMB + layer.power_bound.rise[i] + 1e-9, (scale, s.t, i)
            if k % 40 == 0:
                command = list(rng.choice([0.0, 0.3, 1.0], size=2))
            layer.command(command, s.t)
            rig.apply(layer.output(s.t))


def tripped_hot(fault=SensorFault('falling', 2, 26.0, 1.0)):
    """
    Return a rig and layer held hot by [1, 1] until sensor 2's fault trips, and the time.

    The default fault: a reading drifting down at 1 degC/s from a held hot state, caught by the
    identified envelope within about 2 s. After a reset the monitor starts anew without the
    identification, and from there so slow a drift is a blind spot: the probation's cap is
    what holds the bundle. (A lag from a held hot state is held by the ceiling but not always
    caught, so it cannot be counted on to trip.)
    """
    config = corner(0.8)
    rig = FaultRig(config, fault)
    layer = SafetyLayer(config.values)
    proc = SampleProcessor.from_values(config.values)
    for _ in range(int(60 * 25)):
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        if layer.monitor.faults[1]:
            return rig, layer, proc, s.t
        layer.command([1.0, 1.0], s.t)
        rig.apply(layer.output(s.t))
    raise AssertionError('the fault did not trip')


def test_a_sensor_fault_is_reset_only_once_the_power_alone_allows_the_bundle_below_T_reset():
    rig, layer, proc, t = tripped_hot()
    ok, text = layer.reset(t)
    assert not ok and 'bundle 2 could still be at' in text, text
    waited = None
    while waited is None:
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        if layer.reset(s.t)[0]:
            waited = s.t - t
        layer.command([1.0, 1.0], s.t)
        rig.apply(layer.output(s.t))
    # bundle 2 is off meanwhile; the slowest rig of the box needs this long from ~80 degC
    assert 3.0 < waited < 30.0 and layer.power_bound.rise[1] < layer.T_reset - T_AMB
    assert layer.probation[1] == layer.probation_time and layer.probation[0] == 0.0
    # reported whatever is commanded, not only while it heats
    layer.command([0.0, 0.0], t + waited)
    layer.output(t + waited)
    level, message, _ = layer.status()
    assert level == 1 and 'bundle 2 on probation' in message and 'bundle 1 on' not in message


def test_on_probation_a_bundle_is_heated_only_as_far_as_the_power_proves_safe():
    rig, layer, proc, t = tripped_hot()
    while not layer.reset(t)[0]:
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        t = s.t
        layer.command([1.0, 1.0], s.t)
        rig.apply(layer.output(s.t))
    capped = 0
    while layer.probation[1] > 0.0:
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        if layer.monitor.faults[1]:
            break       # the fault is still there: found again, under the probation's power
        if layer.probation[1] <= 0.0:
            break       # this sample's heating ended the probation
        layer.command([1.0, 1.0], s.t)
        cap = layer.probation_cap(1)
        duty = layer.output(s.t)
        assert duty[1] <= cap + 1e-12
        capped += duty[1] < 1e-9 + min(cap, layer.duty_max) and cap < layer.duty_max
        # the bound is stepped with the larger of the two duties held in a sample, so while the
        # cap falls it may pass the limit by a sample's change of the cap: never T_max
        assert layer.power_bound.rise[1] <= layer.T_max - T_AMB
        assert 'on probation' in layer.status()[1]
        rig.apply(duty)
    assert capped > 0 and layer.counters['probation_cap_2'] > 0
    assert rig.true_max <= T_MAX + 0.5


@pytest.mark.parametrize('room', [T_AMB, T_AMB + 3.5, T_AMB - 3.5])
def test_a_twin_fault_is_reset_only_once_both_bundles_are_back_at_the_room(room):
    """
    A twin fault is reset once both read alike at the room, the room as the readings show it.

    The room may be ``safety.T_amb_tolerance`` off ``safety.T_amb``: 3.5 degC off, the reset was
    refused for ever (it waited for both within ``idle_band`` of ``safety.T_amb``).
    """
    config = corner(1.0).with_values(model__T_amb=room)    # the truth plant's room
    rig = FaultRig(config, SensorFault('scaled', 2, 0.0, 0.5))
    layer = SafetyLayer(config.values)
    proc = SampleProcessor.from_values(config.values)
    refused = None
    for _ in range(int(40 * 25)):
        s = proc.process(rig.frame())
        layer.observe(s.T1, s.T2, s.t, s.theta)
        if layer.monitor.twin_fault:
            ok, text = layer.reset(s.t)
            # alike (half the rise apart: the true rise at most 4 degC), at the room
            near = abs(s.T1 - s.T2) <= 2.0 and max(abs(s.T1 - room), abs(s.T2 - room)) <= 4.5
            if not ok and 'within 2 degC of each other at the room' in text:
                refused = s.t
            if ok:
                assert near and refused is not None
                return
        layer.command([1.0, 1.0], s.t)
        rig.apply(layer.output(s.t))
    raise AssertionError('never reset')
