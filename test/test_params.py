"""The params schema and loader: defaults, typed objects, and a named error for each bad case."""
import pytest

from scp_ros.config.loader import load_config, read_params_file
from scp_ros.config.schema import schema
from scp_ros.config.spec import ParamError


def test_shipped_config_loads_with_design_defaults(config_path):
    cfg = load_config(config_path)
    m = cfg.model
    assert ((m.R, m.C_th, m.lam, m.b, m.k, m.c, m.r)
            == (3.4, 7.81, 0.651, 176.49, 319.0, 0.0798, 0.025))
    assert (m.J, m.T_amb, m.T_max, m.V_supply, m.P_max) == (1.2e-4, 25.0, 80.0, 30.0, 75.0)
    assert cfg.sample_time == pytest.approx(0.04)
    p = cfg.plant
    assert p.bundles[1].C_th == pytest.approx(7.81 * 1.08)
    assert p.bundles[1].lam == pytest.approx(0.651 * 0.90)
    assert p.bundles[1].R == pytest.approx(3.4 * 1.05)
    assert p.bundles[1].c == pytest.approx(0.0798 * 0.93)
    assert p.gravity_torque == pytest.approx(-0.0123, abs=1e-4)


def test_table_i_is_verbatim(config_path):
    m = load_config(config_path.parent / 'table_i.yaml').model
    assert ((m.R, m.C_th, m.lam, m.b, m.k, m.c, m.r)
            == (3.4, 7.81, 0.03, 176.49, 319.0, 0.03, 0.025))


def test_every_spec_has_description_and_default_in_range():
    for name, spec in schema().items():
        assert spec.description, name
        assert spec.check(spec.default) == spec.default, name


def test_nominal_switch_turns_every_mismatch_off(write_params):
    p = load_config(write_params({'plant.nominal': True})).plant
    assert p.bundles[0] == p.bundles[1]
    assert p.kappa == p.gravity_torque == p.convection_beta == 0.0
    assert p.ir_noise_sigma_c == p.ir_lag_s == 0.0 and p.pwm_bits == 0


@pytest.mark.parametrize('changes, names', [
    ({'model.C_thh': 7.0}, ["unknown parameter 'model.C_thh'", 'model.C_th']),
    ({'model.C_th': -1.0}, ["'model.C_th'", '-1.0', 'J/degC']),
    ({'model.C_th': 'big'}, ["'model.C_th'", "'big'"]),
    ({'model.k': True}, ["'model.k'"]),
    ({'plant.seed': 1.5}, ["'plant.seed'", 'integer']),
    ({'plant.nominal': 'yes'}, ["'plant.nominal'", 'true or false']),
    ({'sample_rate': 0.0}, ["'sample_rate'", 'Hz']),
    ({'model.T_max': 20.0}, ["'model.T_max'", 'T_amb']),
    ({'plant.scale.J': float('nan')}, ["'plant.scale.J'"]),
])
def test_bad_values_fail_naming_the_parameter(write_params, changes, names):
    with pytest.raises(ParamError) as err:
        load_config(write_params(changes))
    for text in names:
        assert text in str(err.value)


