"""One table per node: the nodes declare it, the rig check applies it, the docs show it.

The tables are :mod:`pneumatic_rig.configuration.node_parameters` (ROS-free). Checked here:
each node declares exactly its table (names, types, read-only, ranges, choices); the rig
check accepts every key a node declares and refuses a value out of its row as the node
does; the core's readers bound each key as its row does; ``docs/PARAMETERS.md`` is the
generated text.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pneumatic_rig.configuration import node_parameters as NP
from pneumatic_rig.configuration.parameter_docs import COMMAND, parameters_markdown
from pneumatic_rig.configuration.rig_check import check_rig
from pneumatic_rig.configuration.rig_file import STANDARD_PARAMETERS, load_rig_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig_model.controller import ControllerParameters
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.parameter_reader import ParameterReader
from pneumatic_rig_model.pid import PidGains
from pneumatic_rig_model.plant_parameters import PlantParameters
from pneumatic_rig_model.sensors import SensorParameters

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / 'config'
LASHIP = CONFIG / 'laship.yaml'
RIGS = (LASHIP, CONFIG / 'ipa.yaml')
#: What the reference node needs besides the rig file (the rig files leave the profile to
#: the scenarios).
STEP = {
    'reference.kind': 'step',
    'reference.initial_value': 0.07,
    'reference.final_value': 0.08,
    'reference.step_time_s': 1.0,
}


# ---------------------------------------------------------------- ROS-free


def test_the_committed_docs_are_the_generated_text() -> None:
    committed = (ROOT / 'docs' / 'PARAMETERS.md').read_text(encoding='utf-8')
    assert committed == parameters_markdown(), f'docs/PARAMETERS.md is stale: run {COMMAND}'


# ---------------------------------------------------------------- the rig check


def _scenario(tmp_path: Path, overrides: dict[str, dict[str, Any]]) -> Path:
    lines = [
        'scenario:',
        '  rig: laship',
        '  duration_s: 0.5',
        '  mode: position',
        '  reference: {kind: step, initial_value: 0.07, final_value: 0.08, step_time_s: 0.1}',
        '  overrides:',
    ]
    for node, values in overrides.items():
        items = ', '.join(f'{key}: {_yaml(value)}' for key, value in values.items())
        lines.append(f'    {node}: {{{items}}}')
    path = tmp_path / 'scenario.yaml'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def _yaml(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, list):
        return '[' + ', '.join(_yaml(v) for v in value) + ']'
    if isinstance(value, str):
        return repr(value)
    return repr(value)


#: Keys the nodes declared that the rig check used to refuse.
FORMERLY_REFUSED = [
    ('controller', 'trigger', 'timer'),
    ('controller', 'reading_timeout_s', 0.25),
    ('plant_simulator', 'max_advance_s', 0.2),
    ('plant_simulator', 'cylinders', 1),
    ('reference', 'repeat_period_s', 0.2),
    ('plant_simulator', 'cylinder_namespaces', ['']),
]


@pytest.mark.parametrize(
    ('node', 'key', 'value'), FORMERLY_REFUSED, ids=[f'{n}.{k}' for n, k, _ in FORMERLY_REFUSED]
)
def test_a_scenario_override_of_any_declared_key_is_accepted(
    tmp_path: Path, node: str, key: str, value: Any
) -> None:
    scenario = load_scenario(str(_scenario(tmp_path, {node: {key: value}})))
    assert scenario.nodes[node][key] == value


def test_a_misspelt_override_is_still_refused_naming_it(tmp_path: Path) -> None:
    path = _scenario(tmp_path, {'controller': {'reading_timout_s': 0.5}})
    with pytest.raises(
        ConfigError, match='controller[.]reading_timout_s: unknown key for node controller'
    ):
        load_scenario(str(path))


def test_every_declared_key_of_every_node_is_accepted() -> None:
    for node, specs in NP.NODE_PARAMETERS.items():
        nodes = load_rig_file(LASHIP)
        nodes['reference'].update(STEP)
        for spec in specs:
            if spec.name not in nodes[node] and spec.default is not None:
                default = spec.default
                nodes[node][spec.name] = list(default) if isinstance(default, tuple) else default
        check_rig(nodes, source='laship', with_reference=True)


# ---------------------------------------------------------------- the nodes


def _node_class(node: str) -> Callable[..., Any]:
    from pneumatic_rig.nodes.registry import NODE_CLASSES

    return NODE_CLASSES[node]


def _make_node(ros: Callable[..., Any], node: str, extra: dict[str, Any] | None = None) -> Any:
    """The node in a private context, with laship.yaml and ``extra`` as overrides."""
    from rclpy.parameter import Parameter

    h = ros(args=['--ros-args', '--params-file', str(LASHIP)])
    values = {**(STEP if node == 'reference' else {}), **(extra or {})}
    overrides = [Parameter(key, value=value) for key, value in values.items()]
    return h.add(_node_class(node)(context=h.context, parameter_overrides=overrides))


def _range(spec: NP.ParameterSpec) -> tuple[float, float]:
    if spec.kind == NP.INTEGER:
        low, high = -(2**63), 2**63 - 1
    else:
        low, high = -math.inf, math.inf
    return (
        low if spec.minimum is None else spec.minimum,
        high if spec.maximum is None else spec.maximum,
    )


@pytest.mark.parametrize('node', list(NP.NODE_PARAMETERS))
def test_a_node_declares_exactly_its_table(ros: Callable[..., Any], node: str) -> None:
    from pneumatic_rig.nodes.parameters import PARAMETER_TYPES

    instance = _make_node(ros, node)
    declared = [
        name
        for name in instance.list_parameters([], 0).names
        if name not in STANDARD_PARAMETERS and not name.startswith('qos_overrides.')
    ]
    table = NP.by_name(NP.NODE_PARAMETERS[node])
    assert sorted(declared) == sorted(table)
    for name, descriptor in zip(declared, instance.describe_parameters(declared), strict=True):
        spec = table[name]
        assert descriptor.type == PARAMETER_TYPES[spec.kind].value, name
        assert descriptor.read_only == spec.read_only, name
        assert descriptor.description == spec.description, name
        floating = [(r.from_value, r.to_value) for r in descriptor.floating_point_range]
        integer = [(r.from_value, r.to_value) for r in descriptor.integer_range]
        expected = [_range(spec)] if spec.has_range else []
        assert floating == (expected if spec.kind == NP.DOUBLE else []), name
        assert integer == (expected if spec.kind == NP.INTEGER else []), name
        choices = 'one of: ' + ', '.join(spec.choices) if spec.choices else ''
        assert descriptor.additional_constraints == choices, name


#: A value outside its row per node: the rig check and the node refuse it alike.
OUT_OF_RANGE = [
    ('controller', 'reading_timeout_s', 0.0),
    ('controller', 'sample_period_s', 5.0e-6),
    ('controller', 'pid.i_min', 0.5),
    ('controller', 'trigger', 'timr'),
    ('plant_simulator', 'max_advance_s', 20.0),
    ('plant_simulator', 'cylinders', 0),
    ('plant_simulator', 'gas.heat_capacity_ratio', 1.00005),
    ('plant_simulator', 'publish_rate_hz', 0.5),
    ('valve_driver', 'command_timeout_s', 7200.0),
    ('reference', 'repeat_period_s', 0.0),
    ('reference', 'reference.frequency_hz', -1.0),
    ('reference', 'qos_depth', 10001),
]


@pytest.mark.parametrize(
    ('node', 'key', 'value'), OUT_OF_RANGE, ids=[f'{n}.{k}={v!r}' for n, k, v in OUT_OF_RANGE]
)
def test_a_value_outside_its_row_is_refused_by_the_rig_check_and_the_node(
    ros: Callable[..., Any], node: str, key: str, value: Any
) -> None:
    spec = NP.node_spec(node, key)
    assert spec is not None and spec.refusal(value) is not None
    nodes = load_rig_file(LASHIP)
    nodes['reference'].update(STEP)
    nodes[node][key] = value
    with pytest.raises(ConfigError, match=re.escape(key)):
        check_rig(nodes, source=str(LASHIP))
    with pytest.raises(ConfigError, match=re.escape(key)):
        _make_node(ros, node, {key: value})


def test_a_mistyped_value_is_refused_naming_the_node_and_key() -> None:
    nodes = load_rig_file(LASHIP)
    nodes['controller']['reading_timeout_s'] = 1
    with pytest.raises(
        ConfigError,
        match=r'controller[.]reading_timeout_s: expected a double, got integer '
        r'[(]write it with a decimal point',
    ):
        check_rig(nodes, source=str(LASHIP))


# ---------------------------------------------------------------- the core agrees


#: Keys whose core bound depends on other values; the row holds the static envelope.
DYNAMIC_BOUNDS = {
    'gas.polytropic_index': ('maximum',),  # <= k
    'gas.pipe_polytropic_index': ('maximum',),  # <= k
    'initial.position_m': ('maximum',),  # <= the stroke
    'initial.pressure_a_pa': ('minimum', 'maximum'),  # in [ambient, supply]
    'initial.pressure_b_pa': ('minimum', 'maximum'),
}


def _core_bounds(monkeypatch: pytest.MonkeyPatch) -> dict[str, set[tuple[Any, Any]]]:
    """``{key: {(minimum, maximum)}}`` as the core's readers bound the shipped rigs' keys.

    Both rigs together read every plant, sensor and controller key (laship: ISO 6358 valves,
    flow-control valves, an analog position transducer; ipa: orifice valves, an encoder).

    ``positive`` reads as minimum 0 (the row's inclusive stand-in; the core refuses 0).
    """
    bounds: dict[str, set[tuple[Any, Any]]] = {}
    number, integer = ParameterReader.number, ParameterReader.integer

    def record(reader: ParameterReader, key: str, kw: dict[str, Any]) -> None:
        low = kw.get('minimum')
        if low is None and kw.get('positive'):
            low = 0.0
        bounds.setdefault(reader.prefix + key, set()).add((low, kw.get('maximum')))

    def recording_number(self: ParameterReader, key: str, *a: Any, **kw: Any) -> float:
        record(self, key, kw)
        return number(self, key, *a, **kw)

    def recording_integer(self: ParameterReader, key: str, *a: Any, **kw: Any) -> int:
        record(self, key, kw)
        return integer(self, key, *a, **kw)

    monkeypatch.setattr(ParameterReader, 'number', recording_number)
    monkeypatch.setattr(ParameterReader, 'integer', recording_integer)
    for rig in RIGS:
        nodes = load_rig_file(rig)
        plant = nodes['plant_simulator']
        PlantParameters.from_parameters(
            {k: v for k, v in plant.items() if not k.startswith('sensors.')}, source=str(rig)
        )
        sensors = {k: v for k, v in plant.items() if k.startswith('sensors.')}
        SensorParameters.from_parameters(sensors, source=str(rig))
        ControllerParameters.from_parameters(nodes['controller'], source=str(rig))
    return bounds


def test_the_core_readers_bound_each_key_as_its_row(monkeypatch: pytest.MonkeyPatch) -> None:
    bounds = _core_bounds(monkeypatch)
    rows = NP.by_name(NP.PLANT_SIMULATOR_PARAMETERS + NP.CONTROLLER_PARAMETERS)
    assert len(bounds) > 60
    for key, seen in sorted(bounds.items()):
        spec = rows[key]
        dynamic = DYNAMIC_BOUNDS.get(key, ())
        for low, high in seen:
            if 'minimum' in dynamic:
                assert spec.minimum is None or spec.minimum <= low, key
            else:
                assert spec.minimum == low, (key, spec.minimum, low)
            if 'maximum' in dynamic:
                assert spec.maximum is None or spec.maximum >= high, key
            else:
                assert spec.maximum == high, (key, spec.maximum, high)


PID = {'pid.p': 1.0, 'pid.i': 1.0, 'pid.d': 0.0}


@pytest.mark.parametrize('spec', [s for s in NP.PID_SPECS if s.has_range], ids=lambda s: s.name)
def test_the_pid_gains_take_their_rows_bounds_and_refuse_beyond(spec: NP.ParameterSpec) -> None:
    for bound, outside in ((spec.minimum, -1e-3), (spec.maximum, 1e-3)):
        if bound is None:
            continue
        PidGains.from_parameters({**PID, spec.name: float(bound)}, source='t')
        beyond = float(bound) + outside
        assert spec.refusal(beyond) is not None
        with pytest.raises(ConfigError, match=re.escape(spec.name)):
            PidGains.from_parameters({**PID, spec.name: beyond}, source='t')
