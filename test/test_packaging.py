"""
Packaging for a real Jazzy install.

Every dependency is declared with a rosdep key that exists in rosdistro (or installed by the
documented pip step), and a plain ``pip install`` gives a package whose tools find the shipped
config from any folder.
"""
from __future__ import annotations

import ast
import os
from pathlib import Path
import subprocess
import sys
import sysconfig
import xml.etree.ElementTree as ET

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Keys checked against rosdistro (github.com/ros/rosdistro at 8468e88, 2026-08-22): ROS packages
# released in jazzy/distribution.yaml, system keys in rosdep/base.yaml or rosdep/python.yaml.
ROSDISTRO_KEYS = {
    'rclpy': 'jazzy: rclpy', 'builtin_interfaces': 'jazzy: rcl_interfaces',
    'rcl_interfaces': 'jazzy: rcl_interfaces', 'lifecycle_msgs': 'jazzy: rcl_interfaces',
    'std_msgs': 'jazzy: common_interfaces', 'std_srvs': 'jazzy: common_interfaces',
    'sensor_msgs': 'jazzy: common_interfaces', 'trajectory_msgs': 'jazzy: common_interfaces',
    'diagnostic_msgs': 'jazzy: common_interfaces', 'rosgraph_msgs': 'jazzy: rcl_interfaces',
    'ament_index_python': 'jazzy: ament_index',
    'python3-numpy': 'base.yaml', 'python3-scipy': 'python.yaml', 'python3-yaml': 'base.yaml',
    'python3-numba': 'python.yaml',
    'python3-matplotlib': 'python.yaml', 'python3-serial': 'python.yaml',
    'python3-qpsolvers-pip': 'python.yaml', 'python3-rosbags-pip': 'python.yaml',
    'python3-pytest': 'python.yaml', 'python3-pytest-timeout': 'python.yaml',
    'python3-hypothesis': 'python.yaml', 'quadprog-pip': 'python.yaml',
    'ament_flake8': 'jazzy: ament_lint', 'ament_pep257': 'jazzy: ament_lint',
}
# Keys that looked right but are not in rosdistro (rosdep stops at an unresolvable key).
NOT_IN_ROSDISTRO = {'python3-osqp-pip', 'python3-daqp-pip', 'python3-osqp', 'python3-daqp'}
# Top-level modules the package imports -> the key (or the pip step) that provides them.
MODULE_SOURCE = {
    'rclpy': 'rclpy',
    'builtin_interfaces': 'builtin_interfaces',
    'rcl_interfaces': 'rcl_interfaces',
    'lifecycle_msgs': 'lifecycle_msgs',
    'std_msgs': 'std_msgs',
    'std_srvs': 'std_srvs',
    'sensor_msgs': 'sensor_msgs',
    'trajectory_msgs': 'trajectory_msgs',
    'diagnostic_msgs': 'diagnostic_msgs',
    'rosgraph_msgs': 'rosgraph_msgs',
    'ament_index_python': 'ament_index_python',
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'numba': 'python3-numba',
    'llvmlite': 'python3-numba',   # numba's own code generator, installed with it
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'serial': 'python3-serial',
    'qpsolvers': 'python3-qpsolvers-pip',
    'rosbags': 'python3-rosbags-pip',
    'quadprog': 'quadprog-pip',
    'osqp': 'pip',
    'daqp': 'pip',
    'proxsuite': 'pip',
    'ament_flake8': 'ament_flake8',
    'ament_pep257': 'ament_pep257',
}


def _package_xml_keys() -> dict[str, set[str]]:
    root = ET.parse(ROOT / 'package.xml').getroot()
    keys: dict[str, set[str]] = {}
    for tag in ('depend', 'exec_depend', 'build_depend', 'test_depend', 'buildtool_depend'):
        keys[tag] = {e.text.strip() for e in root.iter(tag)}
    return keys


