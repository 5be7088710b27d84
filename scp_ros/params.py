"""
Parameters: the schema of the joint's params file, its loader and typed views.

One schema (name, type, range, unit, description) for every key of the joint's params file, a
loader for ROS 2 params files, and typed objects built from the flat values.

The params file has the ROS 2 form: ``/**: ros__parameters: {...}`` for what every node shares
(``model``, ``plant``, ``mpc``, ...) and ``<node_name>: ros__parameters: {...}`` per node.
Nested keys flatten to dotted names (``model.C_th``), exactly as ROS 2 names them. Nodes declare
their parameters from the same schema (see :mod:`scp_ros.nodes.common`), so an offline tool and
a node accept and refuse the same files with the same messages.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from pathlib import Path
import sys
import sysconfig
from typing import Any, Iterable, Mapping

import yaml

POSITIVE = 1e-12  # smallest value accepted where a quantity must be strictly positive


class ParamError(ValueError):
    """A parameter is unknown, of the wrong type or out of range; the message names it."""


@dataclass(frozen=True)
class Spec:
    """
    One parameter: dotted name, Python type, default, inclusive range, unit, description.

    ``dynamic`` parameters may be changed at run time (``ros2 param set``); the others are
    structural and read-only once a node has started.
    """

    name: str
    type: type  # noqa: A003 - the field names mirror a ROS parameter descriptor
    default: Any
    description: str
    unit: str = ''
    min: float | None = None  # noqa: A003 - as type
    max: float | None = None  # noqa: A003 - as type
    choices: tuple[str, ...] | None = None
    dynamic: bool = False

    @property
    def section(self) -> str:
        return self.name.split('.', 1)[0] if '.' in self.name else ''

    def allowed(self) -> str:
        """Human-readable statement of what values are allowed."""
        if self.choices is not None:
            return 'one of ' + ', '.join(repr(c) for c in self.choices)
        if self.type is bool:
            return 'true or false'
        if self.type is str:
            return 'a string'
        lo = '-inf' if self.min is None else f'{self.min:g}'
        hi = 'inf' if self.max is None else f'{self.max:g}'
        unit = f' {self.unit}' if self.unit else ''
        kind = ('an integer' if self.type is int
                else 'a number' if self.type is float else 'a string')
        return f'{kind} in [{lo}, {hi}]{unit}'

    def check(self, value: Any, where: str = '') -> Any:
        """Return ``value`` converted to this spec's type, or raise :class:`ParamError`."""
        at = f' in {where}' if where else ''
        bad = ParamError(f"parameter '{self.name}'{at}: {value!r} is not allowed; "
                         f'expected {self.allowed()} ({self.description})')
        if self.type is bool:
            if not isinstance(value, bool):
                raise bad
            return value
        if self.type is str:
            if not isinstance(value, str) or (self.choices is not None
                                              and value not in self.choices):
                raise bad
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if self.type is int:
            if isinstance(value, float):
                raise bad
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise bad
        if ((self.min is not None and value < self.min)
                or (self.max is not None and value > self.max)):
            raise bad
        return value


def _f(name, default, unit, lo, hi, description, dynamic=False):
    return Spec(name, float, default, description, unit, lo, hi, dynamic=dynamic)


def _i(name, default, lo, hi, description, dynamic=False):
    return Spec(name, int, default, description, '', lo, hi, dynamic=dynamic)


def _b(name, default, description, dynamic=False):
    return Spec(name, bool, default, description, dynamic=dynamic)


def _s(name, default, choices, description, dynamic=False):
    return Spec(name, str, default, description, choices=choices, dynamic=dynamic)


COMMON = [
    Spec('joint_name', str, 'scp_joint', 'name of the joint in joint_states and trajectories'),
    _f('sample_rate', 25.0, 'Hz', 0.1, 2000.0,
       'DAQ sample rate; the controller steps once per sample'),
]

