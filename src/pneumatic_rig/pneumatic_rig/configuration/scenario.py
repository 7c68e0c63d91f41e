"""Scenario files (``config/scenarios/<name>.yaml``): one run of a rig.

Format::

    scenario:
      description: LASHIP step of 10 mm (Locateli Fig. 6-10)
      rig: laship                 # a rig file name in config/, or a path (relative to this file)
      duration_s: 15.0
      mode: position              # position | force | open_loop (u = the reference, no controller)
      reference:                  # the reference node's parameters (pneumatic_rig_model.reference)
        kind: step
        initial_value: 0.070
        final_value: 0.080
        step_time_s: 3.0
      overrides:                  # optional: rig parameters per node, nested or dotted
        controller: {pid.p: 800.0}
      faults:                     # optional: timed faults (pneumatic_rig_model.faults)
        - {kind: valve_stuck_closed, target: b, start_s: 5.0, end_s: 8.0}
      paper:                      # optional: the paper's figures for `pneumatic-rig validate`
        source: Locateli Fig. 8
        steady_state_error_m: {max: 3.0e-4}
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.faults import Fault, faults_from_parameters, faults_to_parameters
from pneumatic_rig_model.parameter_reader import ParameterReader
from pneumatic_rig_model.reference import Profile, reference_from_parameters

from pneumatic_rig.configuration.rig_check import check_rig
from pneumatic_rig.configuration.rig_file import (
    NODE_NAMES,
    check_groups,
    config_directory,
    expected_mapping,
    find_config_file,
    flatten,
    load_rig_file,
    read_yaml_file,
    resolve_rig_file,
)

SCENARIO_MODES = ('position', 'force', 'open_loop')
_SCENARIO_KEYS = {
    'description',
    'rig',
    'duration_s',
    'mode',
    'reference',
    'overrides',
    'paper',
    'faults',
}


@dataclass
class Scenario:
    """A loaded scenario: the rig's parameters per node with the overrides applied."""

    name: str
    path: Path
    description: str
    rig_path: Path
    duration_s: float
    mode: str
    reference: Profile
    reference_parameters: dict[str, Any]  # flat, 'reference.' prefix
    nodes: dict[
        str, dict[str, Any]
    ]  # node name -> flat parameters (with /** merged and overrides applied)
    paper: dict[str, Any] = field(default_factory=dict)
    faults: list[Fault] = field(default_factory=list)


def scenario_directory() -> Path:
    return config_directory() / 'scenarios'


def available_scenarios() -> list[str]:
    return sorted(path.stem for path in scenario_directory().glob('*.yaml'))


def resolve_scenario(name_or_path: str) -> Path:
    """A scenario name from ``config/scenarios/`` or a path -> the file."""
    found = find_config_file(name_or_path, scenario_directory())
    if found is None:
        known = ', '.join(available_scenarios())
        raise ConfigError(
            name_or_path, '<scenario>', f'no such scenario file or name (known: {known})'
        )
    return found


def load_scenario(name_or_path: str) -> Scenario:
    """Load and validate a scenario; a problem is one :class:`ConfigError` naming file and key."""
    path = resolve_scenario(name_or_path)
    source = str(path)
    document = read_yaml_file(path)
    if not isinstance(document, Mapping):
        raise ConfigError(
            source, '<top level>', expected_mapping('a mapping with one key, scenario', document)
        )
    if set(document) != {'scenario'}:
        raise ConfigError(source, '<top level>', 'expected one key, scenario, holding a mapping')
    body = document['scenario']
    if not isinstance(body, Mapping):
        raise ConfigError(source, 'scenario', expected_mapping('a mapping', body))
    for key in body:
        if key not in _SCENARIO_KEYS:
            raise ConfigError(
                source,
                f'scenario.{key}',
                f'unknown key (known: {", ".join(sorted(_SCENARIO_KEYS))})',
            )
    flat = flatten(
        {k: v for k, v in body.items() if k in ('duration_s', 'mode', 'rig', 'description')},
        source=source,
        prefix='scenario.',
    )
    reader = ParameterReader(flat, source=source, prefix='scenario.')
    rig_name = body.get('rig')
    if not isinstance(rig_name, str):
        raise ConfigError(source, 'scenario.rig', 'expected a rig file name (e.g. laship) or path')
    relative = path.parent / rig_name
    rig_path = relative if relative.is_file() else resolve_rig_file(rig_name)
    nodes = load_rig_file(rig_path)
    overrides = body.get('overrides', {}) or {}
    if not isinstance(overrides, Mapping):
        raise ConfigError(
            source,
            'scenario.overrides',
            expected_mapping('a mapping of node names to parameters', overrides),
        )
    for node, values in overrides.items():
        if node not in NODE_NAMES:
            raise ConfigError(
                source,
                f'scenario.overrides.{node}',
                f'unknown node (known: {", ".join(NODE_NAMES)})',
            )
        where = f'scenario.overrides.{node}'
        if not isinstance(values, Mapping):
            raise ConfigError(source, where, expected_mapping('a mapping of parameters', values))
        flat = flatten(values, source=source)
        check_groups(flat, node, source=source, where=f'{where}.')
        nodes[node].update(flat)
    reference_tree = body.get('reference')
    if not isinstance(reference_tree, Mapping):
        raise ConfigError(
            source,
            'scenario.reference',
            expected_mapping(
                'a mapping (kind: step | multi_step | sine | multi_sine | ramp, ...)',
                reference_tree,
            ),
        )
    reference_parameters = flatten(reference_tree, source=source, prefix='reference.')
    profile = reference_from_parameters(reference_parameters, source=source, prefix='reference.')
    nodes['reference'].update(reference_parameters)
    mode = reader.choice('mode', SCENARIO_MODES)
    if mode != 'open_loop':
        nodes['controller']['mode'] = mode
    check_rig(
        nodes,
        source=f'{rig_path} (with the overrides of {source})' if overrides else str(rig_path),
    )
    faults = faults_from_parameters(body.get('faults', []) or [], source=source)
    if faults:  # the graph's plant_simulator applies them from its parameters
        nodes['plant_simulator'].update(faults_to_parameters(faults))
    paper = body.get('paper', {}) or {}
    if not isinstance(paper, Mapping):
        raise ConfigError(source, 'scenario.paper', expected_mapping('a mapping', paper))
    return Scenario(
        name=path.stem,
        path=path,
        description=str(body.get('description', '')),
        rig_path=rig_path,
        duration_s=reader.number('duration_s', positive=True, unit='s'),
        mode=mode,
        reference=profile,
        reference_parameters=reference_parameters,
        nodes=nodes,
        paper=dict(paper),
        faults=faults,
    )
