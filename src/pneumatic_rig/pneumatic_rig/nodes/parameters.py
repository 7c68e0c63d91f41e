"""The ROS side of the rig nodes' parameters: declared and described from their tables.

The tables are ROS-free (:mod:`pneumatic_rig.configuration.node_parameters`, one
:class:`~pneumatic_rig.configuration.node_parameters.ParameterSpec` row per parameter, named
by the flat keys of the rig files, so ``--params-file config/laship.yaml`` works unchanged).
Here :func:`descriptor` makes a row's ``ParameterDescriptor`` (description with the unit, a
``FloatingPointRange``/``IntegerRange`` where meaningful, ``read_only`` for structural
values) and :func:`declare` declares every row. A row without a default is declared by type
only: it stays unset unless a parameter file or ``-p`` gives it, and the core then reports it
missing by name (:class:`~pneumatic_rig_model.errors.ConfigError`).

:func:`flat_values` turns the node's parameters back into the flat dictionary the core's
``from_parameters`` constructors read, so a node validates a change at run time by
building the new core object from the would-be parameter set (:func:`with_changes`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

from pneumatic_rig_model.errors import ConfigError
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..configuration import node_parameters as NP
from ..configuration.node_parameters import ParameterSpec as Spec
from ..configuration.node_parameters import names

DOUBLE = Parameter.Type.DOUBLE
INTEGER = Parameter.Type.INTEGER
BOOL = Parameter.Type.BOOL
STRING = Parameter.Type.STRING
DOUBLES = Parameter.Type.DOUBLE_ARRAY
STRINGS = Parameter.Type.STRING_ARRAY

#: ``ParameterSpec.kind`` -> the rclpy parameter type it is declared as.
PARAMETER_TYPES: dict[str, Parameter.Type] = {
    NP.DOUBLE: DOUBLE,
    NP.INTEGER: INTEGER,
    NP.BOOL: BOOL,
    NP.STRING: STRING,
    NP.DOUBLE_ARRAY: DOUBLES,
    NP.STRING_ARRAY: STRINGS,
}


def parameter_type(spec: Spec) -> Parameter.Type:
    """The rclpy type ``spec`` is declared as."""
    return PARAMETER_TYPES[spec.kind]


def descriptor(spec: Spec) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of ``spec``.

    ``minimum``/``maximum`` become a ``FloatingPointRange`` (doubles) or ``IntegerRange``
    (integers), inclusive, ``step`` 0; ``choices`` are listed in ``additional_constraints``.
    """
    kind = parameter_type(spec)
    d = ParameterDescriptor(
        name=spec.name,
        type=int(kind.value),
        description=spec.description,
        read_only=spec.read_only,
    )
    if spec.choices:
        d.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if kind == DOUBLE and spec.has_range:
        d.floating_point_range = [
            FloatingPointRange(
                from_value=-math.inf if spec.minimum is None else float(spec.minimum),
                to_value=math.inf if spec.maximum is None else float(spec.maximum),
                step=0.0,
            )
        ]
    if kind == INTEGER and spec.has_range:
        d.integer_range = [
            IntegerRange(
                from_value=-(2**63) if spec.minimum is None else int(spec.minimum),
                to_value=2**63 - 1 if spec.maximum is None else int(spec.maximum),
                step=1,
            )
        ]
    return d


def declare(node: Node, specs: Iterable[Spec]) -> None:
    """Declare every spec on ``node``; a wrong type or value from the overrides -> ConfigError.

    rclpy refuses a wrong type or a value out of range; a string outside the row's choices
    is refused here, as the rig check does (:meth:`Spec.refusal`). An empty array default is
    declared by type and then set to a typed empty array (rclpy infers a byte array from
    ``[]``, which would refuse the real type later).
    """
    source = node.get_fully_qualified_name()
    for spec in specs:
        kind = parameter_type(spec)
        value: Any = kind if spec.default is None else spec.default
        if isinstance(value, tuple):
            value = list(value)
        empty_array = isinstance(value, list) and not value
        if empty_array:
            value = kind
        try:
            parameter = node.declare_parameter(spec.name, value, descriptor(spec))
            if empty_array:
                try:
                    node.get_parameter(spec.name)
                except ParameterUninitializedException:
                    node.set_parameters([Parameter(spec.name, kind, [])])
        except InvalidParameterTypeException:
            given = _override_type(node, spec.name)
            hint = ''
            if kind == DOUBLE and given == 'integer':
                hint = ' (write it with a decimal point, e.g. 1000.0)'
            raise ConfigError(
                source,
                spec.name,
                f'expected a {spec.type_name}, got {given or "another type"}{hint}',
            ) from None
        except InvalidParameterValueException as error:
            raise ConfigError(
                source, spec.name, f'value out of range ({spec.range_text()}): {error}'
            ) from None
        if spec.choices and parameter.type_ == Parameter.Type.STRING:
            refusal = spec.refusal(parameter.value)
            if refusal is not None:
                raise ConfigError(source, spec.name, refusal)


def _override_type(node: Node, name: str) -> str:
    overrides = getattr(node, '_parameter_overrides', {})
    parameter = overrides.get(name)
    if parameter is None:
        return ''
    return {
        Parameter.Type.INTEGER: 'integer',
        Parameter.Type.DOUBLE: 'double',
        Parameter.Type.STRING: 'string',
        Parameter.Type.BOOL: 'bool',
    }.get(parameter.type_, parameter.type_.name.lower())


def _plain(value: Any) -> Any:
    if isinstance(value, (list, tuple)) or hasattr(value, 'tolist'):
        return [v if isinstance(v, str) else float(v) for v in value]
    return value


def flat_values(node: Node, specs: Iterable[Spec]) -> dict[str, Any]:
    """The set parameters of ``specs`` as ``{name: python value}`` (unset ones left out)."""
    flat: dict[str, Any] = {}
    for spec in specs:
        try:
            parameter = node.get_parameter(spec.name)
        except ParameterUninitializedException:
            continue
        if parameter.type_ == Parameter.Type.NOT_SET:
            continue
        flat[spec.name] = _plain(parameter.value)
    return flat


def with_changes(current: Mapping[str, Any], changes: Iterable[Parameter]) -> dict[str, Any]:
    """``current`` with the would-be values of ``changes`` applied (NOT_SET removes a key)."""
    merged = dict(current)
    for parameter in changes:
        if parameter.type_ == Parameter.Type.NOT_SET:
            merged.pop(parameter.name, None)
        else:
            merged[parameter.name] = _plain(parameter.value)
    return merged


__all__ = [
    'BOOL',
    'DOUBLE',
    'DOUBLES',
    'INTEGER',
    'PARAMETER_TYPES',
    'STRING',
    'STRINGS',
    'Spec',
    'declare',
    'descriptor',
    'flat_values',
    'names',
    'parameter_type',
    'with_changes',
]
