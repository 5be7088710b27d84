"""RunLog storage and the metrics of issue 3."""
import math

import numpy as np
import pytest

from scp_ros.experiments.metrics import compute_metrics, RunLog
from scp_ros.experiments.plotting import plot_run


def synthetic_log(n=500):
    t = 0.04 * np.arange(n)
    err = np.where(t > 10.0, 0.001, 0.05)        # rad: large before 10 s, 1 mrad after
    ref = np.full(n, 0.1)
    T1 = np.full(n, 50.0)
    T2 = np.full(n, 70.0)
    T2[100] = 80.5                                # one sample above T_max, outside the window
    return RunLog(
        t=t,
        theta=ref + err,
        theta_ref=ref,
        T1=T1,
        T2=T2,
        T_sum_target=np.full(n, 70.0),
        stiffness=np.full(n, 0.55),
        stiffness_cmd=np.full(n, 0.5),
        duty=np.zeros((n, 2)),
        power=np.zeros((n, 2)),
        solve_time_s=np.full(n, 1e-4),
        name='synthetic',
        T_max=80.0,
        T_amb=25.0,
        steady_windows=[(12.0, 19.0)],
        solver='daqp',
        tde=True,
        seed=3,
    )


def test_metrics_use_the_steady_windows_and_true_values():
    m = compute_metrics(synthetic_log())
    assert m['max_abs_error_deg'] == pytest.approx(math.degrees(0.001))
    assert m['rms_error_deg'] == pytest.approx(math.degrees(0.001))
    assert m['max_temperature_c'] == 80.5
    assert m['temperature_limit_violations'] == 1
    assert m['stiffness_error_pct'] == pytest.approx(10.0)
    assert m['solve_time_ms'] == {
        'median': pytest.approx(0.1),
        'p99': pytest.approx(0.1),
        'max': pytest.approx(0.1),
    }
    assert (m['solver'], m['tde'], m['seed']) == ('daqp', True, 3)
    assert m['duration_s'] == pytest.approx(20.0)


def test_no_stiffness_command_gives_none():
    log = synthetic_log()
    log.stiffness_cmd[:] = np.nan
    assert compute_metrics(log)['stiffness_error_pct'] is None


def test_runlog_roundtrip_and_plot(tmp_path):
    log = synthetic_log()
    log.save_npz(tmp_path / 'run.npz')
    back = RunLog.load_npz(tmp_path / 'run.npz')
    for name in ('t', 'theta', 'duty', 'stiffness_cmd'):
        np.testing.assert_array_equal(getattr(back, name), getattr(log, name))
    assert back.steady_windows == log.steady_windows and back.solver == 'daqp' and back.seed == 3
    plot_run(back, tmp_path / 'run.png')
    assert (tmp_path / 'run.png').stat().st_size > 10_000


def test_unequal_lengths_are_refused():
    log = synthetic_log()
    with pytest.raises(ValueError, match='theta'):
        RunLog(
            t=log.t,
            theta=log.theta[:-1],
            theta_ref=log.theta_ref,
            T1=log.T1,
            T2=log.T2,
            T_sum_target=log.T_sum_target,
            stiffness=log.stiffness,
            stiffness_cmd=log.stiffness_cmd,
            duty=log.duty,
            power=log.power,
            solve_time_s=log.solve_time_s,
        )


def _truth_acceleration(plant, theta, dT1, dT2):
    """Angular acceleration [rad/s^2] of the truth plant at rest at an angle and two rises."""
    from scp_ros.sim.plant import TruthPlant
    tp = TruthPlant(plant, 0.04)
    x = np.array([theta, 0.0, dT1, dT2])
    return float(tp.A[1] @ x + tp._remainder(theta, dT1, dT2)[0])


@pytest.mark.parametrize('kappa', [1.5, 3.0, 5.0])
def test_reachable_stiffness_ends_are_rests_of_the_truth_at_the_ceiling(kappa):
    """
    The range's ends are rests of the truth plant: bundle 1 cold, or bundle 2 at the ceiling.

    Checked against the plant's own equations of motion; at 5 deg the tip weight needs about
    30 degC of difference at kappa 5, so the joint is at least 0.49 N m/rad there.
    """
    from scp_ros.experiments.metrics import reachable_stiffness
    from scp_ros.config.loader import load_config
    plant = load_config(overrides={'plant.kappa': kappa}).plant
    theta, ceiling = math.radians(5.0), 54.0
    lo, hi = reachable_stiffness(plant, theta, ceiling)
    k0 = plant.bundles[0].k0 + plant.bundles[1].k0
    S_lo, S_hi = ((float(K) / plant.r ** 2 - k0) / kappa for K in (lo, hi))
    per_degc = plant.bundles[0].c * plant.r / plant.J     # rad/s^2 of one degC of difference
    assert abs(_truth_acceleration(plant, theta, 0.0, S_lo)) < 1e-9 * per_degc
    assert abs(_truth_acceleration(plant, theta, S_hi - ceiling, ceiling)) < 1e-9 * per_degc
    assert 0.0 < S_hi - ceiling < ceiling and S_lo < ceiling
    if kappa == 5.0:
        assert float(lo) == pytest.approx(0.4916, abs=5e-4)


def test_stiffness_error_splits_into_infeasible_and_tracking_parts():
    """Per sample the infeasible and tracking parts add up to the total; RMS reported for each."""
    log = synthetic_log()
    log.stiffness_reachable = np.full(log.t.shape, 0.53)   # 6 % above the 0.5 command
    m = compute_metrics(log)
    assert m['stiffness_error_pct'] == pytest.approx(10.0)
    assert m['stiffness_infeasible_pct'] == pytest.approx(6.0)
    assert m['stiffness_tracking_error_pct'] == pytest.approx(4.0)
    assert m['stiffness_unholdable_samples'] == 0
    assert 'stiffness_infeasible_pct' not in compute_metrics(synthetic_log())


def test_nearest_reachable_is_the_command_inside_the_range_and_nan_beyond_the_angle():
    from scp_ros.experiments.metrics import nearest_reachable_stiffness, reachable_stiffness
    from scp_ros.config.loader import load_config
    plant = load_config().plant
    theta = math.radians(5.0)
    lo, hi = reachable_stiffness(plant, theta, 54.0)
    mid = 0.5 * (float(lo) + float(hi))
    near = nearest_reachable_stiffness(plant, [theta] * 3, [mid, 0.1, 10.0], 54.0)
    np.testing.assert_allclose(near, [mid, float(lo), float(hi)])
    assert np.isnan(reachable_stiffness(plant, math.radians(40.0), 54.0)[0])


def test_missing_samples_counts_the_gaps_of_a_recording_that_fell_behind():
    from scp_ros.experiments.metrics import missing_samples
    t = 0.04 * np.arange(100)
    assert missing_samples(t) == 0
    assert missing_samples(np.delete(t, [5, 6, 7, 50])) == 4
    assert missing_samples(t[:1]) == 0
    # a device's millisecond stamps at 25 Hz: 39-41 ms apart, none missing (the firmware run's
    # bag read as missing 26 of 1026 with the shortest step as the period)
    jitter = np.round(np.arange(1000) * 0.03996 + 0.0004 * np.sin(np.arange(1000)), 3)
    assert np.diff(jitter).min() < 0.04 < np.diff(jitter).max()
    assert missing_samples(jitter) == 0
    assert missing_samples(np.delete(jitter, [10, 11, 400])) == 3
