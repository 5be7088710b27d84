"""
The ament linters a ROS 2 Python package runs (ament_flake8, ament_pep257).

Both run with their default configuration, over the package, its tests and the benchmarks, each
in a process of its own: flake8 forks its checkers, and a fork of a test worker that has run
ROS nodes and compiled code (threads, native handles) is not a safe place to collect garbage.
"""
from pathlib import Path
import subprocess
import sys

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATHS = [str(ROOT / p) for p in ('scp_ros', 'test', 'benchmarks', 'setup.py')]


def run_linter(module: str) -> subprocess.CompletedProcess:
    """Run ``module``'s ``main`` over :data:`PATHS` in a fresh interpreter."""
    code = f'import sys; from {module} import main; sys.exit(main(argv=sys.argv[1:]))'
    return subprocess.run([sys.executable, '-c', code, *PATHS], capture_output=True, text=True,
                          timeout=900, cwd=ROOT)


@pytest.mark.linter
def test_flake8():
    result = run_linter('ament_flake8.main')
    assert result.returncode == 0, f'flake8 errors:\n{result.stdout[-5000:]}{result.stderr}'


@pytest.mark.linter
def test_pep257():
    result = run_linter('ament_pep257.main')
    assert result.returncode == 0, f'docstring style errors:\n{result.stdout[-5000:]}'