# Controller's nominal model (Table I with the fixes of the design notes), SI units.
MODEL = [
    _f('model.R', 3.4, 'ohm', POSITIVE, 1e4, 'electrical resistance of one bundle'),
    _f('model.C_th', 7.81, 'J/degC', POSITIVE, 1e5, 'thermal mass of one bundle'),
    _f('model.lambda', 0.651, 'W/degC', POSITIVE, 1e3, 'heat conductivity to ambient (with fans)'),
    _f('model.b', 176.49, 'N s/m', 0.0, 1e6, 'damping coefficient of one bundle'),
    _f('model.k', 319.0, 'N/m', POSITIVE, 1e7, 'spring coefficient of one bundle at ambient'),
    _f('model.kappa', 3.0, 'N/(m degC)', -1e4, 1e4,
       'change of bundle stiffness per degC; maps joint stiffness to the temperature sum'),
    _f('model.c', 0.0798, 'N/degC', POSITIVE, 1e3, 'temperature effect on bundle force'),
    _f('model.r', 0.025, 'm', POSITIVE, 10.0, 'pulley radius'),
    _f('model.J', 1.2e-4, 'kg m^2', POSITIVE, 1e3, 'joint moment of inertia'),
    _f('model.T_amb', 25.0, 'degC', -50.0, 100.0, 'ambient temperature'),
    _f('model.T_max', 80.0, 'degC', -50.0, 400.0, 'maximum working temperature of a bundle'),
    _f('model.V_supply', 30.0, 'V', POSITIVE, 1e4, 'supply voltage switched by the PWM stage'),
    _f('model.P_max', 75.0, 'W', POSITIVE, 1e5, 'hardware power limit per bundle'),
]

# Simulator's truth model: factors on the nominal model plus the effects the model leaves out.
PLANT = [
    _b('plant.nominal', False, 'truth plant equals the linear model: every mismatch, load and '
       'sensor imperfection off (for tests)'),
    _i('plant.seed', 0, 0, 2**31 - 1, 'seed of every random source of the simulator'),
    _f('plant.kappa', 3.0, 'N/(m degC)', -1e4, 1e4, 'true change of bundle stiffness per degC'),
    _f('plant.x0', 0.010, 'm', 0.0, 10.0, 'pretension elongation of each bundle at theta = 0'),
    *[_f(f'plant.scale.{p}', 1.0, '', POSITIVE, 100.0, f'truth/model factor on {p} (both bundles)')
      for p in ('R', 'C_th', 'lambda', 'b', 'k', 'c', 'J')],
    _f('plant.mismatch.C_th', 1.08, '', POSITIVE, 100.0, 'extra factor on C_th of bundle 2'),
    _f('plant.mismatch.lambda', 0.90, '', POSITIVE, 100.0, 'extra factor on lambda of bundle 2'),
    _f('plant.mismatch.R', 1.05, '', POSITIVE, 100.0, 'extra factor on R of bundle 2'),
    _f('plant.mismatch.c', 0.93, '', POSITIVE, 100.0, 'extra factor on c of bundle 2'),
    _f('plant.gravity.tip_mass', 0.010, 'kg', 0.0, 100.0, 'point mass at the arm tip'),
    _f('plant.gravity.arm_mass', 0.005, 'kg', 0.0, 100.0, 'mass of the uniform arm'),
    _f('plant.gravity.arm_length', 0.1, 'm', 0.0, 100.0, 'arm length (theta = 0 is horizontal)'),
    _f('plant.convection_beta', 0.002, '1/degC', 0.0, 1.0,
       'convection rises as lambda (1 + beta dT)'),
    _i('plant.encoder_counts_per_rev', 2048, 1, 2**30, 'encoder resolution'),
    _f('plant.ir.lag_s', 0.10, 's', 0.0, 100.0, 'first-order lag of the IR temperature sensors'),
    _f('plant.ir.noise_sigma_c', 0.15, 'degC', 0.0, 100.0, 'white noise on IR readings'),
    _f('plant.ir.resolution_c', 0.02, 'degC', 0.0, 100.0, 'IR reading resolution (0: none)'),
    _i('plant.pwm_bits', 10, 0, 32, 'PWM resolution in bits (0: no quantisation)'),
    _f('plant.theta_init', 0.0, 'rad', -math.pi, math.pi, 'initial joint angle'),
]

