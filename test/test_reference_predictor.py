"""
Scalar setpoints previewed by extrapolation.

The preview follows a sine, holds flat on steps and when the stream stops, and stops whenever a
trajectory arrives.
"""
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from scp_ros.control.controller import JointController
from scp_ros.control.joint_sample import JointSample
from scp_ros.control.reference_predictor import ReferencePredictor

TS = 0.04
HORIZON = TS * np.arange(21)


def _pred(**kw):
    args = {'history_s': 0.5, 'max_acceleration': 0.05, 'step': 5e-4, 'stale_s': 0.2}
    args.update(kw)
    return ReferencePredictor(**args)


def test_sine_previewed_much_better_than_held():
    p = _pred()

    def f(t):
        return (0.13 + 0.026 * np.sin(2 * math.pi * 0.02 * t)
                + 0.017 * np.sin(2 * math.pi * 0.1 * t))

    worst_pred = worst_hold = 0.0
    for k in range(1000):
        t = k * TS
        p.add(t, float(f(t)))
        if k > 50:
            truth = f(t + HORIZON)
            worst_pred = max(worst_pred, float(np.max(np.abs(p.predict(t + HORIZON) - truth))))
            worst_hold = max(worst_hold, float(np.max(np.abs(f(t) - truth))))
    assert worst_pred < 0.2 * worst_hold
    assert p.steps == 0


@settings(max_examples=30, deadline=None)
@given(a=st.floats(-0.5, 0.5), b=st.floats(-0.5, 0.5) | st.floats(-1e-3, 1e-3),
       at=st.integers(5, 60))
def test_steps_never_overshot(a, b, at):
    p = _pred()
    for k in range(100):
        t = k * TS
        p.add(t, a if k < at else b)
        preview = np.asarray(p.predict(t + HORIZON))
        tol = 1e-12
        lo, hi = min(a, b), max(a, b)
        assert np.all(preview >= lo - tol) and np.all(preview <= hi + tol)


def test_step_after_a_ramp_restarts_flat():
    p = _pred()
    for k in range(30):
        p.add(k * TS, 0.001 * k)
    assert p.predict(30 * TS) > 0.0299
    p.add(30 * TS, 0.2)                       # a step: held flat at once
    assert np.allclose(p.predict(30 * TS + HORIZON), 0.2)
    p.add(31 * TS, 0.2)                       # ... and confirmed by the next setpoint
    assert p.steps == 1
    assert np.allclose(p.predict(31 * TS + HORIZON), 0.2)
    for k in range(32, 40):
        p.add(k * TS, 0.2)
        assert np.allclose(p.predict(k * TS + HORIZON), 0.2)


def test_late_setpoints_are_retimed_or_dropped():
    """
    Late setpoints on the recent curve are re-timed, those off it dropped.

    Through the graph a setpoint may arrive a sample or a few late (a stalled publisher
    sends a burst). One whose value lies on the recent curve since the newest setpoint is put in
    at that earlier time and the extrapolation carries on, the rest of a burst for the same time
    one period apart after it; one that is off the curve is held flat for a sample and dropped
    when the next is back on the curve.
    """
    p = _pred()
    rate = 0.02                               # rad/s: 0.8 mrad per sample, above the step
    for k in range(30):
        p.add(k * TS, rate * k * TS)
    for k in (30, 31, 32):                    # a burst: three samples' values, all timed at 33
        p.add(33 * TS, rate * k * TS)
    assert p.retimed == 1 and p.bursts == 1 and p.steps == 0   # the first late, then a burst
    assert list(p.times)[-3:] == pytest.approx([30 * TS, 31 * TS, 32 * TS])
    assert np.allclose(p.predict(33 * TS + HORIZON), rate * (33 * TS + HORIZON))
    p.add(33 * TS, rate * 33 * TS)
    p.add(34 * TS, rate * 34 * TS)
    p.add(36 * TS, rate * 33 * TS)           # older than the newest: off the curve since it
    assert np.allclose(p.predict(36 * TS + HORIZON), rate * 33 * TS)     # held flat
    p.add(37 * TS, rate * 37 * TS)           # back on the curve: that one is dropped
    assert p.steps == 0 and p.outliers == 1
    assert np.allclose(p.predict(37 * TS + HORIZON), rate * (37 * TS + HORIZON))


def test_stale_stream_is_held():
    p = _pred()
    for k in range(30):
        p.add(k * TS, 0.002 * k)
    t_last = 29 * TS
    assert p.predict(t_last + 0.1) > 0.058
    assert np.allclose(p.predict(t_last + 0.5 + HORIZON), 0.058)


def test_acceleration_bounded():
    p = _pred(max_acceleration=0.01, step=10.0, stale_s=1.0)   # the acceleration bound alone
    for k in range(25):
        t = k * TS
        p.add(t, 0.5 * 1.0 * t * t)           # 1 rad/s^2, far beyond the bound
    t = 24 * TS
    v = t                                      # true rate at the newest point
    tau = 0.8
    pred = p.predict(t + tau) - p.values[-1]
    assert abs(pred - v * tau) <= 0.5 * 0.01 * tau**2 + 0.05


def _sample(c, t):
    T = c.model.T_amb
    return JointSample(t, 0.0, 0.0, T, T)


