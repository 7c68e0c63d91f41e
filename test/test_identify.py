"""``pneumatic-rig identify``: rig values recovered from bags generated with a hidden truth.

The bags are ``simulate`` runs of the calibration scenario ``laship_identification`` (sensor
noise on) from rigs perturbed away from the shipped one (issue 16): static friction +30 %,
both meter-out conductances -20 %, both dead volumes +50 %, and the moving mass x2, which
the excitation barely shows (2 kg of inertia beside kN of pneumatic force). The fit starts
from the shipped rig. A third bag has a leak (a fault) the model does not have.
"""

from __future__ import annotations

import json
import re
from math import inf
from pathlib import Path

import pytest
import yaml
from pneumatic_rig.analysis.bag import read_bag, write_bag
from pneumatic_rig.analysis.identification import (
    fit_keys,
    identify,
    recording_from_run,
)
from pneumatic_rig.analysis.identification_report import report_markdown
from pneumatic_rig.cli.main import main
from pneumatic_rig.configuration.rig_file import (
    load_rig_file,
    resolve_rig_file,
)
from pneumatic_rig.configuration.scenario import load_scenario, resolve_scenario
from pneumatic_rig.runtime.simulation import simulate_scenario
from pneumatic_rig_model.errors import ConfigError

pytestmark = pytest.mark.xdist_group('identify')

SHIPPED = load_rig_file(resolve_rig_file('laship'))['plant_simulator']
#: the hidden truth: the shipped values times these factors
FACTORS = {
    'friction.static_positive_n': 1.3,
    'friction.static_negative_n': 1.3,
    'flow_control_a.from_chamber_conductance_m3_per_s_pa': 0.8,
    'flow_control_b.from_chamber_conductance_m3_per_s_pa': 0.8,
    'cylinder.dead_volume_a_m3': 1.5,
    'cylinder.dead_volume_b_m3': 1.5,
    'load.moving_mass_kg': 2.0,
}
TRUTH = {key: SHIPPED[key] * factor for key, factor in FACTORS.items()}
BARELY_SHOWN = {'load.moving_mass_kg'}
#: a leak of chamber a to the atmosphere: 2e-10 m^3/(s Pa), 7 % of its meter-out conductance
#: (a worn rod seal); choked at 7 bar it loses 1.7e-4 kg/s
LEAK = {'kind': 'leak_to_atmosphere', 'target': 'a', 'value': 2.0e-10, 'start_s': 0.0}


def _bag(directory: Path, overrides: dict, faults: list | None = None) -> Path:
    document = yaml.safe_load(resolve_scenario('laship_identification').read_text())
    body = document['scenario']
    body['rig'] = str(resolve_rig_file('laship').resolve())
    body.setdefault('overrides', {}).setdefault('plant_simulator', {}).update(overrides)
    if faults:
        body['faults'] = faults
    scenario_path = directory / 'scenario.yaml'
    scenario_path.write_text(yaml.safe_dump(document))
    bag = directory / 'run'
    write_bag(bag, simulate_scenario(load_scenario(str(scenario_path))))
    return bag


@pytest.fixture(scope='module')
def truth_fit(tmp_path_factory: pytest.TempPathFactory) -> Path:
    directory = tmp_path_factory.mktemp('truth')
    bag = _bag(directory, TRUTH)
    out = directory / 'fit'
    arguments = ['identify', str(bag), '--rig', 'laship', '--out', str(out), '--quiet']
    for key in FACTORS:
        arguments += ['--fit', f'plant_simulator.{key}']
    assert main(arguments) == 0
    return out


def test_every_perturbed_value_is_recovered_within_5_percent_and_3_std(truth_fit: Path) -> None:
    data = json.loads((truth_fit / 'identification.json').read_text())
    for key, truth in TRUTH.items():
        fit = data['parameters'][f'plant_simulator.{key}']
        assert fit['initial'] == SHIPPED[key]
        if key in BARELY_SHOWN and not fit['determined']:
            continue  # reported as not determined: allowed (then no claim is made)
        tolerance = 0.10 if key in BARELY_SHOWN else 0.05
        assert fit['fitted'] == pytest.approx(truth, rel=tolerance), key
        assert abs(fit['fitted'] - truth) <= 3.0 * fit['std'], key  # never a falsely tight std
    assert data['normalised_residual_rms_after'] < 1.2  # down to the sensor noise
    assert data['normalised_residual_rms_before'] > 50.0
    report = (truth_fit / 'report.md').read_text()
    assert 'close to the sensor noise' in report and 'misses something' not in report


def test_the_barely_shown_mass_is_recovered_or_flagged_never_falsely_tight(
    truth_fit: Path,
) -> None:
    fit = json.loads((truth_fit / 'identification.json').read_text())['parameters'][
        'plant_simulator.load.moving_mass_kg'
    ]
    truth = TRUTH['load.moving_mass_kg']
    if fit['determined']:
        assert fit['fitted'] == pytest.approx(truth, rel=0.10)
    assert fit['std'] is None or abs(fit['fitted'] - truth) <= 3.0 * fit['std']
    assert fit['std'] is None or fit['std'] > 0.005 * truth  # its std says it is the weakest


