"""Issue 14: a scenario the rig cannot follow is refused when it loads, the same in every mode.

* A reference outside what the rig can follow (position: the stroke; force: the force it can
  make from its supply on the piston areas) was accepted: ``simulate`` drove into the end
  stop while the graph's controller rejected the setpoint and held. Now one line naming the
  file and the key, exit status 2, from ``simulate``, ``run --in-process``, ``run`` and the
  harness; every reference kind, by its extremes over the run.
* A stray top-level key beside ``scenario:`` is named.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from pneumatic_rig.cli.main import main
from pneumatic_rig.configuration.rig_check import setpoint_range
from pneumatic_rig.configuration.rig_file import resolve_rig_file
from pneumatic_rig.configuration.scenario import (
    check_setpoints,
    load_scenario,
    reference_extremes,
)
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.reference import MultiSine, MultiStep, Ramp, Sine, Step

STROKE_IPA = 0.200  # config/ipa.yaml cylinder.stroke_m


def _scenario(tmp_path: Path, reference: dict[str, Any], **body: Any) -> Path:
    document = {
        'scenario': {
            'rig': 'ipa',
            'duration_s': 5.0,
            'mode': 'position',
            'reference': reference,
            **body,
        }
    }
    path = tmp_path / 'scenario.yaml'
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    return path


OUTSIDE_STROKE = {'kind': 'step', 'initial_value': 0.1, 'final_value': 0.25, 'step_time_s': 1.0}


def _one_error_line(capsys: pytest.CaptureFixture[str], path: Path, key: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f'error: {path}: {key}: '), err
    return lines[0]


@pytest.mark.parametrize(
    'argv',
    [['simulate'], ['run', '--in-process'], ['run']],
    ids=['simulate', 'run --in-process', 'run'],
)
def test_a_step_beyond_the_stroke_is_refused_in_every_mode(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str]
) -> None:
    path = _scenario(tmp_path, OUTSIDE_STROKE)
    out = tmp_path / 'out'
    status = main([*argv, str(path), '--out', str(out), '--quiet', '--no-plots'])
    assert status == 2
    line = _one_error_line(capsys, path, 'scenario.reference.final_value')
    assert '0.25 m' in line and 'stroke' in line and '0 to 0.2 m' in line
    assert not (out / 'run').exists()  # refused before anything ran


def test_the_harness_refuses_it_before_it_runs(tmp_path: Path) -> None:
    from pneumatic_rig.testing.harness import run_rig

    body = yaml.safe_load(_scenario(tmp_path, OUTSIDE_STROKE).read_text())['scenario']
    with pytest.raises(ConfigError, match=r'scenario[.]reference[.]final_value: .*stroke'):
        run_rig(body, out_dir=tmp_path / 'rig')
    assert not (tmp_path / 'rig' / 'run').exists()


def test_the_harness_refuses_a_reference_argument_beyond_the_stroke(tmp_path: Path) -> None:
    from pneumatic_rig.testing.harness import run_rig

    with pytest.raises(ConfigError, match=r'reference[.]final_value: .*stroke'):
        run_rig('ipa_step', reference={'final_value': 0.25}, out_dir=tmp_path / 'rig')


@pytest.mark.parametrize(
    ('reference', 'key', 'value'),
    [
        (
            {'kind': 'step', 'initial_value': -0.01, 'final_value': 0.1, 'step_time_s': 1.0},
            'initial_value',
            -0.01,
        ),
        (
            {'kind': 'multi_step', 'initial_value': 0.1, 'times_s': [1.0, 2.0],
             'values': [0.15, 0.21]},
            'values',
            0.21,
        ),
        (
            {'kind': 'sine', 'offset': 0.15, 'amplitude': 0.06, 'frequency_hz': 0.5},
            'amplitude',
            0.21,
        ),
        (
            {'kind': 'multi_sine', 'offset': 0.1, 'amplitudes': [0.07, 0.07],
             'frequencies_hz': [1.0, 3.0], 'phases_rad': [0.0, 0.0]},
            'amplitudes',
            None,  # the peak of a sum of sines: found by search
        ),
        (
            {'kind': 'ramp', 'initial_value': 0.1, 'final_value': 0.3, 'start_time_s': 1.0,
             'end_time_s': 3.0},
            'final_value',
            0.3,
        ),
    ],
    ids=['step', 'multi_step', 'sine', 'multi_sine', 'ramp'],
)  # fmt: skip
def test_every_reference_kind_is_checked_by_its_extremes(
    tmp_path: Path, reference: dict[str, Any], key: str, value: float | None
) -> None:
    path = _scenario(tmp_path, reference)
    with pytest.raises(ConfigError) as caught:
        load_scenario(str(path))
    assert caught.value.source == str(path)
    assert caught.value.key == f'scenario.reference.{key}'
    if value is not None:
        assert f'reaches {value:g} m' in caught.value.reason
    assert 'stroke' in caught.value.reason and '\n' not in str(caught.value)


def test_only_the_values_a_run_reaches_count(tmp_path: Path) -> None:
    # the step comes after the end of the run; the ramp has reached 0.18 m when the run ends;
    # a multi-sine whose sines never add up to the stroke (peak 0.1 + 0.06 x 1.5396 m)
    late_step = {'kind': 'step', 'initial_value': 0.1, 'final_value': 0.25, 'step_time_s': 6.0}
    load_scenario(str(_scenario(tmp_path, late_step)))
    ramp = {'kind': 'ramp', 'initial_value': 0.1, 'final_value': 0.3, 'start_time_s': 1.0,
            'end_time_s': 11.0}  # fmt: skip
    load_scenario(str(_scenario(tmp_path, ramp)))
    multisine = {'kind': 'multi_sine', 'offset': 0.1, 'amplitudes': [0.06, 0.06],
                 'frequencies_hz': [1.0, 3.0], 'phases_rad': [0.0, 0.0]}  # fmt: skip
    load_scenario(str(_scenario(tmp_path, multisine)))
    # a sine that starts after the run: only its offset counts
    sine = {'kind': 'sine', 'offset': 0.1, 'amplitude': 0.5, 'frequency_hz': 1.0,
            'start_time_s': 10.0}  # fmt: skip
    load_scenario(str(_scenario(tmp_path, sine)))
    # the stroke's ends themselves are valid setpoints (as the controller takes them)
    ends = {'kind': 'step', 'initial_value': 0.0, 'final_value': STROKE_IPA, 'step_time_s': 1.0}
    load_scenario(str(_scenario(tmp_path, ends)))


def test_the_extremes_of_each_kind() -> None:
    assert [e.value for e in reference_extremes(Step(0.1, 0.2, 1.0), 5.0)] == [0.1, 0.2]
    assert [e.value for e in reference_extremes(Step(0.1, 0.2, 0.0), 5.0)] == [0.2, 0.2]
    multi = MultiStep(0.1, [1.0, 2.0, 9.0], [0.05, 0.15, 0.3])
    assert [e.value for e in reference_extremes(multi, 5.0)] == [0.05, 0.15]
    low, high = reference_extremes(Sine(0.1, 0.02, 0.1, 0.0, 1.0), 2.0)  # a tenth of a period
    assert low.value == 0.1 and high.value == pytest.approx(0.1 + 0.02 * math.sin(0.2 * math.pi))
    low, high = reference_extremes(Sine(0.1, 0.02, 1.0), 5.0)
    assert (low.value, high.value) == pytest.approx((0.08, 0.12))
    low, high = reference_extremes(MultiSine(0.0, [1.0, 1.0], [1.0, 3.0], [0.0, 0.0]), 5.0)
    # sin(x) + sin(3x) peaks at 1.539601 (x = 0.615479 rad + 2 pi k), not at the 2 of both
    assert high.value == pytest.approx(1.539601, abs=1e-6)
    assert low.value == pytest.approx(-1.539601, abs=1e-6)
    low, high = reference_extremes(Ramp(0.1, 0.3, 1.0, 3.0), 2.0)
    assert (low.value, high.value) == pytest.approx((0.1, 0.2))


def test_a_force_reference_beyond_the_force_the_rig_can_make_is_refused(tmp_path: Path) -> None:
    nodes = load_scenario('ipa_force_multistep').nodes
    limits = setpoint_range(nodes, 'force')
    plant = nodes['plant_simulator']
    gauge = plant['supply_pressure_pa'] - plant['ambient_pressure_pa']
    assert limits is not None
    assert limits.high == pytest.approx(gauge * plant['cylinder.piston_area_a_m2'])  # pushing
    assert limits.low == pytest.approx(-gauge * plant['cylinder.piston_area_b_m2'])  # pulling
    reference = {'kind': 'multi_step', 'initial_value': 0.0, 'times_s': [1.0],
                 'values': [round(limits.high) + 50.0]}  # fmt: skip
    path = _scenario(tmp_path, reference, mode='force')
    with pytest.raises(ConfigError, match=r'scenario[.]reference[.]values: .* N .*force the rig'):
        load_scenario(str(path))
    reference['values'] = [round(-limits.low) * -1.0 - 50.0]
    with pytest.raises(ConfigError, match=r'scenario[.]reference[.]values: .*pulling'):
        load_scenario(str(_scenario(tmp_path, reference, mode='force')))


def test_with_chamber_b_held_at_the_supply_the_rig_pushes_with_the_area_difference() -> None:
    """The IPA hardware (pneumatics.wiring inlet_outlet_chamber_a): chamber b stays at the
    supply, so the largest push is (p_s - p_0)(A_a - A_b), 120.6 N as `rig info` gives it (the
    limit was (p_s - p_0) A_a, 754 N, as if chamber b could exhaust)."""
    nodes = load_scenario('ipa_force_multistep').nodes
    plant = nodes['plant_simulator']
    held = {**plant, 'pneumatics.wiring': 'inlet_outlet_chamber_a'}
    limits = setpoint_range({**nodes, 'plant_simulator': held}, 'force')
    gauge = plant['supply_pressure_pa'] - plant['ambient_pressure_pa']
    area_a, area_b = plant['cylinder.piston_area_a_m2'], plant['cylinder.piston_area_b_m2']
    assert limits is not None
    assert limits.high == pytest.approx(gauge * (area_a - area_b))
    assert limits.high == pytest.approx(120.6, abs=0.1)  # config/ipa.yaml's areas at 6 bar g
    assert limits.low == pytest.approx(-gauge * area_b)


def test_an_override_of_the_stroke_counts(tmp_path: Path) -> None:
    reference = {'kind': 'step', 'initial_value': 0.05, 'final_value': 0.15, 'step_time_s': 1.0}
    load_scenario(str(_scenario(tmp_path, reference)))
    overrides = {'plant_simulator': {'cylinder.stroke_m': 0.12}}
    path = _scenario(tmp_path, reference, overrides=overrides)
    with pytest.raises(ConfigError, match=r'final_value: .*0 to 0[.]12 m'):
        load_scenario(str(path))


def test_check_setpoints_takes_the_nodes_as_a_run_gets_them() -> None:
    # what the harness calls after its own reference/overrides arguments
    nodes = load_scenario('ipa_step').nodes
    check_setpoints(nodes, mode='position', duration_s=10.0, source='<rig_run>')
    nodes['reference']['reference.final_value'] = 0.25
    with pytest.raises(ConfigError, match=r'^<rig_run>: reference[.]final_value: '):
        check_setpoints(nodes, mode='position', duration_s=10.0, source='<rig_run>')
    # open loop: u is clipped to [-1, 1] by the model and the node alike; not refused
    check_setpoints(nodes, mode='open_loop', duration_s=10.0, source='<rig_run>')


def test_a_stray_top_level_key_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / 'stray.yaml'
    shipped = Path(__file__).resolve().parents[1] / 'config' / 'scenarios' / 'ipa_step.yaml'
    path.write_text('no_such_key_xyz: 1.0\n' + shipped.read_text())
    with pytest.raises(ConfigError) as caught:
        load_scenario(str(path))
    assert caught.value.key == 'no_such_key_xyz'
    assert 'unknown top-level key' in caught.value.reason
    assert main(['simulate', str(path), '--out', str(tmp_path / 'out'), '--quiet']) == 2
    _one_error_line(capsys, path, 'no_such_key_xyz')
    missing = tmp_path / 'missing.yaml'
    missing.write_text('{}\n')
    with pytest.raises(ConfigError, match=r'missing.yaml: scenario: missing'):
        load_scenario(str(missing))


def test_a_misspelt_name_or_key_is_answered_with_the_closest_known_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A typo is the usual mistake: the one line names what was typed and the closest name."""
    assert main(['simulate', 'laship_step_10m', '--out', str(tmp_path / 'out')]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith('error: laship_step_10m: no such scenario file or name; did you mean')
    assert 'did you mean laship_step_10mm?' in line and '<' not in line
    with pytest.raises(ConfigError, match=r'^lasihp: no such rig file or name; did you mean'):
        resolve_rig_file('lasihp')
    with pytest.raises(ConfigError, match=r'did you mean laship\? \(known: ipa, laship in'):
        resolve_rig_file('lasihp')
    rig = tmp_path / 'typo.yaml'
    shipped = Path(__file__).resolve().parents[1] / 'config' / 'laship.yaml'
    rig.write_text(shipped.read_text().replace('static_positive_n', 'static_positve_n'))
    scenario = tmp_path / 'scenario.yaml'
    scenario.write_text(
        'scenario:\n'
        f'  rig: {rig}\n'
        '  duration_s: 1.0\n'
        '  mode: position\n'
        '  reference: {kind: step, initial_value: 0.07, final_value: 0.08, step_time_s: 0.5}\n'
    )
    with pytest.raises(ConfigError) as caught:
        load_scenario(str(scenario))
    assert caught.value.key.endswith('friction.static_positve_n')
    assert caught.value.reason.endswith('did you mean friction.static_positive_n?')
    # a scenario naming a rig that is not there: the scenario file, its key, what was typed
    scenario.write_text(scenario.read_text().replace(f'rig: {rig}', 'rig: lashp'))
    with pytest.raises(ConfigError) as caught:
        load_scenario(str(scenario))
    assert (caught.value.source, caught.value.key) == (str(scenario), 'scenario.rig')
    assert caught.value.reason.startswith('lashp: no such rig file or name; did you mean laship?')
    assert f'(a path: beside {tmp_path} or from the current directory)' in caught.value.reason
    # a reference key is named as the scenario file spells it, as every other scenario key
    scenario.write_text(
        scenario.read_text()
        .replace('rig: lashp', 'rig: laship')
        .replace('kind: step,', 'kind: stepp,')
    )
    with pytest.raises(ConfigError) as caught:
        load_scenario(str(scenario))
    assert caught.value.key == 'scenario.reference.kind', caught.value
    # a fault that starts at or after the run's end would never act: refused
    scenario.write_text(
        scenario.read_text().replace('kind: stepp,', 'kind: step,')
        + '  faults:\n  - {kind: valve_stuck_closed, target: b, start_s: 20.0, end_s: 25.0}\n'
    )
    with pytest.raises(ConfigError) as caught:
        load_scenario(str(scenario))
    assert caught.value.key == 'scenario.faults[0].start_s', caught.value
    assert "after the run's end (1 s)" in caught.value.reason
