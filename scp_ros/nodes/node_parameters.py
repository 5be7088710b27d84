"""ROS parameters declared from the schema: descriptions, ranges, typos refused by name."""
from __future__ import annotations

import dataclasses
import sys
from typing import Any, Callable, Iterable

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..config.schema import cross_check, for_joint, joint_of, ROBOT_WIDE, SPECS, validate
from ..config.spec import cli_parameters, cli_value, ParamError, Spec, unknown_message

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
    if spec.type is list:   # declared typed: an empty list has no type of its own
        d.type = ParameterType.PARAMETER_STRING_ARRAY
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    return d


class SchemaParameters:
    """
    Declares a node's parameters from the schema and keeps their validated values.

    Values come from the params file / command line overrides, validated by the schema (so an
    int where a float is expected is accepted, a string is refused with the parameter's name;
    with ``joints``, each joint also has its own copy ``<joint>.<name>`` of the node's keys);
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
        where = f"node '{node.get_name()}'"
        # Every override (params file, --ros-args -p) arrives declared without a descriptor
        # (GuardedNode sets automatically_declare_parameters_from_overrides): take its value,
        # refuse what the schema does not know, and declare the node's own again, described.
        overrides: dict[str, Any] = {}
        for name, parameter in node.get_parameters_by_prefix('').items():
            if name in ROS_BUILTIN_PARAMETERS:
                continue
            if not name.startswith('qos_overrides.'):
                # an empty list in a params file comes untyped: the parser cannot type it
                overrides[name] = ([] if parameter.type_ == Parameter.Type.NOT_SET
                                   else parameter.value)
            node.undeclare_parameter(name)
        # a -p value of the wrong type for a key a params file sets is dropped by rcl for the
        # file's (the node ran on it silently): each is checked as given
        joints = tuple(overrides.get('joints') or ())
        for name, text in cli_parameters(sys.argv).items():
            if name not in ROS_BUILTIN_PARAMETERS and not name.startswith('qos_overrides.'):
                validate({name: cli_value(text)}, f'{where} (-p {name}:={text})', joints=joints)
        checked = validate(overrides, where)
        self.joints: tuple[str, ...] = tuple(checked.get('joints', ()))
        self.specs = {n: s for n, s in SPECS.items() if s.section in wanted}
        self.values: dict[str, Any] = {}
        for name, spec in self.specs.items():
            self._declare(name, spec, checked.get(name, spec.default))
        # each joint's own value of every sectioned key of this node (``elbow.mpc.weight_du``)
        # but the node's own settings, which are the robot's
        for joint in self.joints:
            for name, spec in self.specs.items():
                if spec.section and name not in ROBOT_WIDE:
                    self._declare(f'{joint}.{name}', spec,
                                  checked.get(f'{joint}.{name}', self.values[name]))
        cross_check({**self.values, 'joints': self.joints}, where)
        node.add_on_set_parameters_callback(self._on_set)

    def _declare(self, name: str, spec: Spec, value: Any) -> None:
        self.values[name] = value
        ros_value = list(value) if spec.type is list else value
        self.node.declare_parameter(name, ros_value, _descriptor(spec), ignore_override=True)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def joint_names(self) -> tuple[str, ...]:
        """Return the joints this node serves: ``joints``, or ``(joint_name,)``."""
        return self.joints or (self.values.get('joint_name', SPECS['joint_name'].default),)

    def joint_values(self, joint: str) -> dict[str, Any]:
        """Return one joint's values, its own keys on the shared ones, as a single joint."""
        return for_joint({**self.values, 'joints': self.joints}, joint)

    def _spec_of(self, name: str) -> Spec | None:
        joint, base = joint_of(name, self.joints)
        spec = self.specs.get(base)
        if spec is None or (joint is not None and (not spec.section or base in ROBOT_WIDE)):
            return None
        return spec

    def _on_set(self, params) -> SetParametersResult:
        changed = {}
        for p in params:
            spec = self._spec_of(p.name)
            if spec is None:
                if p.name in ROS_BUILTIN_PARAMETERS:
                    continue
                return SetParametersResult(successful=False,
                                           reason=unknown_message(p.name, '', self.values))
            if not spec.dynamic:
                return SetParametersResult(
                    successful=False, reason=f"parameter '{p.name}' is structural (read-only)")
            try:
                changed[p.name] = dataclasses.replace(spec, name=p.name).check(p.value)
            except ParamError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        try:
            cross_check({**self.values, **changed, 'joints': self.joints})
        except ParamError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.values.update(changed)
        if changed and self.on_change is not None:
            self.on_change(changed)
        return SetParametersResult(successful=True)