SPECS: dict[str, Spec] = {}


def register(specs: Iterable[Spec]) -> None:
    """Add a section's specs to the schema (each module that owns a section calls this once)."""
    for spec in specs:
        if spec.name in SPECS and SPECS[spec.name] != spec:
            raise RuntimeError(f'parameter {spec.name} registered twice with different specs')
        SPECS[spec.name] = spec


register(COMMON + MODEL + PLANT)

# Modules that own a section of the schema and register it on import.
SECTION_MODULES = ('scp_ros.bridge', 'scp_ros.bench_params', 'scp_ros.firmware_rig',
                   'scp_ros.kappa_estimator', 'scp_ros.mpc', 'scp_ros.reference_predictor',
                   'scp_ros.nodes.parameters', 'scp_ros.safety', 'scp_ros.serial_link',
                   'scp_ros.virtual_device')


def schema() -> dict[str, Spec]:
    """Return the whole schema, with every section-owning module imported."""
    import importlib
    for name in SECTION_MODULES:
        importlib.import_module(name)
    return SPECS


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


def validate(values: Mapping[str, Any], where: str = '',
             allowed: Iterable[str] | None = None) -> dict[str, Any]:
    """Check every value against the schema; unknown names and bad values raise ParamError."""
    specs = schema()
    names = specs if allowed is None else set(allowed)
    out: dict[str, Any] = {}
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None or name not in names:
            raise ParamError(unknown_message(name, where))
        out[name] = spec.check(value, where)
    return out


def unknown_message(name: str, where: str = '') -> str:
    """Error text for an unknown parameter, with the closest known names as a hint."""
    import difflib
    at = f' in {where}' if where else ''
    close = difflib.get_close_matches(name, list(schema()), n=3, cutoff=0.6)
    hint = f'; did you mean {", ".join(close)}?' if close else ''
    return f"unknown parameter '{name}'{at}{hint}"


def defaults(sections: Iterable[str] | None = None) -> dict[str, Any]:
    """Return the schema's default values, optionally only of some sections ('': top level)."""
    wanted = None if sections is None else set(sections)
    return {n: s.default for n, s in schema().items() if wanted is None or s.section in wanted}


def cross_check(values: Mapping[str, Any], where: str = '') -> None:
    """Relations between parameters that single ranges cannot express."""
    at = f' in {where}' if where else ''
    if ('model.T_max' in values and 'model.T_amb' in values
            and values['model.T_max'] <= values['model.T_amb']):
        raise ParamError(f"parameter 'model.T_max'{at}: {values['model.T_max']} must be above "
                         f"model.T_amb = {values['model.T_amb']}")
    if 'safety.R' in values:
        # the safety layer's own limits against model.* (scp_ros.safety registers the section)
        from .safety import check_values
        check_values(values, where)


@dataclass(frozen=True)
class ModelParams:
    """The controller's nominal model of one bundle pair and the joint (SI units, degC)."""

    R: float
    C_th: float
    lam: float  # 'lambda' in the params file
    b: float
    k: float
    kappa: float
    c: float
    r: float
    J: float
    T_amb: float
    T_max: float
    V_supply: float
    P_max: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'ModelParams':
        get = {**defaults(['model']), **values}
        return cls(**{f.name: get['model.' + ('lambda' if f.name == 'lam' else f.name)]
                      for f in dataclasses.fields(cls)})

    def replace(self, **changes: float) -> 'ModelParams':
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class BundleTruth:
    """True parameters of one bundle in the simulator."""

    R: float
    C_th: float
    lam: float
    b: float
    k0: float
    c: float