def test_the_written_rig_holds_the_fitted_values_commented_and_the_rest_unchanged(
    truth_fit: Path,
) -> None:
    data = json.loads((truth_fit / 'identification.json').read_text())
    written = truth_fit / 'rig.yaml'
    plant = load_rig_file(written)['plant_simulator']
    original = resolve_rig_file('laship').read_text().splitlines()
    lines = written.read_text().splitlines()
    assert len(lines) == len(original)
    changed = [k for k, (a, b) in enumerate(zip(original, lines, strict=True)) if a != b]
    assert len(changed) == len(FACTORS)
    for key in FACTORS:
        fitted = data['parameters'][f'plant_simulator.{key}']['fitted']
        assert plant[key] == pytest.approx(fitted, rel=1e-5)
        assert isinstance(plant[key], float)
    for k in changed:
        assert re.search(r'# identified from truth\d*/run: [-+.\de]+ \+- ', lines[k]), lines[k]
        assert '(was ' in lines[k]  # the old value and its comment stay
    report = (truth_fit / 'report.md').read_text()
    assert 'Correlations' in report and 'Where the residuals are' in report
    assert (truth_fit / 'fit_residuals.png').stat().st_size > 10_000


# a group of its own (xdist joins this mark with the module's: 'identify_leak'), so that it
# can run on the other worker while the module's group runs
@pytest.mark.xdist_group('leak')
def test_a_bag_with_a_leak_fits_worse_and_the_report_shows_where(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    directory = tmp_path_factory.mktemp('leak')
    bag = _bag(directory, {}, faults=[LEAK])
    recording = recording_from_run(read_bag(bag), name='leak', plant=SHIPPED, source='laship')
    keys = fit_keys(
        [
            'friction.static_positive_n',
            'flow_control_a.from_chamber_conductance_m3_per_s_pa',
            'flow_control_b.from_chamber_conductance_m3_per_s_pa',
            'cylinder.dead_volume_a_m3',
        ],
        SHIPPED,
        source='laship',
    )
    result = identify(recording, SHIPPED, keys, source='laship', max_evaluations=10)
    # a healthy bag fits down to the sensor noise, normalised RMS 0.73 (below 1: the sensors'
    # filters take part of the rig file's noise std), whatever the hidden truth
    assert result.normalised_rms_after > 2.0, result.normalised_rms_after
    worst = result.windows[0]
    # the leak empties chamber a: its pressure is where the model misses most
    assert worst['rms_pressure_a_pa'] > worst['rms_pressure_b_pa']
    report = report_markdown(result, rig='laship')
    assert f'| {worst["start_s"]:.1f} | {worst["end_s"]:.1f} |' in report
    assert 'the model misses something the recording holds' in report


def test_a_key_that_is_no_plant_parameter_is_one_line_naming_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(
        [
            'identify',
            str(tmp_path / 'absent'),
            '--rig',
            'laship',
            '--out',
            str(tmp_path / 'out'),
            '--fit',
            'plant_simulator.sensors.pressure.noise_std_pa',
        ]
    )
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1
    assert 'absent' in err  # the bag is read first: it names the bag
    with pytest.raises(Exception, match='sensors.pressure.noise_std_pa'):
        fit_keys(['plant_simulator.sensors.pressure.noise_std_pa'], SHIPPED, source='laship')
    # a misspelt key: the closest written one, not "write it there"
    with pytest.raises(ConfigError, match=r'did you mean friction.static_positive_n\?$'):
        fit_keys(['plant_simulator.friction.static_positve_n'], SHIPPED, source='laship')
    # bounds beyond what the plant takes (a critical ratio up to 2): refused, not fitted to 1e-16
    ratio = 'flow_control_a.from_chamber_critical_ratio'
    with pytest.raises(ConfigError, match=r'0:2 leaves the range the plant takes, 0 to 0.999'):
        fit_keys([ratio], SHIPPED, source='laship', bounds={ratio: (0.0, 2.0)})
    # an open side is the declared limit; the default decade stays inside the declared range
    conductance = 'flow_control_a.from_chamber_conductance_m3_per_s_pa'
    (key,) = fit_keys([conductance], SHIPPED, source='laship', bounds={conductance: (-inf, 1e-7)})
    assert key.bounds == (0.0, 1e-7)
    (key,) = fit_keys(['gas.polytropic_index'], SHIPPED, source='laship')
    assert key.bounds == (1.0, 1.7)  # not 0.14:14
    (key,) = fit_keys(['pneumatics.laminar_ratio'], SHIPPED, source='laship')
    assert key.bounds[0] <= key.initial <= key.bounds[1] <= 0.99999  # was refused (above 0.99)


def test_a_fit_stopped_before_it_converged_determines_nothing(
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    """``--max-evaluations`` too small: the values are where the fit stopped, none of them
    reported as determined (they were, with a std of the unfinished fit's Jacobian)."""
    directory = tmp_path_factory.mktemp('stopped')
    bag = _bag(directory, TRUTH)
    recording = recording_from_run(read_bag(bag), name='truth', plant=SHIPPED, source='laship')
    keys = fit_keys(list(FACTORS), SHIPPED, source='laship')
    result = identify(recording, SHIPPED, keys, source='laship', max_evaluations=2)
    assert not any(result.determined), result.reasons
    assert all('the fit stopped after 2 evaluations' in r for r in result.reasons), result.reasons
