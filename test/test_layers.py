"""
The package's layers: no module imports from a layer above its own.

Bottom to top: ``units``/``config.spec``/``layouts``/``compiled`` (what everything shares), then
the ROS-free core (``control``, ``safety``, ``hardware``, ``sim``, ``identification``), then the
schema and the loader that gather every section, the offline experiments, the ROS nodes and the
executables. The safety layer must stand on its own: it imports nothing of the controller, the
simulator or the hardware path it guards. Imports under ``if TYPE_CHECKING:`` are type hints,
not dependencies, and are not counted.
"""
import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / 'scp_ros'

RANK = {'units': 0, 'layouts': 0, 'config.spec': 0, 'compiled': 0, 'control': 1, 'safety': 1,
        'hardware': 2,
        'sim': 3, 'identification': 4, 'config': 5, 'experiments': 6, 'nodes': 7, 'cli': 8}
# layers that may use only the bottom layer and themselves
SELF_CONTAINED = {'control', 'safety'}


def layer_of(module: str) -> str:
    """Return the layer key of a dotted module name inside scp_ros ('' for scp_ros itself)."""
    parts = module.split('.')[1:]
    if parts[:2] == ['config', 'spec']:
        return 'config.spec'
    return parts[0] if parts else ''


def modules():
    for path in sorted(PACKAGE.rglob('*.py')):
        parts = path.relative_to(PACKAGE.parent).with_suffix('').parts
        name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
        yield name, path


def runtime_imports(name: str, path: Path):
    """Yield (line, imported scp_ros module) for every import not under ``if TYPE_CHECKING``."""
    tree = ast.parse(path.read_text())
    package = name if path.name == '__init__.py' else name.rsplit('.', 1)[0]
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and 'TYPE_CHECKING' in ast.unparse(node.test):
            skip.update(id(n) for b in node.body for n in ast.walk(b))
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split('.')[:len(package.split('.')) - node.level + 1]
                target = '.'.join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ''
            if target.split('.')[0] != 'scp_ros':
                continue
            for alias in node.names:   # `from . import model` imports the module scp_ros.x.model
                sub = f'{target}.{alias.name}'
                is_module = (PACKAGE.parent / Path(*sub.split('.'))).with_suffix('.py').is_file()
                yield node.lineno, sub if is_module else target
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split('.')[0] == 'scp_ros':
                    yield node.lineno, alias.name


@pytest.mark.parametrize('name,path', list(modules()), ids=lambda x: str(x))
def test_no_import_from_a_layer_above(name, path):
    mine = layer_of(name)
    if mine in ('', 'units'):
        assert not list(runtime_imports(name, path))
        return
    rank = RANK[mine]
    for line, target in runtime_imports(name, path):
        theirs = layer_of(target)
        if theirs == mine:
            continue
        assert theirs in RANK, f'{path.name}:{line} imports {target}, which belongs to no layer'
        assert RANK[theirs] <= rank, (f'{name} (layer {mine}) imports {target} (layer {theirs}, '
                                      f'above it) at line {line}')
        if mine in SELF_CONTAINED:
            assert RANK[theirs] == 0, (f'{name} imports {target} at line {line}: the {mine} '
                                       'layer uses only the bottom layer')


def test_the_rule_catches_an_upward_import(tmp_path, monkeypatch):
    """The check itself: a control module importing a node is reported."""
    bad = tmp_path / 'scp_ros' / 'control'
    bad.mkdir(parents=True)
    (bad / 'leak.py').write_text('from ..nodes.runtime import run\n')
    monkeypatch.setattr(__import__(__name__), 'PACKAGE', tmp_path / 'scp_ros')
    with pytest.raises(AssertionError, match='above it'):
        test_no_import_from_a_layer_above('scp_ros.control.leak', bad / 'leak.py')


@pytest.mark.parametrize('module', ['scp_ros.config.loader', 'scp_ros.nodes.setpoint',
                                    'scp_ros.nodes.recorder', 'scp_ros.nodes.plant_sim'])
def test_what_runs_no_compiled_arithmetic_does_not_load_the_compiler(module):
    """
    Reading params and the nodes without a compiled step leave numba out (~150 MB a process).

    Only the controller's and the safety layer's modules compile (scp_ros/compiled.py).
    """
    import subprocess
    import sys
    code = f'import sys, {module}; sys.exit("numba" in sys.modules)'
    assert subprocess.run([sys.executable, '-c', code], cwd=PACKAGE.parent).returncode == 0


def test_a_package_with_nowhere_to_cache_compiles_and_says_so(monkeypatch, capsys):
    """Installed read-only with no writable cache, numba refuses cache=True: compile anyway."""
    import numba
    from scp_ros import compiled as compiled_module
    real = numba.njit

    def no_cache(signature, cache=False, **options):
        if cache:
            raise RuntimeError("cannot cache function 'f': no locator available for file 'x.py'")
        return real(signature, cache=False, **options)
    monkeypatch.setattr(compiled_module, 'njit', no_cache)
    monkeypatch.setattr(compiled_module, '_warned', [])

    @compiled_module.compiled('float64(float64)')
    def twice(x):
        return 2.0 * x
    assert twice(1.5) == 3.0
    assert 'NUMBA_CACHE_DIR' in capsys.readouterr().err
