"""
Loading a joint's ROS 2 params file into validated values and typed views.

The params file has the ROS 2 form: ``/**: ros__parameters: {...}`` for what every node shares
(``model``, ``plant``, ``mpc``, ...) and ``<node_name>: ros__parameters: {...}`` per node.
Nested keys flatten to dotted names (``model.C_th``), exactly as ROS 2 names them.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import sys
import sysconfig
from typing import Any, Iterable, Mapping

import yaml

from .schema import cross_check, defaults, for_joint, validate
from .spec import ParamError
from ..control.model import ModelParams
from ..sim.plant_params import PlantParams


def flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """``{'model': {'C_th': 7.8}}`` -> ``{'model.C_th': 7.8}`` (ROS 2 naming of nested keys)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def _read_document(path: Path) -> Mapping[str, Any]:
    try:
        doc = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise ParamError(f'params file {path} does not exist') from None
    except (OSError, UnicodeDecodeError) as exc:     # a directory, unreadable, not text
        raise ParamError(f'params file {path} cannot be read: {exc}') from None
    except yaml.YAMLError as exc:
        raise ParamError(f'params file {path} is not valid YAML: {exc}') from None
    if not isinstance(doc, Mapping):
        raise ParamError(f'params file {path}: expected a mapping of node names to '
                         'ros__parameters')
    return doc


def read_params_file(path: str | Path, node_names: Iterable[str] = ()) -> dict[str, Any]:
    """
    Read a ROS 2 params file: the ``/**`` section, then each named node's section on top.

    Returns flat, unvalidated values. Sections of other nodes are ignored here (their keys are
    still checked by :func:`validate_file`).
    """
    path = Path(path)
    doc = _read_document(path)
    flat: dict[str, Any] = {}
    for section in ('/**', *node_names):
        entry = doc.get(section)
        if entry is None:
            continue
        if not isinstance(entry, Mapping) or 'ros__parameters' not in entry:
            raise ParamError(f"params file {path}: section '{section}' has no "
                             "'ros__parameters' mapping")
        flat.update(flatten(entry['ros__parameters'] or {}))
    return flat


@dataclass(frozen=True)
class JointConfig:
    """A validated params file: every value (flat, defaults filled in) and the typed sections."""

    values: dict[str, Any]
    source: str

    @property
    def model(self) -> ModelParams:
        return ModelParams.from_values(self.values)

    @property
    def plant(self) -> PlantParams:
        return PlantParams.from_values(self.values)

    @property
    def sample_time(self) -> float:
        return 1.0 / self.values['sample_rate']

    def section(self, name: str) -> dict[str, Any]:
        """Values of one section with the section prefix stripped (``mpc.N_p`` -> ``N_p``)."""
        prefix = name + '.'
        return {k[len(prefix):]: v for k, v in self.values.items() if k.startswith(prefix)}

    def joint_names(self) -> tuple[str, ...]:
        """Return the joints served: ``joints``, or ``(joint_name,)`` for a single joint."""
        return tuple(self.values['joints']) or (self.values['joint_name'],)

    def for_joint(self, joint: str) -> 'JointConfig':
        """Return one joint's config (its own keys on the shared ones) as a single joint."""
        return JointConfig(for_joint(self.values, joint), f'{self.source} [joint {joint}]')

    def with_values(self, **changes: Any) -> 'JointConfig':
        """Return a copy with some dotted values replaced ('__' stands for '.': plant__seed=3)."""
        upd = validate({k.replace('__', '.'): v for k, v in changes.items()}, 'override',
                       joints=self.values['joints'])
        merged = {**self.values, **upd}
        cross_check(merged, 'override')
        return JointConfig(merged, self.source)


def default_config_path() -> Path:
    """
    Find the shipped ``config/scp_joint.yaml``.

    Looked for in the source tree, the ament index (colcon install), or
    ``<prefix>/share/scp_ros/config`` of a plain ``pip install`` (venv, ``--user``, ``--prefix``).
    """
    here = Path(__file__).resolve().parents[1]  # the scp_ros package
    relative = Path('share') / 'scp_ros' / 'config' / 'scp_joint.yaml'
    candidates = [here.parent / 'config' / 'scp_joint.yaml']
    try:
        from ament_index_python.packages import get_package_share_directory
        share = Path(get_package_share_directory('scp_ros'))
        candidates.append(share / 'config' / 'scp_joint.yaml')
    except Exception:  # noqa: BLE001 - no ament index: the other places
        pass
    # pip puts data_files under the install prefix: <prefix>/lib/pythonX.Y/site-packages/scp_ros
    candidates += [parent / relative for parent in here.parents]
    candidates += [Path(p) / relative for p in (sysconfig.get_path('data'), sys.prefix)]
    for c in candidates:
        if c.is_file():
            return c
    raise ParamError('cannot find config/scp_joint.yaml (looked in the source tree, the ament '
                     f'index and {sys.prefix}/share/scp_ros/config); pass --config FILE')


def validate_file(path: str | Path) -> None:
    """Check every section of a params file (all nodes), so a typo anywhere is caught."""
    path = Path(path)
    doc = _read_document(path)
    shared = doc.get('/**')
    joints = ()
    if isinstance(shared, Mapping) and 'ros__parameters' in shared:
        joints = validate(flatten(shared['ros__parameters'] or {}),
                          f'{path} [/**]').get('joints', ())
    for section, entry in doc.items():
        if isinstance(entry, Mapping) and 'ros__parameters' in entry:
            validate(flatten(entry['ros__parameters'] or {}), f'{path} [{section}]', joints=joints)


def load_config(path: str | Path | None = None, node_names: Iterable[str] = (),
                overrides: Mapping[str, Any] | None = None) -> JointConfig:
    """Load and validate a params file into a :class:`JointConfig` (defaults for missing keys)."""
    path = Path(path) if path is not None else default_config_path()
    validate_file(path)
    raw = read_params_file(path, node_names)
    values = {**defaults(), **validate(raw, str(path))}
    if overrides:
        values.update(validate(overrides, 'override', joints=values['joints']))
    cross_check(values, str(path))
    return JointConfig(values, str(path))
