"""
The ament linters a ROS 2 Python package runs (ament_flake8, ament_pep257).

Both run with their default configuration, over the package, its tests and the benchmarks.
"""
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PATHS = [str(ROOT / p) for p in ('scp_ros', 'test', 'benchmarks', 'setup.py')]


@pytest.mark.linter
def test_flake8():
    from ament_flake8.main import main_with_errors
    rc, errors = main_with_errors(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors[:50])


@pytest.mark.linter
def test_pep257():
    from ament_pep257.main import main
    assert main(argv=PATHS) == 0, 'docstring style errors (see the output above)'
