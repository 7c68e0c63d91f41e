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
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pneumatic_rig_model.controller import ControllerParameters
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.faults import faults_from_arrays
from pneumatic_rig_model.parameter_reader import UNKNOWN_KEY, ParameterReader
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
            raise ConfigError(source, key, UNKNOWN_KEY)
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
    """Raise :class:`ConfigError` for the first problem in a rig's node sections."""
    for node in NODE_PARAMETERS:
        _check_node_keys(node, nodes.get(node, {}), source)
    plant = nodes['plant_simulator']
    PlantParameters.from_parameters(plant, source=source)
    faults_from_arrays(plant, source=source)
    SensorParameters.from_parameters(plant, source=source)
    reader = ParameterReader(plant, source=source)
    reader.number('publish_rate_hz', positive=True, unit='Hz')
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
