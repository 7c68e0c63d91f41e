"""`pneumatic-rig compare`: two runs aligned in time, labelled, their differences tabled."""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import fields
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.analysis.bag import write_bag
from pneumatic_rig.analysis.comparison import (
    ALIGN_OFFSET,
    ALIGN_REFERENCE,
    ComparisonError,
    compare_runs,
    first_reference_change_s,
)
from pneumatic_rig.analysis.run_data import RunData, TimeSeries
from pneumatic_rig.cli.compare import default_labels
from pneumatic_rig.cli.main import main
from pneumatic_rig.configuration.scenario import load_scenario
from pneumatic_rig.runtime.simulation import simulate_scenario

STEP_M = 0.002  # the step of the scenarios below
LAG_S = 2.0  # run B steps this much later than run A
SCENARIO = """\
scenario:
  description: LASHIP step of 2 mm at {step} s
  rig: laship
  duration_s: {duration}
  mode: position
  reference: {{kind: step, initial_value: 0.070, final_value: 0.072, step_time_s: {step}}}
"""


def _simulated(tmp: Path, name: str, step_s: float, duration_s: float) -> RunData:
    path = tmp / f'{name}.yaml'
    path.write_text(SCENARIO.format(step=step_s, duration=duration_s), encoding='utf-8')
    return simulate_scenario(load_scenario(str(path)))


def _delayed(run: RunData, lag_s: float) -> RunData:
    """``run`` started ``lag_s`` later: every signal holds its first value for ``lag_s``."""
    signals = {}
    for name, ts in run.series().items():
        if len(ts):
            ts = TimeSeries(
                np.concatenate(([ts.t[0]], ts.t + lag_s)), np.concatenate((ts.y[:1], ts.y))
            )
        signals[name] = ts
    meta = {f.name: getattr(run, f.name) for f in fields(run) if f.name not in RunData.SIGNALS}
    return RunData(**signals, **meta)


def _constant_setpoint(run: RunData) -> RunData:
    meta = {f.name: getattr(run, f.name) for f in fields(run) if f.name not in RunData.SIGNALS}
    signals = run.series()
    signals['setpoint'] = TimeSeries(run.setpoint.t, np.full(len(run.setpoint), 0.070))
    return RunData(**signals, **meta)


@pytest.fixture(scope='module')
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, RunData]:
    """Two simulations stepping 1 s and 3 s in, the first delayed by 2 s, one without a step."""
    tmp = tmp_path_factory.mktemp('scenarios')
    early = _simulated(tmp, 'early', 1.0, 4.0)
    late = _simulated(tmp, 'late', 1.0 + LAG_S, 4.0 + LAG_S)
    return {
        'early': early,
        'late': late,
        'delayed': _delayed(early, LAG_S),
        'flat': _constant_setpoint(early),
    }


