"""
The schema of the params file: every section, listed here explicitly, and checks against it.

Each section is a list of :class:`~scp_ros.config.spec.Spec` kept next to the code it configures;
this module gathers them, so one schema serves the nodes (which declare their parameters from it)
and every offline tool, and both accept and refuse the same files with the same messages.
"""
from __future__ import annotations

from typing import Any, Iterable, Mapping

from .node_sections import NODE_SECTIONS
from .spec import check_against, COMMON, ParamError, Spec
from ..control.kappa_estimator import KAPPA
from ..control.model import MODEL
from ..control.mpc import MPC
from ..control.reference_predictor import PREDICTION
from ..hardware.bridge import BRIDGE
from ..hardware.serial_link import SERIAL
from ..identification.bench import BENCH
from ..safety.layer import check_values, SAFETY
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


def schema() -> dict[str, Spec]:
    """Return the whole schema: every parameter of the params file by dotted name."""
    return SPECS


def validate(values: Mapping[str, Any], where: str = '',
             allowed: Iterable[str] | None = None) -> dict[str, Any]:
    """Check every value against the schema; unknown names and bad values raise ParamError."""
    specs = SPECS if allowed is None else {n: SPECS[n] for n in allowed if n in SPECS}
    return check_against(specs, values, where, known=SPECS)


def defaults(sections: Iterable[str] | None = None) -> dict[str, Any]:
    """Return the schema's default values, optionally only of some sections ('': top level)."""
    wanted = None if sections is None else set(sections)
    return {n: s.default for n, s in SPECS.items() if wanted is None or s.section in wanted}


def cross_check(values: Mapping[str, Any], where: str = '') -> None:
    """Relations between parameters that single ranges cannot express."""
    at = f' in {where}' if where else ''
    if ('model.T_max' in values and 'model.T_amb' in values
            and values['model.T_max'] <= values['model.T_amb']):
        raise ParamError(f"parameter 'model.T_max'{at}: {values['model.T_max']} must be above "
                         f"model.T_amb = {values['model.T_amb']}")
    if 'safety.R' in values:
        check_values(values, where)
