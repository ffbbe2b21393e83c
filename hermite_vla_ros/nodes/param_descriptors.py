"""rclpy ``ParameterDescriptor``\\ s from the parameter schema, and the declaration every node
makes at start-up.

:func:`declare_node_parameters` reads the node's parameter overrides (the platform YAML of
``--params-file``, ``-p`` arguments, ``parameter_overrides=``), validates them all as one
:class:`~hermite_vla_ros.config.StackConfig` (a bad key or value raises ``ConfigError`` on one
line before anything else starts), then declares each parameter of the node's schema
(:mod:`hermite_vla_ros.node_params`) with its effective value and a descriptor carrying the
description, the range (``FloatingPointRange`` / ``IntegerRange``, the closed hull of the
bounds; for arrays, per item), the allowed values in words (``additional_constraints``, exact
about open bounds and finiteness) and ``read_only``. ``ros2 param describe`` shows them; rclpy
itself refuses a run-time set of a read-only parameter and, for a scalar number, one outside
the range. A parameter whose value is unset (``None``) or an empty list is declared as an
empty array of its type.
"""
from __future__ import annotations

import math
import sys
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from hermite_vla_ros.config import StackConfig, from_ros_parameters
from hermite_vla_ros.config_schema import to_mapping
from hermite_vla_ros.node_params import NodeSchema
from vla_contracts.param_schema import ParamSpec

INT64_MAX = 2**63 - 1
_SCALAR = {bool: Parameter.Type.BOOL, int: Parameter.Type.INTEGER,
           float: Parameter.Type.DOUBLE, str: Parameter.Type.STRING}
_ARRAY = {bool: Parameter.Type.BOOL_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
          float: Parameter.Type.DOUBLE_ARRAY, str: Parameter.Type.STRING_ARRAY}


def ros_type(spec: ParamSpec) -> Parameter.Type:
    """The ROS parameter type of ``spec`` (``Literal``, ``Any`` with a string default and a
    ``dict`` of ``role=button`` items are strings)."""
    scalar = spec.scalar_hint
    if scalar not in _SCALAR:
        scalar = str
    return (_ARRAY if spec.is_list else _SCALAR)[scalar]


def _range(spec: ParamSpec) -> dict[str, Any]:
    """The descriptor's closed range: the hull of the schema bounds (an open bound of an
    integer moves in by one; a missing one is the type's extreme)."""
    rule, scalar = spec.rule, spec.scalar_hint
    lo, hi = rule.lower, rule.upper
    if scalar not in (int, float) or (lo is None and hi is None) or rule.one_of is not None:
        return {}
    if scalar is int:
        lo_i = (-INT64_MAX - 1 if lo is None
                else math.ceil(lo) if rule.ge is not None else math.floor(lo) + 1)
        hi_i = (INT64_MAX if hi is None
                else math.floor(hi) if rule.le is not None else math.ceil(hi) - 1)
        return {"integer_range": [IntegerRange(from_value=lo_i, to_value=hi_i, step=1)]}
    return {"floating_point_range": [FloatingPointRange(
        from_value=-sys.float_info.max if lo is None else float(lo),
        to_value=sys.float_info.max if hi is None else float(hi), step=0.0)]}


def descriptor(spec: ParamSpec, read_only: bool) -> ParameterDescriptor:
    """The rclpy descriptor of ``spec``."""
    allowed = spec.allowed
    return ParameterDescriptor(
        name=spec.name, type=ros_type(spec).value, description=spec.description,
        additional_constraints=allowed if allowed else "", read_only=read_only, **_range(spec))


def _flat(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Nested sections -> dotted keys (every leaf kept, None and empty lists too)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict):
            out.update(_flat(value, name))
        else:
            out[name] = value
    return out


def _ros_value(value: Any) -> Any:
    if isinstance(value, dict):  # teleop.buttons: role -> button
        return ",".join(f"{k}={v}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return list(value)
    return value


def declare_node_parameters(node: Node, schema: NodeSchema) -> tuple[StackConfig, dict[str, Any]]:
    """Validate the overrides of ``node`` and declare its schema's parameters.

    Returns:
        (the StackConfig, the flat parameters: the overrides with the effective values of
        every declared parameter, the node's own ones as ROS values: ``teleop.buttons`` as
        ``role=button,...``).

    Raises:
        ConfigError: a bad key or value anywhere in the parameter file, on one line naming it.
    """
    overrides = {name: p.value for name, p in node._parameter_overrides.items()}
    cfg = from_ros_parameters(overrides, f"{schema.node} parameters")
    effective = _flat(to_mapping(cfg))
    effective.update({k: _ros_value(v) for k, v in schema.extra_values(overrides).items()})
    flat = {**overrides, **effective}
    declared, empty = [], []
    for spec in schema.specs():
        value = _ros_value(flat.get(spec.name, spec.default))
        d = descriptor(spec, schema.read_only(spec))
        if value is None or value == []:
            empty.append((Parameter(spec.name, ros_type(spec), []), d))
        else:
            declared.append((spec.name, value, d))
    node.declare_parameters("", declared, ignore_override=True)
    _declare_empty_arrays(node, empty)
    return cfg, flat


def _declare_empty_arrays(node: Node, params: list[tuple[Parameter, ParameterDescriptor]]) -> None:
    """Declare typed empty arrays (an unset ``X | None`` tuple is one too).

    ``declare_parameters`` infers an empty list's type as a byte array, and a parameter
    declared with only its type has no value, which makes rclpy's ``get_parameters`` service
    answer nothing for any request naming it (``ros2 param dump`` would show nothing). rclpy's
    own declaration step takes the typed value and its descriptor as given.
    """
    for param_, d in params:
        if node.has_parameter(param_.name):
            raise ValueError(f"parameter {param_.name!r} declared twice")
        node._declare_parameter_common([param_], {param_.name: d})