def test_controller_preview_starts_and_stops_mid_run():
    c = JointController({})
    c.set_temperature_offset(10.0)
    for k in range(20):                       # a ramp of scalars: predicted
        t = k * TS
        c.set_angle(0.001 * k, t)
        c.step(_sample(c, t))
    assert c.predicting
    assert c.reference.angles(np.array([20 * TS]))[0] > 0.0195
    t = 20 * TS                               # a trajectory arrives: prediction off
    c.set_trajectory(t + HORIZON, np.full(HORIZON.shape, 0.05))
    c.step(_sample(c, t))
    assert not c.predicting
    assert np.allclose(c.reference.angles(t + HORIZON), 0.05)
    c.set_angle(0.07, 21 * TS)                # scalars again: starts from a flat hold
    assert c.predicting
    assert np.allclose(c.reference.angles(21 * TS + HORIZON), 0.07)
    c.update({'mpc.reference_prediction': False})   # switched off mid-run
    assert not c.predicting
    c.set_angle(0.08, 22 * TS)
    assert not c.predicting
    assert np.allclose(c.reference.angles(22 * TS + HORIZON), 0.08)


def test_without_time_setpoints_are_held():
    c = JointController({})
    c.set_angle(0.1)
    assert not c.predicting
    with pytest.raises(ValueError, match='time'):
        c.set_angle(0.1, float('nan'))


def _composite(t):
    """composite_sine's angle [rad]."""
    return (math.radians(7.5) + math.radians(1.5) * np.sin(2 * math.pi * 0.02 * t)
            + math.radians(1.0) * np.sin(2 * math.pi * 0.1 * t))


def _preview_errors(stream, seconds=120.0):
    """
    Feed composite_sine through ``stream`` (None: one exactly timed scalar per sample).

    Return the worst 0.8-s preview error [deg] at each sample after 20 s, the samples where
    nothing arrived, and the predictor.
    """
    from scp_ros.experiments.profiles import StallingScalars
    p = _pred()
    stream = stream or StallingScalars(burst=(1, 1), between=(10**9, 10**9))
    errors, quiet = [], []
    for k in range(int(seconds / TS)):
        t = k * TS
        sent = stream.deliver(t, float(_composite(t)))
        for tag, value in sent:
            p.add(tag, value)
        if t >= 20.0:
            ahead = t + HORIZON[1:]
            errors.append(math.degrees(np.max(np.abs(p.predict(ahead) - _composite(ahead)))))
            quiet.append(not sent)
    return np.array(errors), np.array(quiet), p


@pytest.mark.slow
@pytest.mark.parametrize('seed', [0, 1])
def test_bursts_from_a_stalling_publisher_are_timed_not_taken_for_steps(seed):
    """
    A publisher that stalls and sends bursts of 5-8: each burst is timed as consecutive samples.

    No burst is taken for a step (the earlier code took 1-6 of them for steps in these streams
    and its preview missed by up to 0.87 deg); once a burst is in, the preview is as good as
    with exact times, and through the stalls it keeps extrapolating (the bursts lengthen the
    stale limit) within about twice that.
    """
    from scp_ros.experiments.profiles import StallingScalars
    exact, _, _ = _preview_errors(None)
    burst, quiet, p = _preview_errors(StallingScalars(seed))
    assert p.bursts > 100 and p.steps == 0
    assert np.max(burst[~quiet]) <= 1.05 * np.max(exact)
    assert np.max(burst[quiet]) <= 2.5 * np.max(exact)
    assert np.max(exact) < 0.05


def test_a_later_sample_timed_by_a_clock_that_had_not_advanced_is_left_out():
    """Two setpoints for one time, the second a sample ahead of the curve: the first is kept."""
    p = _pred()
    rate = 0.02
    for k in range(30):
        p.add(k * TS, rate * k * TS)
    p.add(30 * TS, rate * 30 * TS)
    p.add(30 * TS, rate * 31 * TS)            # sample 31's value, timed 30
    assert p.bursts == 1 and list(p.values)[-1] == rate * 30 * TS
    assert np.allclose(p.predict(30 * TS + HORIZON), rate * (30 * TS + HORIZON))
    p.add(32 * TS, rate * 32 * TS)
    assert p.steps == 0
    assert np.allclose(p.predict(32 * TS + HORIZON), rate * (32 * TS + HORIZON))


def test_a_step_inside_a_burst_is_never_overshot():
    """A step among a burst's setpoints leaves a history the parabola misses: held flat."""
    p = _pred()
    for k in range(30):
        p.add(k * TS, 0.02 * k * TS)
    for value in (0.02 * 30 * TS, 0.02 * 31 * TS, 0.2, 0.2, 0.2):   # the step in a burst of 5
        p.add(34 * TS, value)
    assert p.bursts == 1
    for k in range(35, 60):
        ahead = p.predict(k * TS + HORIZON)
        assert np.all(ahead <= 0.2 + 1e-12)
        p.add(k * TS, 0.2)
    assert np.allclose(p.predict(60 * TS + HORIZON), 0.2)


def test_a_stream_that_stops_after_bursts_is_held_after_its_longest_stall():
    """After bursts the stale limit is 1.25 times their longest gap, at most the history."""
    from scp_ros.experiments.profiles import StallingScalars
    p = _pred()
    s = StallingScalars(0)
    for k in range(200):
        for tag, value in s.deliver(k * TS, 0.002 * k):
            p.add(tag, value)
    t_last = p.times[-1]
    longest = max(gap for _, gap in p._stalls)
    assert 5 * TS <= longest <= 8 * TS + 1e-9
    assert p.stale_after(t_last) == pytest.approx(1.25 * longest)
    assert p.predict(t_last + 1.25 * longest - 0.01) > p.values[-1]
    assert p.predict(t_last + 1.25 * longest + 0.01) == p.values[-1]
    assert p.stale_after(t_last + 10.0) == 0.2      # bursts forgotten after a quiet spell