@pytest.fixture(scope='module')
def bags(runs: dict[str, RunData], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The runs as bags, each at ``<name>/run`` as `simulate --out <name>` writes it."""
    tmp = tmp_path_factory.mktemp('bags')
    paths = {}
    for name in ('early', 'late', 'flat'):
        paths[name] = tmp / name / 'run'
        write_bag(paths[name], runs[name])
    return paths


@pytest.fixture(scope='module')
def cli_compare(bags: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict:
    """`compare early late --labels sim rig` once: status, stdout, the output directory."""
    out_dir = tmp_path_factory.mktemp('cli') / 'cmp'
    capture = io.StringIO()
    with contextlib.redirect_stdout(capture):
        status = main(
            ['compare', str(bags['early']), str(bags['late']), '--out', str(out_dir)]
            + ['--labels', 'sim', 'rig']
        )
    return {'status': status, 'out': capture.getvalue(), 'dir': out_dir}


def test_steps_2_s_apart_are_aligned_on_the_first_reference_change(
    runs: dict[str, RunData],
) -> None:
    aligned = compare_runs(runs['early'], runs['late'], labels=('sim', 'rig'))
    assert aligned.aligned_on == ALIGN_REFERENCE
    assert aligned.offset_s == pytest.approx(LAG_S, abs=1e-3)
    assert aligned.overlap_s > 3.0
    # the same 2 mm step once aligned: equal references, responses within a fraction of it
    assert aligned.difference('setpoint').max_abs == pytest.approx(0.0, abs=1e-12)
    assert aligned.difference('position').rms < 0.1 * STEP_M

    # not aligned (offset 0), the same runs differ by far more
    raw = compare_runs(runs['early'], runs['late'], offset_s=0.0)
    assert raw.aligned_on == ALIGN_OFFSET
    assert raw.difference('setpoint').max_abs == pytest.approx(STEP_M)
    for signal in ('position', 'pressure_a', 'pressure_b'):
        assert aligned.difference(signal).rms < raw.difference(signal).rms, signal
    assert aligned.difference('position').rms < 0.2 * raw.difference('position').rms


@pytest.mark.parametrize('offset_s', [None, LAG_S])
def test_a_run_delayed_by_2_s_differs_by_nothing_once_aligned(
    runs: dict[str, RunData], offset_s: float | None
) -> None:
    result = compare_runs(runs['early'], runs['delayed'], offset_s=offset_s)
    assert result.offset_s == pytest.approx(LAG_S, abs=1e-12)
    assert result.overlap_end_s - result.overlap_start_s == pytest.approx(
        runs['early'].duration_s()
    )
    for signal in ('setpoint', 'position', 'pressure_a', 'pressure_b'):
        row = result.difference(signal)
        assert row.samples > 1, signal
        assert row.max_abs < (1e-3 if signal.startswith('pressure') else 1e-12), signal


def test_the_cli_prints_and_writes_the_differences_beside_the_plots(cli_compare: dict) -> None:
    assert cli_compare['status'] == 0
    out, out_dir = cli_compare['out'], cli_compare['dir']
    result = json.loads((out_dir / 'differences.json').read_text(encoding='utf-8'))
    assert result['aligned_on'] == ALIGN_REFERENCE
    assert result['offset_s'] == pytest.approx(LAG_S, abs=1e-3)
    for signal in ('position', 'pressure_a', 'pressure_b'):
        assert {'rms', 'max_abs'} <= set(result['differences'][signal]), signal
    assert 'rig is +2.000 s from sim' in out
    for row in ('position [mm]', 'pressure a [bar]', 'pressure b [bar]'):
        line = next(line for line in out.splitlines() if line.startswith(row))
        assert len(line.split()) == len(row.split()) + 3  # rms, max |diff|, mean
    assert (out_dir / 'compare_overview.png').stat().st_size > 10_000


def test_labels_name_the_runs_in_the_tables_and_the_json(cli_compare: dict) -> None:
    out, out_dir = cli_compare['out'], cli_compare['dir']
    assert 'difference rig - sim' in out
    header = next(line for line in out.splitlines() if line.startswith('metric'))
    assert header.split() == ['metric', 'sim', 'rig', 'difference']
    assert json.loads((out_dir / 'differences.json').read_text())['labels'] == ['sim', 'rig']
    metrics = json.loads((out_dir / 'compare.json').read_text(encoding='utf-8'))
    assert set(metrics['rise_time_s']) == {'sim', 'rig', 'difference'}


def test_labels_default_to_the_folders_the_bags_are_in(bags: dict[str, Path]) -> None:
    assert default_labels(bags['early'], bags['late']) == ('early', 'late')
    assert default_labels(Path('/a/x/run'), Path('/b/x/run')) == ('x (A)', 'x (B)')
    assert default_labels(Path('/a/sim.mcap.d'), Path('/b/rig')) == ('sim.mcap.d', 'rig')


def test_a_bag_without_a_reference_change_is_one_line_naming_it(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(['compare', str(bags['early']), str(bags['flat']), '--out', str(tmp_path)])
    out, err = capsys.readouterr()
    assert status == 2
    assert out == ''
    assert len(err.strip().splitlines()) == 1
    assert str(bags['flat']) in err
    assert str(bags['early']) not in err
    assert '--offset-s' in err


def test_with_an_offset_a_run_without_a_reference_change_compares(
    runs: dict[str, RunData],
) -> None:
    result = compare_runs(runs['early'], runs['flat'], offset_s=0.0)
    assert result.change_b_s is None
    assert result.difference('position').max_abs == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ComparisonError, match='flat run: its setpoint never changes'):
        compare_runs(runs['early'], runs['flat'], names=('early run', 'flat run'))


def test_equal_labels_are_refused(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(
        ['compare', str(bags['early']), str(bags['late']), '--out', str(tmp_path)]
        + ['--labels', 'x', 'x']
    )
    assert status == 2
    assert 'labels' in capsys.readouterr().err


def test_runs_that_do_not_overlap_have_no_differences() -> None:
    a = RunData(
        setpoint=TimeSeries([0.0, 1.0], [0.0, 0.01]),
        encoder_position=TimeSeries([0.0, 1.0, 2.0], [0.0, 0.0, 0.01]),
    )
    assert first_reference_change_s(a) == 1.0
    comparison = compare_runs(a, a, offset_s=-5.0)
    assert comparison.overlap_s == 0.0
    assert comparison.difference('position').rms is None
