"""
The colcon build of the package and the install tree ``ros2 run`` relies on.

Colcon (from PyPI) builds the package into a temporary workspace; the install tree is checked as
`ros2 run scp_ros <exe>` uses it on a real Jazzy install.
"""
import ast
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow     # a colcon build
ROOT = Path(__file__).resolve().parents[1]


def executables() -> list[str]:
    """Names in setup.py's EXECUTABLES dict, read without running setup.py."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and getattr(node.targets[0], 'id', '') == 'EXECUTABLES':
            return [k.value for k in node.value.keys]
    raise AssertionError('setup.py has no EXECUTABLES dict')


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'scp_ros'
    src.mkdir(parents=True)
    for name in ('package.xml', 'setup.py', 'setup.cfg', 'README.md', 'LICENSE'):
        if (ROOT / name).exists():
            shutil.copy(ROOT / name, src / name)
    for name in ('resource', 'config', 'scp_ros'):
        shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns('__pycache__'))
    colcon = Path(sys.executable).parent / 'colcon'
    proc = subprocess.run([str(colcon), 'build', '--base-paths', 'src'], cwd=ws,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws / 'install'


def test_every_executable_is_in_lib_scp_ros(install):
    names = executables()
    assert {'simulate'} <= set(names)
    for name in names:
        exe = install / 'scp_ros' / 'lib' / 'scp_ros' / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe


def test_resource_index_package_xml_and_config(install):
    share = install / 'scp_ros' / 'share'
    assert (share / 'ament_index' / 'resource_index' / 'packages' / 'scp_ros').is_file()
    assert (share / 'scp_ros' / 'package.xml').is_file() and (
        share / 'scp_ros' / 'LICENSE'
    ).is_file()
    shipped = sorted(p.name for p in (ROOT / 'config').glob('*.yaml'))
    assert (
        shipped
        and sorted(p.name for p in (share / 'scp_ros' / 'config').glob('*.yaml')) == shipped
    )


def test_installed_executable_runs_and_finds_its_share(install, tmp_path):
    site = next((install / 'scp_ros' / 'lib').glob('python3*/site-packages'))
    env = {**os.environ, 'PYTHONPATH': str(site), 'AMENT_PREFIX_PATH': str(install / 'scp_ros'),
           'MPLBACKEND': 'Agg'}
    exe = install / 'scp_ros' / 'lib' / 'scp_ros' / 'simulate'
    proc = subprocess.run(
        [str(exe), '--duration', '4', '--out', str(tmp_path)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / 'simulate.png').is_file()
    code = ('from scp_ros.config.loader import default_config_path; print(default_config_path())')
    out = subprocess.run([sys.executable, '-c', code], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert str(install) in out.stdout
