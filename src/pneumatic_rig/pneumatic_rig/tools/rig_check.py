"""Check a whole rig file without ROS: every node section through the core's readers.

The nodes declare the same keys as ROS parameters; this is the check the ROS-less tools run
before they use a rig, so a misspelt, missing, mistyped or implausible value is one
:class:`ConfigError` naming the file and the key.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from pneumatic_rig_model.controller import ControllerParameters
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.faults import faults_from_arrays
from pneumatic_rig_model.parameter_reader import ParameterReader
from pneumatic_rig_model.plant_parameters import PlantParameters
from pneumatic_rig_model.reference import reference_from_parameters
from pneumatic_rig_model.sensors import SensorParameters

from .rig_file import STANDARD_PARAMETERS

#: Keys every rig's ``/**`` section may hold (geometry and pressures the nodes share).
SHARED_PREFIXES = ('cylinder.', 'supply_pressure_pa', 'ambient_pressure_pa')
#: Node-level keys that no core reader consumes (rates, seeds, QoS).
NODE_KEYS = {
    'plant_simulator': ('publish_rate_hz', 'publish_only_subscribed', 'seed', 'qos_depth'),
    'valve_driver': ('command_timeout_s', 'qos_depth'),
    'controller': ('publish_only_subscribed', 'qos_depth'),
    'reference': ('publish_rate_hz', 'qos_depth'),
}
#: Key prefixes each node's core objects read (and refuse unknown keys under).
NODE_PREFIXES = {
    'plant_simulator': (
        'integration_step_s',
        'gas.',
        'load.',
        'pneumatics.',
        'valve_a.',
        'valve_b.',
        'flow_control_a.',
        'flow_control_b.',
        'friction.',
        'initial.',
        'sensors.',
        'faults.',
    ),
    'valve_driver': ('pwm.',),
    'controller': ('pid.', 'sample_period_s', 'mode', 'duty_cycle_law'),
    'reference': ('reference.',),
}


def _check_node_keys(node: str, params: Mapping[str, Any], source: str) -> None:
    allowed = NODE_KEYS[node] + NODE_PREFIXES[node] + SHARED_PREFIXES
    for key in sorted(params):
        if key in STANDARD_PARAMETERS or key.startswith('qos_overrides.'):
            continue
        if not key.startswith(allowed):
            raise ConfigError(source, f'{node}.{key}', f'unknown key for node {node}')


def check_rig(
    nodes: Mapping[str, Mapping[str, Any]], *, source: str, with_reference: bool = False
) -> None:
    """Raise :class:`ConfigError` for the first problem in a rig's node sections."""
    for node in NODE_KEYS:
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
    ControllerParameters.from_parameters(nodes['controller'], source=source)
    if with_reference:
        reference_from_parameters(nodes['reference'], source=source, prefix='reference.')
