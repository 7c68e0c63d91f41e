"""`pneumatic-rig rig new` and `rig info` (issue 15), and the DSNU-25-200 example's step."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.configuration.rig_file import config_directory, load_rig_file
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import PlantParameters

EXAMPLE = config_directory() / 'examples' / 'dsnu_25_200.yaml'
NEW = [
    '--like',
    'laship',
    '--bore',
    '0.025',
    '--rod',
    '0.010',
    '--stroke',
    '0.200',
    '--mass',
    '1.0',
    '--supply-gauge',
    '6.0e5',
]


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, '-m', 'pneumatic_rig.cli.main', *args],
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def test_rig_new_writes_the_shipped_example(tmp_path: Path) -> None:
    out = tmp_path / 'dsnu.yaml'
    done = cli(
        'rig',
        'new',
        str(out),
        *NEW,
        '--description',
        'Festo DSNU-25-200-style cylinder (the docs/YOUR_CYLINDER.md example)',
    )
    assert done.returncode == 0, done.stderr
    assert out.read_text() == EXAMPLE.read_text()
    # every value line says where it comes from
    for line in out.read_text().splitlines():
        if ':' in line and not line.strip().startswith('#') and line.split(':', 1)[1].strip():
            if 'ros__parameters' in line:
                continue
            assert '#' in line, line
            comment = line.split('#', 1)[1]
            assert any(
                w in comment
                for w in ('given', 'derived:', 'assumed:', 'copied:', 'as ', 'the plant computes')
            ), line
    assert 'SIGN CONVENTION' in out.read_text()


def test_rig_new_refuses_an_existing_file_and_bad_values(tmp_path: Path) -> None:
    out = tmp_path / 'x.yaml'
    out.write_text('')
    done = cli('rig', 'new', str(out), *NEW)
    assert done.returncode == 2 and str(out) in done.stderr
    bad = cli('rig', 'new', str(tmp_path / 'y.yaml'), *NEW[:-2], '--supply-gauge', '-1')
    assert bad.returncode == 2 and '--supply-gauge' in bad.stderr


@pytest.mark.parametrize(
    ('option', 'value', 'hint'),
    [
        ('--bore', '25', 'a 25 mm bore is 0.025'),  # mm for m
        ('--stroke', '200', 'a 25 mm bore is 0.025'),
        ('--supply-gauge', '6', '6 bar is 6.0e5'),  # bar for Pa
        ('--mass', '500000', '500 g is 0.5'),  # g for kg (500 kg is a plausible load)
    ],
)
def test_rig_new_refuses_a_value_in_the_wrong_unit_naming_the_si_one(
    tmp_path: Path, option: str, value: str, hint: str
) -> None:
    """A datasheet value given in mm, bar or g lands far outside any cylinder: refused at once
    (it ran a resting-command search on a 25 m bore for minutes, and wrote it)."""
    arguments = list(NEW)
    arguments[arguments.index(option) + 1] = value
    done = cli('rig', 'new', str(tmp_path / 'wrong.yaml'), *arguments)
    (line,) = done.stderr.strip().splitlines()
    assert done.returncode == 2 and line.startswith(f'error: <command line>: {option}: ')
    assert hint in line and not (tmp_path / 'wrong.yaml').exists()


def test_rig_new_help_lists_units() -> None:
    done = cli('rig', 'new', '--help')
    for option in ('--bore', '--rod', '--stroke', '--mass', '--supply-gauge', '--tube-length'):
        assert option in done.stdout
    assert '[m]' in done.stdout and '[kg]' in done.stdout and '[Pa]' in done.stdout


@pytest.mark.parametrize('rig', ['laship', 'ipa', str(EXAMPLE)])
def test_rig_info_prints_si_and_datasheet_units(rig: str) -> None:
    done = cli('rig', 'info', rig)
    assert done.returncode == 0, done.stderr
    for word in ('mm^2', 'cm^3', 'bar g', ' N ', 'Hz', 'ms', '%', 'warnings'):
        assert word in done.stdout


def test_rig_info_bad_file_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / 'bad.yaml'
    text = EXAMPLE.read_text().replace(
        '      bore_m: 0.025', '      bore_m: 0.025\n      piston_area_a_m2: 4.9e-4', 1
    )
    bad.write_text(text)
    done = cli('rig', 'info', str(bad))
    assert done.returncode == 2
    assert done.stderr.count('\n') == 1
    assert 'cylinder.piston_area_a_m2' in done.stderr and 'cylinder.bore_m' in done.stderr


def test_example_starts_at_rest_in_the_plant() -> None:
    # open valves as at u = 0 of the LASHIP law are not applied here: the plant alone, valves
    # de-energised (as until the first PWM period), friction holding: the piston stays put
    params = PlantParameters.from_parameters(
        load_rig_file(EXAMPLE)['plant_simulator'], source=str(EXAMPLE)
    )
    plant = Plant(params)
    plant.advance(0.005, False, False)
    assert abs(plant.state().position_m - 0.1) < 1e-6


def _steady(metrics: dict) -> float:
    return metrics['steady_state_error_m']


def test_example_step_settles_in_simulate(tmp_path: Path) -> None:
    done = cli(
        'simulate', 'dsnu_25_200_step_20mm', '--out', str(tmp_path), '--no-plots', '--quiet'
    )
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert _steady(metrics) < 3.0e-4
    assert metrics['overshoot_percent'] < 20.0


def test_example_step_settles_through_the_graph(tmp_path: Path) -> None:
    done = cli(
        'run',
        'dsnu_25_200_step_20mm',
        '--in-process',
        '--out',
        str(tmp_path),
        '--no-plots',
        '--quiet',
    )
    assert done.returncode == 0, done.stderr
    metrics = json.loads((tmp_path / 'metrics.json').read_text())
    assert _steady(metrics) < 3.0e-4


def test_example_scenario_resolves_its_rig_relative_to_the_scenario() -> None:
    scenario = load_scenario('dsnu_25_200_step_20mm')
    assert scenario.rig_path.resolve() == EXAMPLE.resolve()
    assert np.isclose(
        scenario.nodes['controller']['cylinder.piston_area_a_m2'], np.pi / 4 * 0.025**2
    )


def test_example_holds_still_until_the_step_and_settles_without_hunting() -> None:
    """Issue 15, on the ground truth (``piston/state``) of a ``simulate`` run, ROS-free: the
    piston moves < 0.1 mm before the first reference change (the loop starts at the
    resting command, pid.initial_integral), stays within 0.3 mm of the 20 mm step's
    setpoint once settled, and is at rest there (no stick-slip limit cycle)."""
    from pneumatic_rig.runtime.simulation import simulate_scenario

    scenario = load_scenario('dsnu_25_200_step_20mm')
    scenario.duration_s = 8.0  # 3 s more than the scenario: a hunting cycle (~0.8 s) shows
    run = simulate_scenario(scenario)
    t, x = run.piston_position.t, run.piston_position.y
    step_time = scenario.nodes['reference']['reference.step_time_s']
    start = scenario.nodes['plant_simulator']['initial.position_m']
    final = scenario.nodes['reference']['reference.final_value']
    before = t < step_time
    assert before.sum() > 100
    assert np.max(np.abs(x[before] - start)) < 1.0e-4
    settled = t >= 4.0  # 3 s after the step (1 s of travel at ~23 mm/s)
    assert np.max(np.abs(x[settled] - final)) < 3.0e-4
    # no limit cycle: over the last 4 s the piston stands still (the friction band)
    assert np.ptp(x[settled]) < 1.0e-5


def test_resting_command_keeps_chamber_b_at_supply_and_a_at_the_balancing_pressure() -> None:
    """u_rest by hand for the LASHIP law on the example: valve b on for good (duty 1), valve
    a pulsed (duty 1 + u_rest in (0, 1)); held there the chambers average p_b = p_s and
    (p_a - p_0) A_a = (p_s - p_0) A_b, the rest state initial.equilibrium starts from; the
    unheld piston stays put at that constant command."""
    from pneumatic_rig.configuration.datasheet import resting_command
    from pneumatic_rig_model.duty_cycle import laship_duty_cycles

    nodes = load_rig_file(EXAMPLE)
    params = PlantParameters.from_parameters(nodes['plant_simulator'], source=str(EXAMPLE))
    period = nodes['valve_driver']['pwm.period_s']
    u_rest = resting_command(params, duty_cycle_law='laship', period_s=period)
    assert nodes['controller']['pid.initial_integral'] == pytest.approx(u_rest, abs=5e-3)
    duty_a, duty_b = laship_duty_cycles(u_rest)
    assert duty_b == 1.0 and 0.3 < duty_a < 0.8
    c = params.cylinder
    p0, ps = params.ambient_pressure_pa, params.supply_pressure_pa
    balancing = p0 + (ps - p0) * c.piston_area_b_m2 / c.piston_area_a_m2
    plant = Plant(params)
    on = duty_a * period
    pressures = []
    for _ in range(int(3.0 / period)):  # 3 s at the constant command, the real friction
        plant.advance(on, True, True)
        plant.advance(period - on, False, True)
        s = plant.state()
        pressures.append((s.pressure_a_pa, s.pressure_b_pa))
        assert abs(s.position_m - params.initial_position_m) < 1e-6
    mean_a, mean_b = np.mean(pressures[-50:], axis=0)
    assert mean_b == pytest.approx(ps, rel=1e-3)
    # the ripple and the flow-control valve's pipe leave it within ~1 kPa (0.5 N)
    assert mean_a == pytest.approx(balancing, abs=2.0e3)


@pytest.mark.parametrize(
    ('geometry', 'final'),
    [
        # the IPA rig's own cylinder (config/ipa.yaml: P1 Table I), a 20 mm step
        (['--bore', '0.040', '--rod', '0.016', '--mass', '0.5'], 0.120),
        # the DSNU-25-200-style cylinder with IPA-style valves, a 20 mm step back
        (['--bore', '0.025', '--rod', '0.010', '--mass', '1.0'], 0.080),
    ],
)
def test_like_ipa_rig_step_settles_without_hunting(
    tmp_path: Path, geometry: list[str], final: float
) -> None:
    """A ``rig new --like ipa`` file's step, on the ground truth (``piston/state``) of a
    ``simulate`` run: it comes to rest near the setpoint and stays there.

    With the IPA's 2/2 valves the held chamber integrates u, so any loop without a dead band
    hunts in a stick-slip cycle of ~1-5 mm (the static friction above the Coulomb
    friction); the rule's dead band (pwm.min_pulse_width_s) stops it within e_d of the
    setpoint, e_d = (F_S - F_C) / (k_a (1 + v_max D)) (0.40 and 0.66 mm here), plus one
    encoder count (0.169 mm) the loop cannot see: below 1 mm. At rest the valves are shut
    and the friction holds the piston, so the ground truth does not move at all; 5 um over
    the last second is far above numerical noise and far below any hunting cycle.
    """
    from pneumatic_rig.runtime.simulation import simulate_scenario

    rig = tmp_path / 'like_ipa.yaml'
    done = cli(
        'rig',
        'new',
        str(rig),
        '--like',
        'ipa',
        *geometry,
        '--stroke',
        '0.200',
        '--supply-gauge',
        '6.0e5',
    )
    assert done.returncode == 0, done.stderr
    text = rig.read_text()
    assert 'min_pulse_width_s' in text and 'derived: dead band' in text
    scenario_file = tmp_path / 'step.yaml'
    scenario_file.write_text(
        'scenario:\n'
        '  description: a --like ipa rig, 20 mm step\n'
        '  rig: like_ipa.yaml\n'
        '  duration_s: 6.0\n'
        '  mode: position\n'
        '  reference:\n'
        '    kind: step\n'
        '    initial_value: 0.100\n'
        f'    final_value: {final}\n'
        '    step_time_s: 1.0\n'
    )
    scenario = load_scenario(str(scenario_file))
    assert scenario.rig_path.resolve() == rig.resolve()
    nodes = load_rig_file(rig)
    assert nodes['controller']['pid.initial_integral'] == pytest.approx(0.0, abs=1e-3)
    run = simulate_scenario(scenario)
    t, x = run.piston_position.t, run.piston_position.y
    before = t < 1.0
    assert np.max(np.abs(x[before] - 0.100)) < 1.0e-4  # at rest until the step
    last = t >= 5.0
    assert np.max(np.abs(x[last] - final)) < 1.0e-3
    assert np.ptp(x[last]) < 5.0e-6


def test_tubes_given_on_the_command_line_are_labelled_given(tmp_path: Path) -> None:
    out = tmp_path / 'tubes.yaml'
    done = cli(
        'rig', 'new', str(out), *NEW, '--tube-inner-diameter', '0.004', '--tube-length', '1.0'
    )
    assert done.returncode == 0, done.stderr
    lines: dict[str, str] = {}  # the first line of each key: tube_a's (tube_b's say 'as tube_a')
    for line in out.read_text().splitlines():
        lines.setdefault(line.split(':', 1)[0].strip(), line)
    assert '# given (--tube-inner-diameter)' in lines['inner_diameter_m']
    assert 'length_m: 1.0' in lines['length_m'] and '# given (--tube-length)' in lines['length_m']
