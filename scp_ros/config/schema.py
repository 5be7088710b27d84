"""
The schema of the params file: every section, listed here explicitly, and checks against it.

Each section is a list of :class:`~scp_ros.config.spec.Spec` kept next to the code it configures;
this module gathers them, so one schema serves the nodes (which declare their parameters from it)
and every offline tool, and both accept and refuse the same files with the same messages.
"""
from __future__ import annotations

import dataclasses
import re
from typing import Any, Iterable, Mapping

from .node_sections import NODE_SECTIONS
from .spec import check_against, COMMON, ParamError, Spec, unknown_message
from ..control.kappa_settings import KAPPA
from ..control.model import MODEL
from ..control.mpc_settings import MPC
from ..control.reference_predictor import PREDICTION
from ..hardware.bridge import BRIDGE
from ..hardware.serial_link import SERIAL
from ..identification.bench import BENCH
from ..safety.parameters import check_values, SAFETY
from ..sim.firmware_rig import FIRMWARE
from ..sim.plant_params import PLANT
from ..sim.virtual_device import VIRTUAL_DEVICE

SECTIONS: tuple[list[Spec], ...] = (
    COMMON, MODEL, PLANT, MPC, KAPPA, PREDICTION, SAFETY, BRIDGE, SERIAL, VIRTUAL_DEVICE,
    FIRMWARE, BENCH, NODE_SECTIONS)


def _collect(sections: Iterable[list[Spec]]) -> dict[str, Spec]:
    specs: dict[str, Spec] = {}
    for section in sections:
        for spec in section:
            if spec.name in specs:
                raise RuntimeError(f'parameter {spec.name} is declared twice')
            specs[spec.name] = spec
    return specs


SPECS = _collect(SECTIONS)
# the nodes' own settings (timeouts, start-up, backend, paths): one per node, so one for the
# whole robot, never a joint's own
ROBOT_WIDE = frozenset(spec.name for spec in NODE_SECTIONS)
JOINT_NAME = re.compile(r'[A-Za-z][A-Za-z0-9_]*')


def schema() -> dict[str, Spec]:
    """Return the whole schema: every parameter of the params file by dotted name."""
    return SPECS


def joint_of(name: str, joints: Iterable[str]) -> tuple[str | None, str]:
    """Split ``'elbow.plant.seed'`` into ``('elbow', 'plant.seed')`` when ``elbow`` is a joint."""
    head, _, rest = name.partition('.')
    return (head, rest) if rest and head in joints else (None, name)


def check_joint_names(joints: Iterable[str], where: str = '') -> None:
    """Refuse joint names that are not ROS name tokens, repeat, or collide with a section."""
    at = f' in {where}' if where else ''
    taken = {spec.section or spec.name for spec in SPECS.values()}
    seen: set[str] = set()
    for j in joints:
        if not JOINT_NAME.fullmatch(j) or j in taken or j in seen:
            why = ('repeated' if j in seen else 'the name of a parameter section' if j in taken
                   else 'not a ROS name token [A-Za-z][A-Za-z0-9_]*')
            raise ParamError(f"parameter 'joints'{at}: joint {j!r} is {why}")
        seen.add(j)


def validate(values: Mapping[str, Any], where: str = '',
             allowed: Iterable[str] | None = None,
             joints: Iterable[str] = ()) -> dict[str, Any]:
    """
    Check every value against the schema; unknown names and bad values raise ParamError.

    ``J.name`` with ``J`` one of the joints (``values['joints']`` if given, else ``joints``) is
    checked as ``name``: a joint's own value of a shared key. The top-level keys (``joints``,
    ``joint_name``, ``sample_rate``) and the nodes' own sections (:data:`ROBOT_WIDE`) are the
    robot's, never a joint's.
    """
    specs = SPECS if allowed is None else {n: SPECS[n] for n in allowed if n in SPECS}
    joints = tuple(SPECS['joints'].check(values['joints'], where)) if 'joints' in values \
        else tuple(joints)
    check_joint_names(joints, where)
    shared = {n: v for n, v in values.items() if joint_of(n, joints)[0] is None}
    out = check_against(specs, shared, where, known=SPECS)
    for name, value in values.items():
        joint, base = joint_of(name, joints)
        if joint is None:
            continue
        spec = specs.get(base)
        if base in ROBOT_WIDE:
            at = f' in {where}' if where else ''
            raise ParamError(f"parameter '{name}'{at}: {base} is a setting of the node, one for "
                             'the whole robot: set it in the shared section, not for joint '
                             f"'{joint}'")
        if spec is None or not spec.section:
            own = [f'{joint}.{n}' for n in specs if SPECS[n].section and n not in ROBOT_WIDE]
            raise ParamError(unknown_message(name, where, own))
        out[name] = dataclasses.replace(spec, name=name).check(value, where)
    return out


def for_joint(values: Mapping[str, Any], joint: str) -> dict[str, Any]:
    """
    Return the values of one joint: the shared ones with its own on top, as a single joint.

    ``joint_name`` becomes ``joint`` and ``joints`` empty, so everything below the nodes sees
    one joint, as in a single-joint params file.
    """
    joints = tuple(values.get('joints', ()))
    if not joints:
        if joint != values.get('joint_name'):
            raise ParamError(f"joint '{joint}' is not served: joints is empty and joint_name "
                             f"is {values.get('joint_name')!r}")
        return dict(values)
    if joint not in joints:
        raise ParamError(f"joint '{joint}' is not one of joints {list(joints)}")
    out = {n: v for n, v in values.items() if joint_of(n, joints)[0] is None}
    out.update({base: v for n, v in values.items()
                for j, base in [joint_of(n, joints)] if j == joint})
    out['joint_name'], out['joints'] = joint, ()
    return out


def defaults(sections: Iterable[str] | None = None) -> dict[str, Any]:
    """Return the schema's default values, optionally only of some sections ('': top level)."""
    wanted = None if sections is None else set(sections)
    return {n: s.default for n, s in SPECS.items() if wanted is None or s.section in wanted}


def cross_check(values: Mapping[str, Any], where: str = '') -> None:
    """Relations between parameters that single ranges cannot express, for every joint."""
    joints = tuple(values.get('joints', ()))
    if joints:
        for joint in joints:
            _cross_check_joint(for_joint(values, joint), f'{where} [joint {joint}]'.strip())
    else:
        _cross_check_joint(values, where)


def _cross_check_joint(values: Mapping[str, Any], where: str) -> None:
    at = f' in {where}' if where else ''
    if ('model.T_max' in values and 'model.T_amb' in values
            and values['model.T_max'] <= values['model.T_amb']):
        raise ParamError(f"parameter 'model.T_max'{at}: {values['model.T_max']} must be above "
                         f"model.T_amb = {values['model.T_amb']}")
    if 'safety.R' in values:
        check_values(values, where)
