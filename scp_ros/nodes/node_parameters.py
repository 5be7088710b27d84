"""ROS parameters declared from the schema: descriptions, ranges, typos refused by name."""
from __future__ import annotations

from typing import Any, Callable, Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.node import Node

from ..config.schema import cross_check, schema, SPECS
from ..config.spec import ParamError, Spec, unknown_message

# Parameters rclpy itself owns; never reported as unknown.
ROS_BUILTIN_PARAMETERS = ('use_sim_time', 'start_type_description_service')


def _descriptor(spec: Spec) -> ParameterDescriptor:
    d = ParameterDescriptor(description=f'{spec.description} [{spec.allowed()}]',
                            read_only=not spec.dynamic)
    if spec.type is float and spec.min is not None and spec.max is not None:
        d.floating_point_range = [FloatingPointRange(from_value=float(spec.min),
                                                     to_value=float(spec.max), step=0.0)]
    elif spec.type is int and spec.min is not None and spec.max is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.min), to_value=int(spec.max), step=0)]
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    return d


class SchemaParameters:
    """
    Declares a node's parameters from the schema and keeps their validated values.

    Values come from the params file / command line overrides, validated by the schema (so an
    int where a float is expected is accepted, a string is refused with the parameter's name);
    any override that names no known parameter stops the node (the node must be created with
    ``automatically_declare_parameters_from_overrides``, as :class:`GuardedNode` is). Dynamic
    parameters can be changed with ``ros2 param set``; each change is validated, then
    ``on_change`` is called.
    """

    def __init__(self, node: Node, sections: Iterable[str],
                 on_change: Callable[[dict[str, Any]], None] | None = None):
        self.node = node
        self.on_change = on_change
        wanted = set(sections)
        specs = schema()
        where = f"node '{node.get_name()}'"
        # Every override (params file, --ros-args -p) arrives declared without a descriptor
        # (GuardedNode sets automatically_declare_parameters_from_overrides): take its value,
        # refuse what the schema does not know, and declare the node's own again, described.
        overrides: dict[str, Any] = {}
        for name, parameter in node.get_parameters_by_prefix('').items():
            if name in ROS_BUILTIN_PARAMETERS:
                continue
            if name not in specs and not name.startswith('qos_overrides.'):
                raise ParamError(unknown_message(name, where, SPECS))
            overrides[name] = parameter.value
            node.undeclare_parameter(name)
        self.specs = {n: s for n, s in specs.items() if s.section in wanted}
        self.values: dict[str, Any] = {}
        for name, spec in self.specs.items():
            value = spec.check(overrides[name], where) if name in overrides else spec.default
            self.values[name] = value
            node.declare_parameter(name, value, _descriptor(spec), ignore_override=True)
        cross_check(self.values, where)
        node.add_on_set_parameters_callback(self._on_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _on_set(self, params) -> SetParametersResult:
        changed = {}
        for p in params:
            spec = self.specs.get(p.name)
            if spec is None:
                if p.name in ROS_BUILTIN_PARAMETERS:
                    continue
                return SetParametersResult(successful=False,
                                           reason=unknown_message(p.name, '', SPECS))
            if not spec.dynamic:
                return SetParametersResult(
                    successful=False, reason=f"parameter '{p.name}' is structural (read-only)")
            try:
                changed[p.name] = spec.check(p.value)
            except ParamError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        try:
            cross_check({**self.values, **changed})
        except ParamError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.values.update(changed)
        if changed and self.on_change is not None:
            self.on_change(changed)
        return SetParametersResult(successful=True)
