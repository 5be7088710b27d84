"""System identification: round trip bench -> CSV -> identify, bad data, params-file output."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scp_ros.cli import characterize as characterize_cli, identify as identify_cli
from scp_ros.config.loader import default_config_path, load_config
from scp_ros.control.model import angle_gain, DiscreteModel
from scp_ros.identification import dynamic as dynamic_fit
from scp_ros.identification.bench import characterize
from scp_ros.identification.dataset import IdentificationError, OPTIONAL, TESTS
from scp_ros.identification.identify import IDENTIFIERS, identify
from scp_ros.identification.lti import lti_response
import yaml

BENCH_TESTS = ['thermal', 'isometric', 'isothermal', 'dynamic']


def identify_chain(tmp: Path, seed: int) -> dict[str, float]:
    """
    Run the lab's order: characterise, then thermal -> isothermal -> isometric -> dynamic.

    Each step takes the keys identified before it as known values (merged --config files).
    """
    characterize(load_config(), BENCH_TESTS, tmp, seed)
    configs = ['--config', str(default_config_path())]
    found: dict[str, float] = {}
    for test in ('thermal', 'isothermal', 'isometric', 'dynamic'):
        out = tmp / f'{test}.yaml'
        assert identify_cli.main([test, str(tmp / f'{test}.csv'), '--out', str(out),
                                  *configs]) == 0
        configs += ['--config', str(out)]
        found.update(yaml.safe_load(out.read_text())['/**']['ros__parameters']['model'])
    return found


@pytest.fixture(scope='module')
def chains(tmp_path_factory):
    """Return the identified keys per seed (computed once, shared by the tests that read them)."""
    cache: dict[int, tuple[Path, dict[str, float]]] = {}

    def get(seed: int):
        if seed not in cache:
            d = tmp_path_factory.mktemp(f'chain{seed}')
            cache[seed] = (d, identify_chain(d, seed))
        return cache[seed]
    return get


@pytest.mark.parametrize('seed', [0, *(pytest.param(k, marks=pytest.mark.slow) for k in (1, 2))])
def test_round_trip_recovers_the_bench_truth(chains, seed):
    _, found = chains(seed)
    truth = load_config().values
    for key, tol in (('C_th', 0.02), ('lambda', 0.02), ('c', 0.05), ('k', 0.05), ('b', 0.05)):
        want = truth[f'model.{key}']
        assert found[key] == pytest.approx(want, rel=tol), key
    assert found['kappa'] == pytest.approx(truth['plant.kappa'], rel=0.05)


def test_report_prints_intervals_and_quality(chains, capsys):
    d, _ = chains(0)
    assert identify_cli.main(['isothermal', str(d / 'isothermal.csv')]) == 0
    printed = capsys.readouterr().out
    assert all(s in printed for s in ('kappa', '+-', 'R^2', 'residual RMS'))


def test_estimates_carry_finite_intervals_and_quality(tmp_path):
    cfg = load_config()
    files = characterize(cfg, ['thermal'], tmp_path, seed=5)['files']
    res = identify('thermal', [files['thermal']], cfg.values)
    for e in res.estimates:
        assert math.isfinite(e.value) and math.isfinite(e.ci95) and e.ci95 > 0
    (q,) = res.quality
    assert q.r2 > 0.99
    # the residual is the IR noise the bench adds, not model error
    assert q.rms == pytest.approx(cfg.values['plant.ir.noise_sigma_c'], rel=0.1)


def test_several_files_share_the_parameters(tmp_path):
    cfg = load_config()
    files = [characterize(cfg, ['thermal'], tmp_path / str(seed), seed)['files']['thermal']
             for seed in (8, 9)]
    res = identify('thermal', files, cfg.values)
    assert res.model_keys['C_th'] == pytest.approx(cfg.values['model.C_th'], rel=0.02)
    assert res.model_keys['lambda'] == pytest.approx(cfg.values['model.lambda'], rel=0.02)
    assert len([t for t in res.traces if t.label.startswith('temperature')]) == 2


def test_jittered_sample_times_are_fitted_as_they_are(tmp_path):
    """DAQ time stamps jitter; each interval is integrated with its own length."""
    cfg = load_config()
    path = Path(characterize(cfg, ['thermal'], tmp_path, seed=6)['files']['thermal'])
    rows = list(csv.reader(path.open()))
    rng = np.random.default_rng(6)
    for r in rows[2:]:
        r[0] = f'{float(r[0]) + rng.uniform(-0.005, 0.005):.6f}'
    jittered = tmp_path / 'jittered.csv'
    with jittered.open('w', newline='') as fh:
        csv.writer(fh).writerows(rows)
    res = identify('thermal', [jittered], cfg.values)
    assert res.model_keys['C_th'] == pytest.approx(cfg.values['model.C_th'], rel=0.02)
    assert res.model_keys['lambda'] == pytest.approx(cfg.values['model.lambda'], rel=0.02)


def test_ambient_is_fitted_without_an_ambient_column(tmp_path):
    cfg = load_config(overrides={'model.T_amb': 21.5})
    path = Path(characterize(cfg, ['thermal'], tmp_path, seed=4)['files']['thermal'])
    rows = list(csv.reader(path.open()))
    keep = [i for i, name in enumerate(rows[0]) if name != 'ambient_c']
    stripped = tmp_path / 'no_ambient.csv'
    with stripped.open('w', newline='') as fh:
        csv.writer(fh).writerows([[r[i] for i in keep] for r in rows])
    res = identify('thermal', [stripped], cfg.values)
    assert res.model_keys['T_amb'] == pytest.approx(21.5, abs=0.1)
    assert res.model_keys['C_th'] == pytest.approx(cfg.values['model.C_th'], rel=0.02)


@pytest.mark.slow
@pytest.mark.parametrize('seed', [0, 1])
def test_damping_round_trip_with_a_hanging_load_that_changes(tmp_path, seed, monkeypatch):
    """
    Load steps 1.9 <-> 0.5 kg, then power steps (characterize dynamic_load): b within 3 %.

    The cause of the bias it had: the transients of load changes, which the inertia-free model
    times half a sample off (the change is logged at the sample after it) and shapes without the
    load's inertia; left in the fit they push b up by about the half sample over b / k.
    """
    cfg = load_config()
    path = characterize(cfg, ['dynamic_load'], tmp_path, seed)['files']['dynamic_load']
    b = identify('dynamic', [path], cfg.values).model_keys['b']
    assert b == pytest.approx(cfg.model.b, rel=0.03)
    monkeypatch.setattr(dynamic_fit, 'LOAD_SETTLE_TAUS', 0.0)
    b_biased = identify('dynamic', [path], cfg.values).model_keys['b']
    assert b_biased > 1.05 * cfg.model.b


@pytest.mark.slow
def test_damping_round_trip_on_characterize_data_at_100_hz(tmp_path):
    cfg = load_config(overrides={'bench.rate_hz': 100.0})
    path = characterize(cfg, ['dynamic_load'], tmp_path, 0)['files']['dynamic_load']
    b = identify('dynamic', [path], cfg.values).model_keys['b']
    assert b == pytest.approx(cfg.model.b, rel=0.03)


def test_identified_yaml_drops_into_the_config_and_runs_the_model(chains, tmp_path):
    d, found = chains(0)
    # alone: a params file with only the identified model keys
    alone = load_config(d / 'dynamic.yaml')
    assert alone.model.b == pytest.approx(found['b'])
    # dropped into the shipped config: its model section updated with every identified key
    doc = yaml.safe_load(default_config_path().read_text())
    doc['/**']['ros__parameters']['model'].update(found)
    merged = tmp_path / 'scp_joint.yaml'
    merged.write_text(yaml.safe_dump(doc, sort_keys=False))
    cfg = load_config(merged)
    m = cfg.model
    assert (m.C_th, m.lam, m.k, m.kappa, m.c, m.b) == pytest.approx(
        (found['C_th'], found['lambda'], found['k'], found['kappa'], found['c'], found['b']))
    model = DiscreteModel.from_params(m, cfg.sample_time)
    x = np.zeros(4)
    for _ in range(int(60 / cfg.sample_time)):
        x = model.step(x, np.array([0.0, 5.0]))
    assert np.all(np.isfinite(x))
    assert x[3] == pytest.approx(5.0 / m.lam, rel=0.01)  # 60 s = 5 thermal time constants
    assert x[0] > 0  # heating bundle 2 raises theta


def test_joint_gain_matches_the_model_on_a_nominal_rig(tmp_path):
    cfg = load_config(overrides={'plant.nominal': True})
    path = characterize(cfg, ['joint'], tmp_path, seed=0)['files']['joint']
    res = identify('joint', [path], cfg.values)
    m = cfg.model
    assert res.estimate('angle_gain').value == pytest.approx(angle_gain(m), rel=0.005)
    assert res.estimate('tau_m').value == pytest.approx(m.b / m.k, rel=0.02)
    for i in (1, 2):
        assert res.estimate(f'tau_th_{i}').value == pytest.approx(m.C_th / m.lam, rel=0.01)
    assert res.model_keys == {}
    assert any(n.startswith('check angle_gain') for n in res.notes)


def test_joint_check_on_the_truth_plant_shows_the_stiffening(tmp_path):
    """
    The joint check reports that the loaded joint moves less per degC than the linear model.

    With stiffening, gravity and bundle mismatch it is about -24 % on the default plant, mostly
    kappa.
    """
    cfg = load_config()
    path = characterize(cfg, ['joint'], tmp_path, seed=0)['files']['joint']
    res = identify('joint', [path], cfg.values)
    ratio = res.estimate('angle_gain').value / angle_gain(cfg.model)
    assert 0.6 < ratio < 0.9
    assert res.quality[0].r2 > 0.99


def test_non_uniform_sampling_gives_the_same_response():
    A = np.array([[-0.05, 0.0], [10.0, -10.0]])
    B = np.array([[0.1, 0.05], [0.0, 0.0]])
    rng = np.random.default_rng(0)
    t = np.arange(400) * 0.1
    u = np.column_stack([np.where(np.arange(t.size) >= 50, 10.0, 0.0),
                         np.full(t.size, 25.0)])  # 10 W from t = 5 s
    x0 = np.array([25.0, 25.0])
    uniform = lti_response(A, B, t, u, x0)
    t_jit = t + np.concatenate([[0.0], rng.uniform(-1e-3, 1e-3, t.size - 1)])
    jittered = lti_response(A, B, t_jit, u, x0)
    assert np.max(np.abs(uniform - jittered)) < 0.05
    # the step response is the exact one: dT = P/lambda (1 - e^{-lambda (t - 5)/C}) on 25 degC
    tau = 1 / 0.05
    exact = 25.0 + 0.1 * 10 * tau * (1 - np.exp(-(t - t[50]) / tau))
    late = t > 6
    assert np.max(np.abs(uniform[late, 0] - exact[late])) < 1e-9
    # a defective A (repeated eigenvalue: lag equal to the thermal time constant) still works
    D = np.array([[-0.1, 0.0], [0.1, -0.1]])
    x = lti_response(D, B, t[:100], u[:100], x0)
    x_jit = lti_response(D, B, t_jit[:100], u[:100], x0)
    assert np.all(np.isfinite(x)) and np.max(np.abs(x - x_jit)) < 0.05


# --- bad data --------------------------------------------------------------------------------

@pytest.fixture(scope='module')
def thermal_rows(tmp_path_factory):
    d = tmp_path_factory.mktemp('bench')
    path = characterize(load_config(), ['thermal'], d, seed=1)['files']['thermal']
    rows = list(csv.reader(open(path)))
    return rows[0], rows[1:]


def _write(tmp_path, header, body, name='bad.csv'):
    path = tmp_path / name
    with path.open('w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(body)
    return path


def _column(header, name):
    return header.index(name)


def bad_cases(header, body):
    body = [list(r) for r in body]
    t, p, T = (_column(header, n) for n in ('time_s', 'power_w', 'temperature_c'))
    swapped = [list(r) for r in body]
    swapped[100][t], swapped[101][t] = swapped[101][t], swapped[100][t]
    nan = [list(r) for r in body]
    nan[250][T] = 'nan'
    text = [list(r) for r in body]
    text[30][p] = 'off'
    constant = [list(r) for r in body]
    for r in constant:
        r[p] = '12.0'
    return {
        'non_monotonic_time': (header, swapped, 'time_s', 'not strictly increasing'),
        'missing_column': ([h if h != 'power_w' else 'pwr' for h in header], body, 'power_w',
                           'missing'),
        'nan': (header, nan, 'temperature_c', 'NaN'),
        'not_a_number': (header, text, 'power_w', 'not a number'),
        'too_few_points': (header, body[:8], 'time_s', 'at least'),
        'constant_power': (header, constant, 'power_w', 'constant power'),
    }


CASES = ['non_monotonic_time', 'missing_column', 'nan', 'not_a_number', 'too_few_points',
         'constant_power']


@pytest.mark.parametrize('case', CASES)
def test_bad_data_names_file_and_column(tmp_path, thermal_rows, case):
    header, rows, column, words = bad_cases(*thermal_rows)[case]
    path = _write(tmp_path, header, rows, f'{case}.csv')
    with pytest.raises(IdentificationError) as err:
        identify('thermal', [path], load_config().values)
    msg = str(err.value)
    assert str(path) in msg and f"'{column}'" in msg and words in msg


@pytest.mark.parametrize('case', ['nan', 'constant_power'])
def test_cli_exits_2_on_bad_data_without_traceback(tmp_path, thermal_rows, case, capsys):
    header, rows, column, _ = bad_cases(*thermal_rows)[case]
    path = _write(tmp_path, header, rows)
    assert identify_cli.main(['thermal', str(path), '--out', str(tmp_path / 'm.yaml')]) == 2
    err = capsys.readouterr().err
    assert err.startswith('identify: ') and column in err and 'Traceback' not in err
    assert not (tmp_path / 'm.yaml').exists()


def test_other_tests_refuse_data_that_excites_nothing(tmp_path):
    n = 50
    t = np.arange(n) * 0.1
    iso = _write(tmp_path, ['time_s', 'temperature_c', 'force_n'],
                 np.column_stack([t, np.full(n, 40.0), np.full(n, 2.0)]), 'isometric.csv')
    with pytest.raises(IdentificationError, match=r"isometric\.csv: column 'temperature_c'"):
        identify('isometric', [iso], {})
    ramp = _write(tmp_path, ['time_s', 'displacement_m', 'force_n', 'temperature_c'],
                  np.column_stack([t, np.full(n, 0.01), np.full(n, 3.0),
                                   np.full(n, 30.0)]), 'ramp.csv')
    with pytest.raises(IdentificationError, match=r"ramp\.csv: column 'displacement_m'"):
        identify('isothermal', [ramp], {'model.T_amb': 25.0})
    joint = _write(tmp_path,
                   ['time_s', 'duty_1', 'duty_2', 'temperature_1_c', 'temperature_2_c',
                    'theta_rad'],
                   np.column_stack([t, np.zeros(n), np.zeros(n), np.full(n, 25.0),
                                    np.full(n, 25.0), np.zeros(n)]),
                   'joint.csv')
    with pytest.raises(IdentificationError, match=r"joint\.csv: column 'duty_1'"):
        identify('joint', [joint], {'model.V_supply': 30.0, 'model.R': 3.4})


def test_every_test_with_columns_has_a_fit():
    assert set(IDENTIFIERS) == set(TESTS) == set(OPTIONAL)
    with pytest.raises(IdentificationError, match='unknown test'):
        identify('isobaric', ['any.csv'], {})


def test_a_missing_known_value_is_named(tmp_path):
    cfg = load_config()
    path = characterize(cfg, ['isothermal'], tmp_path, seed=2)['files']['isothermal']
    with pytest.raises(IdentificationError, match='model.T_amb'):
        identify('isothermal', [path], {})


# --- characterize CLI ------------------------------------------------------------------------

def test_characterize_is_seeded(tmp_path):
    for name, seed in (('a', 3), ('b', 3), ('c', 4)):
        assert characterize_cli.main(['isometric', '--out', str(tmp_path / name), '--seed',
                                      str(seed)]) == 0
    a, b, c = ((tmp_path / n / 'isometric.csv').read_text() for n in 'abc')
    assert a == b and a != c
    assert (tmp_path / 'a' / 'truth.json').exists()


def test_characterize_refuses_a_bad_config(tmp_path, capsys):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    bench:\n      load_kg: -1.0\n')
    assert characterize_cli.main(['dynamic', '--config', str(bad), '--out', str(tmp_path)]) == 2
    assert 'bench.load_kg' in capsys.readouterr().err


def test_unwritable_output_exits_2(tmp_path, capsys):
    assert characterize_cli.main(['thermal', '--out', str(tmp_path), '--seed', '1']) == 0
    blocker = tmp_path / 'file'
    blocker.write_text('')
    rc = identify_cli.main(['thermal', str(tmp_path / 'thermal.csv'), '--out',
                            str(blocker / 'm.yaml')])
    assert rc == 2 and 'cannot write' in capsys.readouterr().err


def test_plot_is_written(tmp_path, capsys):
    assert characterize_cli.main(['thermal', '--out', str(tmp_path), '--seed', '1']) == 0
    assert identify_cli.main(['thermal', str(tmp_path / 'thermal.csv'), '--plot',
                              str(tmp_path / 'fig')]) == 0
    figure = tmp_path / 'fig' / 'identify_thermal.png'
    assert figure.stat().st_size > 10_000
    assert str(figure) in capsys.readouterr().out


def test_a_file_that_is_not_text_is_named(tmp_path):
    path = tmp_path / 'bin.csv'
    path.write_bytes(b'time_s,power_w\n\xff\xfe\x00\x81\n')
    with pytest.raises(IdentificationError, match=f'{path}: not a text'):
        identify('thermal', [path], load_config().values)
