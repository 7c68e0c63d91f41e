"""Every shipped rig and scenario file loads; a broken variant is refused, naming the key."""

from __future__ import annotations

import copy
import functools
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import yaml
from pneumatic_rig.configuration.rig_check import check_rig
from pneumatic_rig.configuration.rig_file import config_directory, load_rig_file
from pneumatic_rig.configuration.scenario import available_scenarios, load_scenario
from pneumatic_rig_model.errors import ConfigError

CONFIG = Path(__file__).resolve().parents[1] / 'config'
RIG_FILES = sorted(CONFIG.glob('*.yaml'))
#: Keys whose value may be zero or negative (a force, polynomial coefficients, a seed).
SIGNED = (
    'external_force_n',
    'curve_positive_coefficients',
    'curve_negative_coefficients',
    'seed',
    'pid.d',
    'pid.u_min',
    'pid.i_min',
    'pid.u_max',
    'opening_delay_s',
    'closing_delay_s',
    'switching_time_s',
    'min_pulse_width_s',
    'initial.position_m',
    'derivative_filter_time_constant_s',
    'noise_std',
    'filter_order',
)


def leaves(tree: dict[str, Any], prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    out = []
    for key, value in tree.items():
        if isinstance(value, dict):
            out += leaves(value, prefix + (key,))
        else:
            out.append(prefix + (key,))
    return out


def numeric_leaves(path: Path) -> list[tuple[str, ...]]:
    document = yaml.safe_load(path.read_text())
    result = []
    for node, body in document.items():
        for leaf in leaves(body['ros__parameters']):
            value = body['ros__parameters']
            for key in leaf:
                value = value[key]
            if isinstance(value, float):
                result.append((node, *leaf))
    return result


@functools.cache
def parsed(path: Path) -> dict[str, Any]:
    return yaml.load(path.read_text(), Loader=yaml.CSafeLoader)


def mutated(path: Path, tmp_path: Path, leaf: tuple[str, ...], value: Any) -> Path:
    document = copy.deepcopy(parsed(path))
    tree = document[leaf[0]]['ros__parameters']
    for key in leaf[1:-1]:
        tree = tree[key]
    if value is KeyError:
        del tree[leaf[-1]]
    else:
        tree[leaf[-1]] = value
    out = tmp_path / path.name
    out.write_text(yaml.dump(document, Dumper=yaml.CSafeDumper))
    return out


def check_file(path: Path) -> None:
    check_rig(load_rig_file(path), source=str(path))


def test_the_shipped_config_directory_is_found() -> None:
    assert (config_directory() / 'laship.yaml').is_file()
    # the workspace's config/, not the package's link to it: the path error messages and
    # `identify`'s outputs show
    assert config_directory() == CONFIG


@pytest.mark.parametrize('path', RIG_FILES, ids=lambda p: p.name)
def test_every_rig_file_loads(path: Path) -> None:
    check_file(path)


@pytest.mark.parametrize('name', available_scenarios())
def test_every_scenario_loads(name: str) -> None:
    scenario = load_scenario(name)
    assert scenario.duration_s > 0.0
    assert math.isfinite(scenario.reference.value(scenario.duration_s / 2))


CASES = [(path, leaf) for path in RIG_FILES for leaf in numeric_leaves(path)]


@pytest.mark.parametrize(
    'path, leaf', CASES, ids=[f'{p.stem}:{".".join(leaf)}' for p, leaf in CASES]
)
def test_nan_wrong_type_and_nonsense_values_are_refused_naming_the_key(
    path: Path, leaf: tuple[str, ...], tmp_path: Path
) -> None:
    dotted = '.'.join(leaf[1:])
    for value in (math.nan, 'seven', 7):
        with pytest.raises(ConfigError, match=f': {dotted.replace(".", "[.]")}: '):
            check_file(mutated(path, tmp_path, leaf, value))
    if not any(tag in dotted for tag in SIGNED):
        with pytest.raises(ConfigError, match=f': {dotted.replace(".", "[.]")}: '):
            check_file(mutated(path, tmp_path, leaf, -abs(_value(path, leaf)) - 1.0))


def _value(path: Path, leaf: tuple[str, ...]) -> float:
    tree = parsed(path)[leaf[0]]['ros__parameters']
    for key in leaf[1:]:
        tree = tree[key]
    return float(tree)


@pytest.mark.parametrize(
    'key',
    [
        'cylinder.stroke_m',
        'valve_a.supply_conductance_m3_per_s_pa',
        'friction.static_positive_n',
        'gas.temperature_k',
        'initial.position_m',
        'sensors.position.kind',
    ],
)
def test_a_missing_required_plant_key_is_named(key: str, tmp_path: Path) -> None:
    path = CONFIG / 'laship.yaml'
    node = '/**' if key.startswith('cylinder.') else '/**/plant_simulator'
    with pytest.raises(ConfigError, match=f': {key.replace(".", "[.]")}: missing'):
        check_file(mutated(path, tmp_path, (node, *key.split('.')), KeyError))


def test_a_misspelt_key_is_named(tmp_path: Path) -> None:
    path = CONFIG / 'laship.yaml'
    with pytest.raises(ConfigError, match='friction[.]static_positve_n: unknown key'):
        check_file(
            mutated(path, tmp_path, ('/**/plant_simulator', 'friction', 'static_positve_n'), 100.0)
        )
    with pytest.raises(ConfigError, match='plant_simulator[.]publish_rate: unknown key'):
        check_file(mutated(path, tmp_path, ('/**/plant_simulator', 'publish_rate'), 100.0))


def test_exponents_without_sign_are_numbers_as_rcl_reads_them(tmp_path: Path) -> None:
    # `7.0e5` is a string in YAML 1.1 (PyYAML) but a double to rcl's parser (strtod), so the
    # nodes took it; the ROS-less path reads it the same way now, as 7.0e5 Pa
    path = tmp_path / 'laship.yaml'
    path.write_text(
        (CONFIG / 'laship.yaml')
        .read_text()
        .replace('supply_pressure_pa: 7.0e+5', 'supply_pressure_pa: 7.0e5')
    )
    check_file(path)
    assert load_rig_file(path)['plant_simulator']['supply_pressure_pa'] == 7.0e5


def test_a_broken_scenario_is_one_line_and_exit_status_2(tmp_path: Path) -> None:
    scenario = tmp_path / 'broken.yaml'
    scenario.write_text(
        'scenario:\n  rig: laship\n  duration_s: .nan\n  mode: position\n'
        '  reference: {kind: step, initial_value: 0.07, final_value: 0.08, step_time_s: 1.0}\n'
    )
    result = subprocess.run(
        [
            sys.executable,
            '-m',
            'pneumatic_rig.cli.main',
            'simulate',
            str(scenario),
            '--out',
            str(tmp_path / 'o'),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2
    assert result.stderr.strip().count('\n') == 0, result.stderr
    assert 'scenario.duration_s' in result.stderr and 'Traceback' not in result.stderr


def test_a_node_with_two_sections_is_refused_naming_both_forms(tmp_path: Path) -> None:
    path = tmp_path / 'two.yaml'
    path.write_text(
        (CONFIG / 'laship.yaml').read_text()
        + '\nvalve_driver:\n  ros__parameters:\n    command_timeout_s: 0.2\n'
    )
    with pytest.raises(ConfigError, match='a second section for valve_driver'):
        load_rig_file(path)