def _imported_modules(folder: Path) -> set[str]:
    found = set()
    for path in folder.rglob('*.py'):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found.update(a.name.split('.')[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split('.')[0])
    local = {p.stem for d in (ROOT, ROOT / 'test') for p in d.iterdir()}  # benchmarks, graph_util
    return found - set(sys.stdlib_module_names) - local - {'__future__'}


def _pip_step() -> set[str]:
    lines = (ROOT / 'requirements-pip.txt').read_text().splitlines()
    return {
        line.split('==')[0].strip() for line in lines if line.strip() and not line.startswith('#')
    }


def test_every_package_xml_key_is_in_rosdistro():
    keys = _package_xml_keys()
    declared = set().union(*keys.values())
    assert not declared & NOT_IN_ROSDISTRO, declared & NOT_IN_ROSDISTRO
    unknown = sorted(declared - set(ROSDISTRO_KEYS))
    assert not unknown, f'keys not checked against rosdistro: {unknown}'


def test_every_imported_module_is_declared_or_in_the_pip_step():
    keys = _package_xml_keys()
    run_keys = keys['depend'] | keys['exec_depend']
    pip = _pip_step()
    for module in sorted(_imported_modules(ROOT / 'scp_ros')):
        assert module in MODULE_SOURCE, f'scp_ros imports {module!r}: declare it in package.xml'
        source = MODULE_SOURCE[module]
        if source == 'pip':
            assert module in pip, f'{module} has no rosdep key: it must be in requirements-pip.txt'
        else:
            assert source in run_keys, f'scp_ros imports {module!r}: package.xml lacks {source}'
    test_keys = keys['test_depend'] | run_keys
    for module in sorted(_imported_modules(ROOT / 'test')):
        source = MODULE_SOURCE.get(module)
        if module in ('pytest', 'hypothesis'):
            source = f'python3-{module}'
        assert source is not None, f'the tests import {module!r}: declare a test_depend for it'
        assert source == 'pip' or source in test_keys, f'the tests import {module!r}: no {source}'


def test_pip_step_pins_what_requirements_pin():
    pinned = {}
    for line in (ROOT / 'requirements.txt').read_text().splitlines():
        if '==' in line and not line.startswith('#'):
            name, version = line.split('==')
            pinned[name.strip()] = version.strip()
    for line in (ROOT / 'requirements-pip.txt').read_text().splitlines():
        if '==' in line and not line.startswith('#'):
            name, version = line.split('==')
            assert pinned.get(name.strip()) == version.strip(), line


@pytest.mark.slow
def test_plain_pip_install_runs_experiment_from_another_folder(tmp_path):
    prefix = tmp_path / 'prefix'
    # a plain pip install (its own build environment, as a user's): only --prefix to keep it here
    subprocess.run([sys.executable, '-m', 'pip', 'install', '--quiet', '--no-deps',
                    '--prefix', str(prefix), str(ROOT)],
                   check=True, capture_output=True, timeout=300, cwd=tmp_path)
    purelib = Path(sysconfig.get_path('purelib', vars={'base': str(prefix)}))
    installed = sorted(p.name for p in purelib.iterdir()
                       if p.is_dir() and not p.name.endswith(('.dist-info', '__pycache__')))
    assert installed == ['scp_ros'], installed
    assert (prefix / 'share' / 'scp_ros' / 'config' / 'scp_joint.yaml').is_file()
    exe = next(
        p
        for p in (prefix / 'bin' / 'experiment', prefix / 'lib' / 'scp_ros' / 'experiment')
        if p.exists()
    )
    elsewhere = tmp_path / 'elsewhere'
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['PYTHONPATH'] = str(purelib)
    env['MPLBACKEND'] = 'Agg'
    where = subprocess.run([sys.executable, '-c', 'import scp_ros; print(scp_ros.__file__)'],
                           env=env, cwd=elsewhere, capture_output=True, text=True, check=True)
    assert where.stdout.strip().startswith(str(purelib)), where.stdout
    out = subprocess.run([sys.executable, str(exe), 'stiffness_hold', '--duration', '4',
                          '--out', str(elsewhere / 'results')], env=env, cwd=elsewhere,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert (elsewhere / 'results' / 'stiffness_hold' / 'metrics.json').is_file(), \
        sorted(str(p) for p in (elsewhere / 'results').rglob('*'))
