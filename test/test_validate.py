"""`pneumatic-rig validate`: every row that is off says why; no-number scenarios say what the
paper gives."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pneumatic_rig.cli.simulate import simulate_to
from pneumatic_rig.cli.validate import DEVIATIONS, PAPER_GIVES, PAPER_TEXT_KEYS, validate
from pneumatic_rig.configuration.scenario import available_scenarios, load_scenario

NO_REASON = 'no reason is recorded'


def _sections(report: str) -> dict[str, str]:
    """Scenario name -> its section of VALIDATION.md."""
    parts = re.split(r'^## ', report, flags=re.M)[1:]
    return {part.split('\n', 1)[0].strip(): part for part in parts}


def _summary(report: str) -> dict[str, str]:
    """Scenario name -> its cell in the summary table."""
    table = report.split('| scenario | paper figures met |', 1)[1].split('\n\n', 1)[0]
    rows = [line.split('|') for line in table.splitlines() if line.startswith('| ')]
    return {row[1].strip(): row[2].strip() for row in rows}


def _rows(section: str) -> dict[str, str]:
    """Metric -> its verdict cell."""
    rows = re.findall(r'^\| `([a-z_]+)` \|.*\| ([^|]*) \|$', section, flags=re.M)
    return dict(rows)


def _remarks(section: str) -> dict[str, str]:
    """Metric -> the remark below the table."""
    return dict(re.findall(r'^- `([a-z_]+)`: (.*)$', section, flags=re.M))


@pytest.fixture(scope='module')
def report(tmp_path_factory: pytest.TempPathFactory) -> str:
    """VALIDATION.md of the IPA step, simulated, and the IPA sine (no numbers in the paper).

    The sine's metrics are stand-ins: what the report says for it does not depend on them.
    """

    def simulate(name: str, out_dir: Path, *, progress: bool) -> dict:
        if name in ('ipa_sine', 'laship_identification'):
            return {'max_abs_error_m': 0.0035, 'rms_error_m': 0.0009, 'overshoot_percent': None}
        return simulate_to(name, out_dir, plots=False, progress=progress)

    out = tmp_path_factory.mktemp('validate')
    # a user's scenario with the paper's figures and no source line: still compared
    shipped = load_scenario('ipa_step').path.read_text(encoding='utf-8')
    mine = out / 'my_step.yaml'
    mine.write_text(shipped.replace('    source: Faudzi 2012 Table II (Fig. 7)\n', ''))
    scenarios = ['ipa_step', 'ipa_sine', 'laship_identification', str(mine)]
    path = validate(out, scenarios=scenarios, simulate=simulate, progress=False)
    return Path(path).read_text(encoding='utf-8')


def test_the_ipa_settling_time_is_off_and_says_why(report: str) -> None:
    section = _sections(report)['ipa_step']
    assert '**off**' in _rows(section)['settling_time_s']
    why = _remarks(section)['settling_time_s']
    assert why.startswith('**off:**')
    assert DEVIATIONS['ipa_step', 'settling_time_s'] in why
    assert 'settling_time_s' in _summary(report)['ipa_step']


def test_every_row_that_is_off_says_why(report: str) -> None:
    for name, section in _sections(report).items():
        if name not in available_scenarios():
            continue  # a user's scenario: an unexplained deviation is flagged as such
        remarks = _remarks(section)
        for key, verdict in _rows(section).items():
            if 'off' in verdict:
                assert key in remarks, (name, key)
                assert NO_REASON not in remarks[key], (name, key)


def test_a_scenario_without_paper_numbers_says_what_the_paper_gives(report: str) -> None:
    cell = _summary(report)['ipa_sine']
    assert '0 / 0' not in cell
    assert 'no numbers published' in cell
    section = _sections(report)['ipa_sine']
    assert PAPER_GIVES['ipa_sine'] in section
    assert '| metric |' not in section  # no empty table of figures
    assert 'Ours, to read beside the figure: `max_abs_error_m` 0.0035, `rms_error_m`' in section
    assert '`overshoot_percent`' not in section  # a metric that does not apply is left out


def test_every_shipped_scenario_without_numbers_has_what_the_paper_gives() -> None:
    for name in available_scenarios():
        paper = load_scenario(name).paper
        if 'source' in paper and not set(paper) - set(PAPER_TEXT_KEYS):
            assert paper.get('gives') or PAPER_GIVES.get(name), name


def test_a_row_off_without_a_recorded_reason_is_flagged(tmp_path: Path) -> None:
    def simulate(name: str, out_dir: Path, *, progress: bool) -> dict:
        return {'overshoot_percent': 99.0, 'settling_time_s': 0.9}

    report = Path(validate(tmp_path, scenarios=['ipa_step'], simulate=simulate)).read_text()
    section = _sections(report)['ipa_step']
    assert '**off**' in _rows(section)['overshoot_percent']
    assert NO_REASON in _remarks(section)['overshoot_percent']
    assert _rows(section)['rise_time_s'] == '— (no value of ours)'


def test_a_reason_beside_the_figure_in_the_scenario_file_is_used(tmp_path: Path) -> None:
    scenario = tmp_path / 'slow_step.yaml'
    text = load_scenario('ipa_step').path.read_text(encoding='utf-8')
    paper = text.index('  paper:')
    scenario.write_text(
        text[:paper]
        + '  paper:\n    source: a test\n'
        + '    settling_time_s: {max: 0.1, why: the test wants it off}\n',
        encoding='utf-8',
    )

    def simulate(name: str, out_dir: Path, *, progress: bool) -> dict:
        return {'settling_time_s': 0.9}

    report = Path(validate(tmp_path / 'out', scenarios=[str(scenario)], simulate=simulate))
    section = _sections(report.read_text())['slow_step']
    assert _remarks(section)['settling_time_s'] == '**off:** the test wants it off'


def test_a_scenario_of_no_paper_asked_for_by_name_is_not_passed_off_as_one(report: str) -> None:
    """``validate --scenarios laship_identification``: an identification run, no paper figure."""
    assert _summary(report)['laship_identification'] == 'not a paper scenario: its plots below'
    section = _sections(report)['laship_identification']
    assert 'Not a paper scenario' in section and 'figure' not in section, section
    assert '| metric | paper | ours |' in _sections(report)['my_step']  # figures, no source
