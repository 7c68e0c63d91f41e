"""Declared, described ROS 2 parameters for the rig nodes.

Each node keeps a table of :class:`Spec` rows whose names are the flat keys of the rig
files (``cylinder.stroke_m``, ``pid.p``, ...), so ``--params-file config/laship.yaml``
works unchanged. :func:`declare` declares every row with a ``ParameterDescriptor``
(description with the unit, a ``FloatingPointRange``/``IntegerRange`` where meaningful,
``read_only`` for structural values). A row without a default is declared by type only:
it stays unset unless a parameter file or ``-p`` gives it, and the core then reports it
missing by name (:class:`~pneumatic_rig_model.errors.ConfigError`).

:func:`flat_values` turns the node's parameters back into the flat dictionary the core's
``from_parameters`` constructors read, so a node validates a change at run time by
building the new core object from the would-be parameter set (:func:`with_changes`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from pneumatic_rig_model.errors import ConfigError
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

DOUBLE = Parameter.Type.DOUBLE
INTEGER = Parameter.Type.INTEGER
BOOL = Parameter.Type.BOOL
STRING = Parameter.Type.STRING
DOUBLES = Parameter.Type.DOUBLE_ARRAY
STRINGS = Parameter.Type.STRING_ARRAY

_TYPE_NAMES = {
    DOUBLE: 'double',
    INTEGER: 'integer',
    BOOL: 'bool',
    STRING: 'string',
    DOUBLES: 'double array',
    STRINGS: 'string array',
}


@dataclass(frozen=True)
class Spec:
    """One declared parameter.

    ``default`` None: declared by type only (unset unless given). ``minimum``/``maximum``
    become a ``FloatingPointRange`` (doubles) or ``IntegerRange`` (integers), inclusive,
    ``step`` 0. ``choices`` are listed in ``additional_constraints``.
    """

    name: str
    type: Parameter.Type
    description: str
    default: Any = None
    read_only: bool = True
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] = ()

    def descriptor(self) -> ParameterDescriptor:
        d = ParameterDescriptor(
            name=self.name,
            type=int(self.type.value),
            description=self.description,
            read_only=self.read_only,
        )
        if self.choices:
            d.additional_constraints = 'one of: ' + ', '.join(self.choices)
        if self.type == DOUBLE and (self.minimum is not None or self.maximum is not None):
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=-math.inf if self.minimum is None else float(self.minimum),
                    to_value=math.inf if self.maximum is None else float(self.maximum),
                    step=0.0,
                )
            ]
        if self.type == INTEGER and (self.minimum is not None or self.maximum is not None):
            d.integer_range = [
                IntegerRange(
                    from_value=-(2**63) if self.minimum is None else int(self.minimum),
                    to_value=2**63 - 1 if self.maximum is None else int(self.maximum),
                    step=1,
                )
            ]
        return d


def d(
    name: str,
    description: str,
    default: float | None = None,
    *,
    read_only: bool = True,
    minimum: float | None = None,
    maximum: float | None = None,
) -> Spec:
    """A double parameter."""
    return Spec(name, DOUBLE, description, default, read_only, minimum, maximum)


def s(
    name: str,
    description: str,
    default: str | None = None,
    *,
    choices: Sequence[str] = (),
    read_only: bool = True,
) -> Spec:
    """A string parameter."""
    return Spec(name, STRING, description, default, read_only, choices=tuple(choices))


def i(
    name: str,
    description: str,
    default: int | None = None,
    *,
    minimum: int | None = None,
    maximum: int | None = None,
    read_only: bool = True,
) -> Spec:
    """An integer parameter."""
    return Spec(name, INTEGER, description, default, read_only, minimum, maximum)


def b(name: str, description: str, default: bool | None = None, *, read_only: bool = True) -> Spec:
    """A bool parameter."""
    return Spec(name, BOOL, description, default, read_only)


def da(
    name: str, description: str, default: Sequence[float] | None = None, *, read_only: bool = True
) -> Spec:
    """A double-array parameter."""
    return Spec(name, DOUBLES, description, None if default is None else list(default), read_only)


def sa(
    name: str, description: str, default: Sequence[str] | None = None, *, read_only: bool = True
) -> Spec:
    """A string-array parameter."""
    return Spec(name, STRINGS, description, None if default is None else list(default), read_only)


QOS_DEPTH = i(
    'qos_depth',
    'History depth of the reliable, volatile, keep-last rig topics [messages]',
    10,
    minimum=1,
    maximum=10000,
)


def declare(node: Node, specs: Iterable[Spec]) -> None:
    """Declare every spec on ``node``; a wrong type or value from the overrides -> ConfigError.

    An empty array default is declared by type and then set to a typed empty array (rclpy
    infers a byte array from ``[]``, which would refuse the real type later).
    """
    for spec in specs:
        value: Any = spec.type if spec.default is None else spec.default
        empty_array = isinstance(value, list) and not value
        if empty_array:
            value = spec.type
        try:
            node.declare_parameter(spec.name, value, spec.descriptor())
            if empty_array:
                try:
                    node.get_parameter(spec.name)
                except ParameterUninitializedException:
                    node.set_parameters([Parameter(spec.name, spec.type, [])])
        except InvalidParameterTypeException:
            given = _override_type(node, spec.name)
            hint = ''
            if spec.type == DOUBLE and given == 'integer':
                hint = ' (write it with a decimal point, e.g. 1000.0)'
            raise ConfigError(
                node.get_fully_qualified_name(),
                spec.name,
                f'expected a {_TYPE_NAMES[spec.type]}, got {given or "another type"}{hint}',
            ) from None
        except InvalidParameterValueException as error:
            raise ConfigError(
                node.get_fully_qualified_name(),
                spec.name,
                f'value out of range ({_range_text(spec)}): {error}',
            ) from None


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


def _range_text(spec: Spec) -> str:
    low = '-inf' if spec.minimum is None else repr(spec.minimum)
    high = 'inf' if spec.maximum is None else repr(spec.maximum)
    return f'[{low}, {high}]'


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


def names(specs: Iterable[Spec]) -> frozenset[str]:
    return frozenset(spec.name for spec in specs)


__all__ = [
    'BOOL',
    'DOUBLE',
    'DOUBLES',
    'INTEGER',
    'QOS_DEPTH',
    'STRING',
    'STRINGS',
    'Spec',
    'b',
    'd',
    'da',
    'declare',
    'flat_values',
    'i',
    'names',
    's',
    'sa',
    'with_changes',
    'ParameterType',
]