@dataclass(frozen=True)
class PlantParams:
    """The simulator's truth: per-bundle parameters, load, convection and sensor models."""

    bundles: tuple[BundleTruth, BundleTruth]
    J: float
    r: float
    kappa: float
    x0: float
    gravity_torque: float  # N m at theta = 0 (times cos theta); negative pulls theta down
    convection_beta: float
    T_amb: float
    V_supply: float
    encoder_counts_per_rev: int
    ir_lag_s: float
    ir_noise_sigma_c: float
    ir_resolution_c: float
    pwm_bits: int
    seed: int
    nominal: bool
    theta_init: float

    @classmethod
    def from_values(cls, values: Mapping[str, Any],
                    model: ModelParams | None = None) -> 'PlantParams':
        v = {**defaults(['model', 'plant']), **values}
        m = model or ModelParams.from_values(v)
        nominal = v['plant.nominal']
        s = {p: (1.0 if nominal else v[f'plant.scale.{p}'])
             for p in ('R', 'C_th', 'lambda', 'b', 'k', 'c', 'J')}
        mm = {p: (1.0 if nominal else v[f'plant.mismatch.{p}'])
              for p in ('C_th', 'lambda', 'R', 'c')}
        b1 = BundleTruth(R=m.R * s['R'], C_th=m.C_th * s['C_th'], lam=m.lam * s['lambda'],
                         b=m.b * s['b'], k0=m.k * s['k'], c=m.c * s['c'])
        b2 = dataclasses.replace(b1, R=b1.R * mm['R'], C_th=b1.C_th * mm['C_th'],
                                 lam=b1.lam * mm['lambda'], c=b1.c * mm['c'])
        g = 9.80665
        L = v['plant.gravity.arm_length']
        gravity = -g * L * (v['plant.gravity.tip_mass'] + 0.5 * v['plant.gravity.arm_mass'])
        return cls(
            bundles=(b1, b2), J=m.J * s['J'], r=m.r,
            kappa=0.0 if nominal else v['plant.kappa'], x0=v['plant.x0'],
            gravity_torque=0.0 if nominal else gravity,
            convection_beta=0.0 if nominal else v['plant.convection_beta'],
            T_amb=m.T_amb, V_supply=m.V_supply,
            encoder_counts_per_rev=v['plant.encoder_counts_per_rev'],
            ir_lag_s=0.0 if nominal else v['plant.ir.lag_s'],
            ir_noise_sigma_c=0.0 if nominal else v['plant.ir.noise_sigma_c'],
            ir_resolution_c=0.0 if nominal else v['plant.ir.resolution_c'],
            pwm_bits=0 if nominal else v['plant.pwm_bits'],
            seed=v['plant.seed'], nominal=nominal, theta_init=v['plant.theta_init'],
        )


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

    def with_values(self, **changes: Any) -> 'JointConfig':
        """Return a copy with some dotted values replaced ('__' stands for '.': plant__seed=3)."""
        upd = validate({k.replace('__', '.'): v for k, v in changes.items()}, 'override')
        merged = {**self.values, **upd}
        cross_check(merged, 'override')
        return JointConfig(merged, self.source)


def default_config_path() -> Path:
    """
    Find the shipped ``config/scp_joint.yaml``.

    Looked for in the source tree, the ament index (colcon install), or
    ``<prefix>/share/scp_ros/config`` of a plain ``pip install`` (venv, ``--user``, ``--prefix``).
    """
    here = Path(__file__).resolve().parent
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
    for section, entry in _read_document(path).items():
        if isinstance(entry, Mapping) and 'ros__parameters' in entry:
            validate(flatten(entry['ros__parameters'] or {}), f'{path} [{section}]')


def load_config(path: str | Path | None = None, node_names: Iterable[str] = (),
                overrides: Mapping[str, Any] | None = None) -> JointConfig:
    """Load and validate a params file into a :class:`JointConfig` (defaults for missing keys)."""
    path = Path(path) if path is not None else default_config_path()
    validate_file(path)
    raw = read_params_file(path, node_names)
    values = {**defaults(), **validate(raw, str(path))}
    if overrides:
        values.update(validate(overrides, 'override'))
    cross_check(values, str(path))
    return JointConfig(values, str(path))
