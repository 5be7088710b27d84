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
