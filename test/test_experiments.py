"""Offline experiments: shortened runs through the same data path as the graph, and the CLI."""
import json

import numpy as np
import pytest

from scp_ros.cli.experiment import main
from scp_ros.config.loader import load_config
from scp_ros.experiments.profiles import named_profile
from scp_ros.experiments.runner import run_experiment, run_profile


def test_short_stiffness_hold_tracks_and_stays_below_T_max():
    r = run_experiment('stiffness_hold', load_config(), duration=30.0)
    m = r['metrics']
    assert m['max_abs_error_deg'] < 0.3            # window 20..29.2 s
    assert m['temperature_limit_violations'] == 0
    assert m['stiffness_error_pct'] is not None
    assert m['fallback_count'] == 0


def test_run_is_repeatable_for_a_seed_and_differs_across_seeds():
    p = named_profile('composite_sine')
    a = run_profile(load_config(overrides={'plant.seed': 1}), p, duration=6.0).log
    b = run_profile(load_config(overrides={'plant.seed': 1}), p, duration=6.0).log
    c = run_profile(load_config(overrides={'plant.seed': 2}), p, duration=6.0).log
    np.testing.assert_array_equal(a.theta, b.theta)
    assert not np.array_equal(a.T1, c.T1)


def test_safety_layer_always_sits_between_controller_and_rig():
    """The bridge's SafetyLayer with its own limits: a lower duty_max caps what reaches the rig."""
    cfg = load_config(overrides={'safety.duty_max': 0.05})
    r = run_profile(cfg, named_profile('stiffness_hold'), duration=4.0)
    assert np.max(r.log.duty) <= 0.05
    assert np.max(r.log.power) > 0.05 * 900.0 / 3.4      # the controller asked for more
    assert any('safety:' in w and 'clamped' in w for w in r.warnings)


@pytest.mark.slow
def test_cli_tde_ablation_writes_metrics_and_figures(tmp_path, capsys):
    assert main(['tde_ablation', '--out', str(tmp_path), '--duration', '24', '--seed', '1']) == 0
    m = json.loads((tmp_path / 'tde_ablation' / 'metrics.json').read_text())
    assert set(m) >= {'with_tde', 'without_tde', 'improvement_ratio'}
    assert m['with_tde']['tde'] is True and m['without_tde']['tde'] is False
    assert m['with_tde']['seed'] == 1
    assert m['improvement_ratio'] > 1.0
    for key in ('max_abs_error_deg', 'rms_error_deg', 'max_temperature_c',
                'temperature_limit_violations',
                'stiffness_error_pct', 'solve_time_ms', 'solver', 'tde', 'seed', 'duration_s'):
        assert key in m['with_tde']
    assert (tmp_path / 'tde_ablation' / 'tde_ablation.png').exists()
    assert (tmp_path / 'tde_ablation' / 'tde_ablation_without_tde.png').exists()
    assert 'improvement ratio' in capsys.readouterr().out


def test_cli_refuses_bad_solver(capsys):
    assert main(['angle_steps', '--solver', 'nope']) == 2
    assert 'mpc.solver' in capsys.readouterr().err
