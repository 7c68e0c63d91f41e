"""Check a whole rig file without ROS: every node section against its table and the core's readers.

The nodes declare their parameters from the tables of
:mod:`pneumatic_rig.configuration.node_parameters`; this is the check the ROS-less tools run
before they use a rig, so a misspelt, missing, mistyped or implausible value is one
:class:`ConfigError` naming the file and the key:

1. every key of a node's section (with ``/**`` merged in) is a parameter the node declares,
   a shared ``/**`` key, a standard ROS parameter or under ``qos_overrides.``;
2. the core's readers build the node's objects, as the node does after declaring (their
   messages name the key);
3. every given value passes its row as the node's declare would take it (type, range,
   choices): the refusal names ``node.key``.

:func:`setpoint_range` is what the rig can follow (the stroke, the force it can make), by which
a scenario's reference is checked when it loads
(:func:`pneumatic_rig.configuration.scenario.check_setpoints`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from pneumatic_rig_model.controller import ControllerParameters
from pneumatic_rig_model.cylinder_geometry import with_datasheet_geometry
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.faults import faults_from_arrays
from pneumatic_rig_model.parameter_reader import UNKNOWN_KEY, ParameterReader, close_match
from pneumatic_rig_model.plant_parameters import PlantParameters
from pneumatic_rig_model.reference import reference_from_parameters
from pneumatic_rig_model.sensors import SensorParameters

from pneumatic_rig.configuration.node_parameters import (
    NODE_PARAMETERS,
    SHARED_PARAMETERS,
    names,
    node_spec,
)
from pneumatic_rig.configuration.rig_file import STANDARD_PARAMETERS

#: Keys every rig's ``/**`` section may hold (geometry and pressures the nodes share).
SHARED_KEYS = names(SHARED_PARAMETERS)
#: The keys each node accepts: the parameters it declares and the shared ones.
NODE_KEYS = {node: names(specs) | SHARED_KEYS for node, specs in NODE_PARAMETERS.items()}


def _is_standard(key: str) -> bool:
    return key in STANDARD_PARAMETERS or key.startswith('qos_overrides.')


def _check_node_keys(node: str, params: Mapping[str, Any], source: str) -> None:
    allowed = NODE_KEYS[node]
    # a key in a group the node has (``cylinder.strok_m``) is a misspelling of that group's keys;
    # a key of a group it does not have (``pid.p`` for the plant) belongs to another node
    groups = tuple({name.split('.', 1)[0] + '.' for name in allowed if '.' in name})
    for key in sorted(params):
        if _is_standard(key) or key in allowed:
            continue
        if key.startswith(groups):
            raise ConfigError(source, key, UNKNOWN_KEY + close_match(key, allowed))
        raise ConfigError(source, f'{node}.{key}', f'unknown key for node {node}')


def _check_node_values(node: str, params: Mapping[str, Any], source: str) -> None:
    for key in sorted(params):
        spec = node_spec(node, key)
        if spec is None:
            continue  # a standard ROS parameter
        refusal = spec.refusal(params[key])
        if refusal is not None:
            raise ConfigError(source, f'{node}.{key}', refusal)


def check_rig(
    nodes: Mapping[str, Mapping[str, Any]], *, source: str, with_reference: bool = False
) -> None:
    """Raise :class:`ConfigError` for the first problem in a rig's node sections.

    A cylinder given by its datasheet (``cylinder.bore_m``, ...) is checked as given (the
    keys), then with the areas and dead volumes derived from it, as the readers use them.
    """
    for node in NODE_PARAMETERS:
        _check_node_keys(node, nodes.get(node, {}), source)
    nodes = {
        node: with_datasheet_geometry(values, source=source) for node, values in nodes.items()
    }
    for node in NODE_PARAMETERS:
        _check_node_keys(node, nodes.get(node, {}), source)
    plant = nodes['plant_simulator']
    PlantParameters.from_parameters(plant, source=source)
    faults_from_arrays(plant, source=source)
    SensorParameters.from_parameters(plant, source=source)
    reader = ParameterReader(plant, source=source)
    reader.number('publish_rate_hz', positive=True, unit='Hz')
    for rate in ('supply_rate_hz', 'state_rate_hz'):  # 0: every sample
        reader.number(rate, 0.0, minimum=0.0, unit='Hz')
    reader.boolean('publish_only_subscribed', False)
    reader.integer('seed', 0, minimum=0)
    reader.integer('qos_depth', 10, minimum=1)
    driver = ParameterReader(nodes['valve_driver'], source=source)
    period = driver.number('pwm.period_s', positive=True, unit='s')
    pulse = driver.number('pwm.min_pulse_width_s', 0.0, minimum=0.0, unit='s')
    if pulse >= period:
        raise ConfigError(
            source, 'pwm.min_pulse_width_s', f'must be shorter than pwm.period_s ({period} s)'
        )
    driver.number('command_timeout_s', positive=True, unit='s')
    driver.refuse_unknown(('pwm.',))
    controller = dict(nodes['controller'])
    if controller.get('mode') == 'open_loop':  # the node reads open loop's law in position mode
        controller['mode'] = 'position'
    ControllerParameters.from_parameters(controller, source=source)
    if with_reference:
        reference_from_parameters(nodes['reference'], source=source, prefix='reference.')
    for node in NODE_PARAMETERS:
        _check_node_values(node, nodes.get(node, {}), source)


@dataclass(frozen=True)
class SetpointRange:
    """The setpoints a rig can follow in one mode: ``low`` to ``high`` [``unit``], inclusive."""

    low: float
    high: float
    unit: str
    #: what bounds them, for messages: ``the stroke (cylinder.stroke_m)``, ...
    what: str

    def text(self) -> str:
        return f'{self.low:g} to {self.high:g} {self.unit}'


def _stroke(params: Mapping[str, Any]) -> float | None:
    value = params.get('cylinder.stroke_m')
    return float(value) if _is_number(value) else None


def _force_limits(params: Mapping[str, Any]) -> tuple[float, float] | None:
    keys = (
        'supply_pressure_pa',
        'ambient_pressure_pa',
        'cylinder.piston_area_a_m2',
        'cylinder.piston_area_b_m2',
    )
    if not all(_is_number(params.get(key)) for key in keys):
        return None
    supply, ambient, area_a, area_b = (float(params[key]) for key in keys)
    return force_limits_n(
        max(0.0, supply - ambient), area_a, area_b, params.get('pneumatics.wiring')
    )


def force_limits_n(
    gauge_pa: float, area_a_m2: float, area_b_m2: float, wiring: str | None
) -> tuple[float, float]:
    """The net pneumatic force [N] the cylinder can make, pulling (negative) and pushing, at a
    supply of ``gauge_pa`` above ambient: ``-(p_s - p_0) A_b`` (chamber b at the supply, a
    exhausted) to ``(p_s - p_0) A_a`` (a at the supply, b exhausted), or ``(p_s - p_0)(A_a -
    A_b)`` pushing when chamber b is held at the supply (``wiring`` ``inlet_outlet_chamber_a``,
    the IPA hardware). ``rig info`` prints the same (its ``force_positive``, ``force_negative``).
    """
    held_b = wiring == 'inlet_outlet_chamber_a'
    return -gauge_pa * area_b_m2, gauge_pa * (area_a_m2 - area_b_m2 if held_b else area_a_m2)


def controller_setpoint_range(params: Mapping[str, Any], mode: str) -> tuple[float, float]:
    """The setpoints one controller accepts in ``mode`` (its own parameters), inclusive.

    Position: ``[0, cylinder.stroke_m]``; force: ``[-(p_s - p_0) A_b, (p_s - p_0) A_a]``
    (:func:`force_limits_n`; the controller's section has no ``pneumatics.wiring``, a plant
    key, so with chamber b held at the supply it accepts pushes the plant's range refuses);
    unbounded where those values are not given, and in open loop.
    """
    if mode == 'position' and (stroke := _stroke(params)) is not None:
        return 0.0, stroke
    if mode == 'force' and (limits := _force_limits(params)) is not None:
        return limits
    return -math.inf, math.inf


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def setpoint_range(nodes: Mapping[str, Mapping[str, Any]], mode: str) -> SetpointRange | None:
    """The setpoints the rig ``nodes`` can follow in ``mode``; None for open loop (u is clipped
    to [-1, 1] by the model and the node alike).

    * ``position``: ``0`` to the stroke ``cylinder.stroke_m`` [m], the end stops of the plant;
    * ``force``: the force the rig can make [N]: the net pneumatic force
      ``(p_a - p_0) A_a - (p_b - p_0) A_b`` (the controller's estimate, Faudzi eq. 1) with
      each chamber pressure between the exhaust (ambient ``p_0``, ``ambient_pressure_pa``) and
      the supply (``supply_pressure_pa``): from ``-(p_s - p_0) A_b`` (chamber b at supply,
      chamber a exhausted: pulling) to ``(p_s - p_0) A_a`` (pushing), with ``A_a``, ``A_b``
      the ``cylinder.piston_area_*_m2``; ``(p_s - p_0)(A_a - A_b)`` pushing when chamber b is
      held at the supply (``pneumatics.wiring: inlet_outlet_chamber_a``).

    A scenario's reference must stay within them. The controller node rejects a setpoint
    outside its own parameters' range (:func:`controller_setpoint_range`; it keeps the last
    valid one), which knows no wiring. The plant's values and the controller's (the same
    ``/**`` keys unless an override sets one of them apart) both count: the range is where
    both allow it.
    """
    plant = nodes.get('plant_simulator', {})
    controller = nodes.get('controller', {})
    if mode == 'position':
        strokes = [s for s in (_stroke(plant), _stroke(controller)) if s is not None]
        if not strokes:
            return None
        return SetpointRange(0.0, min(strokes), 'm', 'the stroke (cylinder.stroke_m)')
    if mode == 'force':
        limits = [f for f in (_force_limits(plant), _force_limits(controller)) if f is not None]
        if not limits:
            return None
        return SetpointRange(
            max(low for low, _ in limits),
            min(high for _, high in limits),
            'N',
            'the force the rig can make ((supply_pressure_pa - ambient_pressure_pa) x '
            'cylinder.piston_area_b_m2 pulling, x cylinder.piston_area_a_m2 pushing, x their '
            'difference with chamber b held at the supply)',
        )
    return None
