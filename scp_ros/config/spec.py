"""
What a parameter is: name, type, range, unit and description, and the check of a value.

Every section of the params file is a list of :class:`Spec` defined next to the code that uses
it (``MODEL`` in :mod:`scp_ros.control.model`, ``SAFETY`` in
:mod:`scp_ros.safety.parameters`, ...); :mod:`scp_ros.config.schema` lists them all. This
module is the bottom layer: it imports nothing of the package.
"""
from __future__ import annotations

from dataclasses import dataclass
import difflib
import math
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
    structural and read-only once a node has started. ``type`` ``list`` is a list of strings
    (a ROS string array), read-only.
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
        if self.type is list:
            return 'a list of strings'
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
        if self.type is list:
            if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) for x in value):
                raise bad
            return tuple(value)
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


def real(name, default, unit, lo, hi, description, dynamic=False) -> Spec:
    """Return a float parameter with an inclusive range and a unit."""
    return Spec(name, float, default, description, unit, lo, hi, dynamic=dynamic)


def integer(name, default, lo, hi, description, dynamic=False) -> Spec:
    """Return an integer parameter with an inclusive range."""
    return Spec(name, int, default, description, '', lo, hi, dynamic=dynamic)


def flag(name, default, description, dynamic=False) -> Spec:
    """Return a boolean parameter."""
    return Spec(name, bool, default, description, dynamic=dynamic)


def unknown_message(name: str, where: str = '', known: Iterable[str] = ()) -> str:
    """Error text for an unknown parameter, with the closest ``known`` names as a hint."""
    at = f' in {where}' if where else ''
    close = difflib.get_close_matches(name, list(known), n=3, cutoff=0.6)
    hint = f'; did you mean {", ".join(close)}?' if close else ''
    return f"unknown parameter '{name}'{at}{hint}"


def check_against(specs: Mapping[str, Spec], values: Mapping[str, Any], where: str = '',
                  known: Mapping[str, Spec] | None = None) -> dict[str, Any]:
    """
    Check each value against ``specs`` by name and return them converted.

    A name not in ``specs`` raises :class:`ParamError` with the closest names of ``known``
    (default: ``specs``) as a hint.
    """
    out: dict[str, Any] = {}
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            raise ParamError(unknown_message(name, where, specs if known is None else known))
        out[name] = spec.check(value, where)
    return out


def defaults_of(specs: Iterable[Spec]) -> dict[str, Any]:
    """Return the default value of each spec by dotted name."""
    return {s.name: s.default for s in specs}


# The top-level keys every node shares.
COMMON = [
    Spec('joint_name', str, 'scp_joint', 'name of the joint in joint_states and trajectories'),
    Spec('joints', list, (), 'the joints this graph serves, in the order of every array topic; '
         'each may override any shared key in a section of its own name; empty: one joint named '
         'joint_name on the single-joint topics'),
    real('sample_rate', 25.0, 'Hz', 0.1, 2000.0,
         'DAQ sample rate; the controller steps once per sample'),
]


def cli_value(text: str) -> Any:
    """
    Read a ``-p NAME:=VALUE`` value as the ROS arguments read it (YAML).

    ``3`` is an int, ``3.0`` a float, ``[a, b]`` a list, ``abc`` text; what YAML cannot read
    stays the text it is.
    """
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def cli_parameters(argv: Iterable[str]) -> dict[str, str]:
    """
    Return the ``-p`` / ``--param`` ``NAME:=VALUE`` items of the ROS arguments in ``argv``.

    By name, a ``node:`` prefix dropped, the values as text; only inside ``--ros-args`` (up to
    ``--`` or the next ``--ros-args``).
    """
    out: dict[str, str] = {}
    inside, take = False, False
    for arg in argv:
        if arg == '--ros-args':
            inside, take = True, False
        elif inside and arg == '--':
            inside = False
        elif inside and arg in ('-p', '--param'):
            take = True
        elif take:
            take = False
            name, sep, value = arg.partition(':=')
            if sep:
                out[name.rsplit(':', 1)[-1]] = value
    return out