def test_typo_in_a_node_section_is_caught(write_params):
    path = write_params({'lockstepp': True}, section='plant_sim')
    with pytest.raises(ParamError, match="unknown parameter 'lockstepp'"):
        load_config(path)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(ParamError, match='does not exist'):
        load_config(tmp_path / 'nope.yaml')
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**: {ros__parameters: [1, 2\n')
    with pytest.raises(ParamError, match='not valid YAML'):
        load_config(bad)
    nosec = tmp_path / 'nosec.yaml'
    nosec.write_text('plant_sim: {foo: 1}\n')
    with pytest.raises(ParamError, match="no 'ros__parameters'"):
        read_params_file(nosec, ['plant_sim'])


def test_node_section_overrides_shared_section(write_params, tmp_path):
    path = write_params({'sample_rate': 50.0}, section='plant_sim')
    assert read_params_file(path, ['plant_sim'])['sample_rate'] == 50.0
    assert load_config(path).values['sample_rate'] == 25.0
    assert load_config(path, ['plant_sim']).values['sample_rate'] == 50.0


def test_with_values_validates(config_path):
    cfg = load_config(config_path)
    assert cfg.with_values(plant__seed=3).plant.seed == 3
    with pytest.raises(ParamError, match="'plant.seed'"):
        cfg.with_values(plant__seed=-1)


ROBOT = """
/**:
  ros__parameters:
    joints: [elbow, wrist]
    elbow: {plant: {seed: 1}}
    wrist: {plant: {kappa: 5.0}, mpc: {weight_du: 0.2}}
mpc_controller:
  ros__parameters:
    wrist: {mpc: {N_p: 30}}
"""


def _robot(tmp_path, text=ROBOT):
    path = tmp_path / 'robot.yaml'
    path.write_text(text)
    return path


def test_a_robot_params_file_gives_each_joint_its_own_values(tmp_path):
    cfg = load_config(_robot(tmp_path), ['mpc_controller'])
    assert cfg.joint_names() == ('elbow', 'wrist')
    elbow, wrist = cfg.for_joint('elbow'), cfg.for_joint('wrist')
    assert (elbow.values['plant.seed'], wrist.values['plant.seed']) == (1, 0)
    assert (elbow.values['plant.kappa'], wrist.values['plant.kappa']) == (3.0, 5.0)
    assert wrist.values['mpc.weight_du'] == 0.2 and elbow.values['mpc.weight_du'] == 1.0
    # a joint's own key in a node's section
    assert wrist.values['mpc.N_p'] == 30 and elbow.values['mpc.N_p'] == schema()['mpc.N_p'].default
    # each joint's config is a single joint: no joints, its own name, no other joint's keys
    assert wrist.values['joints'] == () and wrist.values['joint_name'] == 'wrist'
    assert not any(k.startswith(('elbow.', 'wrist.')) for k in wrist.values)
    assert wrist.plant.kappa == 5.0 and wrist.for_joint('wrist').values == wrist.values


def test_a_single_joint_file_is_its_own_only_joint():
    cfg = load_config()
    assert cfg.joint_names() == ('scp_joint',)
    assert cfg.for_joint('scp_joint').values == cfg.values
    with pytest.raises(ParamError, match="joint 'elbow' is not served"):
        cfg.for_joint('elbow')


@pytest.mark.parametrize('edit, named', [
    (('seed: 1', 'seeed: 1'),
     "unknown parameter 'elbow.plant.seeed'.*did you mean elbow.plant.seed"),
    (('weight_du: 0.2', 'weight_du: -0.2'),
     "parameter 'wrist.mpc.weight_du'.*-0.2 is not allowed"),
    (('[elbow, wrist]', '[elbow, wrist, model]'), "joint 'model' is the name of a parameter "
     'section'),
    (('[elbow, wrist]', '[elbow, elbow]'), "joint 'elbow' is repeated"),
    (('[elbow, wrist]', '[elbow, 2nd]'), "joint '2nd' is not a ROS name token"),
    (('[elbow, wrist]', '[elbow]'), "unknown parameter 'wrist.plant.kappa'"),
    (('elbow: {plant: {seed: 1}}', 'elbow: {sample_rate: 50.0}'),
     "unknown parameter 'elbow.sample_rate'"),
    # the nodes' own settings are the robot's: a joint's own was taken, then never read
    (('elbow: {plant: {seed: 1}}', 'elbow: {sensor_bridge: {start_armed: false}}'),
     "parameter 'elbow.sensor_bridge.start_armed'.*one for the whole robot"),
    (('elbow: {plant: {seed: 1}}', 'elbow: {mpc_controller: {sensor_timeout: 3.0}}'),
     "parameter 'elbow.mpc_controller.sensor_timeout'.*shared section"),
    (('elbow: {plant: {seed: 1}}', 'elbow: {sim: {device_timeout: 1.0}}'),
     "parameter 'elbow.sim.device_timeout'.*not for joint 'elbow'"),
    (('elbow: {plant: {seed: 1}}', 'elbow: {model: {R: 34.0}}'),
     r"parameter 'model.R' in .* \[joint elbow\]: 34 disagrees with the safety layer"),
])
def test_robot_params_errors_name_the_joint_and_the_parameter(tmp_path, edit, named):
    with pytest.raises(ParamError, match=named):
        load_config(_robot(tmp_path, ROBOT.replace(*edit)), ['mpc_controller'])


def test_the_shipped_robot_file_serves_an_elbow_and_a_lighter_wrist(config_path):
    """config/scp_robot.yaml: two joints, the shared keys of scp_joint.yaml, the wrist's own."""
    robot = load_config(config_path.parent / 'scp_robot.yaml', ['plant_sim'])
    joint = load_config(config_path, ['plant_sim']).values
    assert robot.joint_names() == ('elbow', 'wrist')
    elbow, wrist = (robot.for_joint(j).values for j in robot.joint_names())
    assert (elbow['plant.seed'], wrist['plant.seed']) == (1, 2)
    assert elbow['model.J'] == joint['model.J'] and wrist['model.J'] < elbow['model.J']
    assert wrist['plant.gravity.tip_mass'] < elbow['plant.gravity.tip_mass']
    shared = [k for k in joint if k not in ('joint_name', 'model.J', 'plant.seed')
              and not k.startswith('plant.gravity.')]
    assert all(elbow[k] == wrist[k] == joint[k] for k in shared)


def test_command_line_parameters_are_read_as_the_ros_arguments_read_them():
    from scp_ros.config.spec import cli_parameters, cli_value
    argv = ['node', '--angle-deg', '5', '--ros-args', '--params-file', 'f.yaml', '-p',
            'mpc.N_p:=abc', '--param', 'mpc_controller:plant.seed:=3', '-r', '__ns:=/a', '--',
            '-p', 'not.ros:=1']
    assert cli_parameters(argv) == {'mpc.N_p': 'abc', 'plant.seed': '3'}
    assert [cli_value(x) for x in ('3', '3.0', 'abc', '[a, b]', 'true', '[1')] == [
        3, 3.0, 'abc', ['a', 'b'], True, '[1']


def test_a_params_file_that_is_a_directory_is_named(tmp_path):
    with pytest.raises(ParamError, match=f'params file {tmp_path} cannot be read'):
        load_config(tmp_path)
