"""Offline experiments: shortened runs through the same data path as the graph, and the CLI."""
import json
import math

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


def test_cli_refuses_stalls_without_scalars(capsys):
    assert main(['composite_sine', '--stalls', '0']) == 2
    assert '--as-scalars' in capsys.readouterr().err


def test_stiffness_hold_commands_are_the_paper_offsets_as_the_model_stiffness():
    """stiffness_hold commands N m/rad: the paper's T_s 5/10/15 degC at 5 deg as the model's."""
    from scp_ros.control import model as mdl
    from scp_ros.experiments.profiles import STIFFNESS_HOLD_COMMANDS

    m = load_config().model
    p = named_profile('stiffness_hold')
    assert p.temperature_offset is None
    assert [p.stiffness(t) for t in (10.0, 70.0, 130.0)] == list(STIFFNESS_HOLD_COMMANDS)
    for T_s, K in zip((5.0, 10.0, 15.0), STIFFNESS_HOLD_COMMANDS):
        S = mdl.paper_K(m) * math.radians(5.0) + T_s
        assert K == pytest.approx(mdl.joint_stiffness(m, S), abs=5e-5)


@pytest.mark.slow
def test_stiffness_hold_on_a_stiffer_truth_reports_what_cannot_be_reached():
    """
    plant.kappa 5: the metrics split the error, the controller names the bound it holds.

    Most of the error is the commands' distance from what the truth can hold at 5 deg
    (about 0.49 N m/rad and up), the controller says so with the bound, and holds within 3 %
    of it.
    """
    import re

    from scp_ros.experiments.metrics import reachable_stiffness

    cfg = load_config(overrides={'plant.kappa': 5.0})
    r = run_experiment('stiffness_hold', cfg, duration=80.0)
    m = r['metrics']
    assert m['stiffness_infeasible_pct'] > 5.0
    assert m['stiffness_tracking_error_pct'] < 3.0
    assert m['stiffness_error_pct'] <= (m['stiffness_infeasible_pct']
                                        + m['stiffness_tracking_error_pct'] + 1e-9)
    lo = float(reachable_stiffness(cfg.plant, math.radians(5.0), 54.0)[0])
    held = [float(x) for w in r['runs']['stiffness_hold'].warnings
            for x in re.findall(r'not reachable .* holding the nearest, ([0-9.]+) N m/rad', w)]
    assert len(held) >= 2          # at the start, and once the kappa estimate moved
    assert held[-1] == pytest.approx(lo, rel=0.03)


@pytest.mark.slow
def test_composite_sine_from_a_stalling_publisher_as_well_as_with_a_trajectory():
    """
    Scalars from a publisher that stalls into bursts of 5-8: followed as well as a trajectory.

    Offline, 70 s of composite_sine: within 1.3x of the trajectory preview's max error (issue 15's
    target for scalars), far below the same stream held flat.
    """
    from scp_ros.experiments.profiles import StallingScalars

    p = named_profile('composite_sine')
    trajectory = run_profile(load_config(), p, duration=70.0).metrics
    stalls = run_profile(load_config(), p, scalars=StallingScalars(0), duration=70.0).metrics
    held = run_profile(load_config(overrides={'mpc.reference_prediction': False}), p,
                       scalars=StallingScalars(0), duration=70.0).metrics
    assert stalls['max_abs_error_deg'] <= 1.3 * trajectory['max_abs_error_deg']
    assert held['max_abs_error_deg'] > 2.0 * stalls['max_abs_error_deg']
    assert stalls['temperature_limit_violations'] == 0


@pytest.mark.parametrize('duration', ['0', '-1', 'nan'])
def test_cli_refuses_a_duration_that_is_not_positive(duration, capsys):
    with pytest.raises(SystemExit) as refused:
        main(['angle_steps', '--duration', duration])
    assert refused.value.code == 2
    assert f"--duration: must be a positive number of seconds, not '{duration}'" in (
        capsys.readouterr().err)


@pytest.mark.parametrize('args, says', [
    (['--set', 'model.C_th=[1'], "--set 'model.C_th=[1': the value is not YAML"),
    (['--save-kappa', '/nonexistent/folder/k.yaml'], 'its folder does not exist'),
    (['--out', __file__], 'is not a directory'),
])
def test_cli_refuses_bad_paths_and_values_before_running(args, says, capsys):
    assert main(['angle_steps', '--duration', '1', *args]) == 2
    assert says in capsys.readouterr().err


def test_simulate_refuses_an_output_that_is_a_file(tmp_path, capsys):
    from scp_ros.cli.simulate import main as simulate
    (tmp_path / 'file').write_text('')
    assert simulate(['--duration', '1', '--out', str(tmp_path / 'file')]) == 2
    assert 'is not a directory' in capsys.readouterr().err


@pytest.mark.parametrize('duration', ['0', '-2', 'inf', 'abc'])
def test_simulate_refuses_a_duration_that_is_not_positive(duration, capsys):
    from scp_ros.cli.simulate import main as simulate
    with pytest.raises(SystemExit) as refused:
        simulate(['--duration', duration])
    assert refused.value.code == 2
    assert f"--duration: must be a positive number of seconds, not '{duration}'" in (
        capsys.readouterr().err)
