"""What a user reads: the summary after a run and the harness's messages, from known runs.

The harness's RigRun is built here from a constructed run (no ROS): its messages are text
about the arrays, whatever ran them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.analysis.metrics import compute_metrics
from pneumatic_rig.analysis.run_data import RunData, TimeSeries
from pneumatic_rig.cli.outputs import SUMMARY_KEYS, print_summary
from pneumatic_rig.testing.harness import RigAssertionError, RigRun

DT = 1e-3


def offset_step_run(
    duration_s: float, step_s: float, error_m: float, *, delay_s: float = 0.0
) -> RunData:
    """0.07 m until ``step_s``, then 0.08 m; the response follows ``delay_s`` later, then
    lags by a constant ``error_m``."""
    t = np.arange(round(duration_s / DT)) * DT
    r = np.where(t >= step_s - 1e-12, 0.08, 0.07)
    y = np.where(t >= step_s + delay_s - 1e-12, 0.08 - error_m, 0.07)
    return RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, y), scenario='offset')


def rig_run_of(run: RunData, tmp_path: Path) -> RigRun:
    return RigRun(
        controller='a constructed run',
        execution='lockstep',
        domain_id=0,
        out_dir=tmp_path,
        run=run,
        metrics=compute_metrics(run),
        wall_time_s=1.0,
        setup_time_s=0.0,
    )


def test_the_summary_prints_the_steady_state_percent_and_the_segments(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    metrics = compute_metrics(offset_step_run(6.0, 2.5, 1e-4))
    print_summary(metrics, tmp_path)
    out = capsys.readouterr().out
    assert 'steady_state_error_percent' in SUMMARY_KEYS
    # 0.1 mm of a 10 mm step
    assert 'steady_state_error_percent   1' in out
    assert 'segments (mm, s, %):' in out
    rows = out.split('segments (mm, s, %):\n', 1)[1].splitlines()[1:3]
    assert rows[0].split()[:2] == ['0', '70'] and rows[1].split()[:3] == ['2.5', '80', '0.1']


def test_a_run_too_short_to_check_says_what_it_did(tmp_path: Path) -> None:
    run = rig_run_of(offset_step_run(1.5, 0.3, 4e-4, delay_s=0.2), tmp_path)
    with pytest.raises(RigAssertionError) as failure:
        run.assert_settles(within_s=1.5, tolerance=5e-4)
    text = str(failure.value)
    assert 'NOT CHECKED: no setpoint segment is longer than 1.5 s' in text
    assert 'final |error| 0.400 mm' in text
    assert 'after its last setpoint change (at 0.300 s)' in text
    # 10 mm off until 0.5 s, then 0.4 mm: inside the 0.5 mm band from 0.5 s to the end at 1.499 s
    assert 'inside the band for good from 0.500 s (0.200 s after the last change)' in text
    assert '0.999 s until the end' in text


def test_no_steady_state_after_the_step_is_said_with_the_run(tmp_path: Path) -> None:
    run = rig_run_of(offset_step_run(3.5, 2.0, 2e-3), tmp_path)
    with pytest.raises(RigAssertionError) as failure:
        run.assert_steady_state_error_below(3e-4)
    text = str(failure.value)
    assert 'no setpoint segment of 2 s or more after the first setpoint change' in text
    assert 'final |error| 2.000 mm' in text and 'outside the band at the end' in text


def test_the_steady_state_assertion_ignores_the_initial_hold(tmp_path: Path) -> None:
    """Moved 2.1 mm at start-up, 0.29 mm off after the step: settles and passes both checks."""
    t = np.arange(8000) * DT
    r = np.where(t < 3.0, 0.05, 0.10)
    e = np.where(t < 3.0, 2.1e-3, 0.29e-3)
    data = RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, r - e))
    run = rig_run_of(data, tmp_path)
    run.assert_settles(within_s=1.0, tolerance=5e-4).assert_steady_state_error_below(3e-4)
    assert 'steady-state error 0.290 mm (initial hold 2.100 mm)' in run.summary()


def test_a_controller_that_never_switched_shows_zero_switches(tmp_path: Path) -> None:
    run = rig_run_of(offset_step_run(3.0, 1.0, 0.0), tmp_path)
    assert run.metrics['valve_a_switches'] is None  # no gate message in the run
    assert 'valve switches a 0, b 0' in run.summary()


def test_a_wall_clock_run_whose_plant_fell_behind_is_reported_not_passed_off() -> None:
    """``run`` in real time on a starved machine: its figures are not the rig's, and it says so
    (the piston state comes once per plant tick, whatever the sensor faults)."""
    from pneumatic_rig.cli.run import missed_states_warning

    ticks = 100.0 + np.arange(1, 15001) * 1e-3  # 15 s at 1 kHz
    assert missed_states_warning(ticks, 15.0) is None
    assert missed_states_warning(np.delete(ticks, slice(0, None, 50)), 15.0) is None  # 2 % late
    starved = np.delete(ticks, slice(5000, 10000))  # 5 s without a tick
    warning = missed_states_warning(starved, 15.0)
    assert warning is not None and '10000 of the 15000 plant states of the 15 s run (66.7 %)' in (
        warning
    )
    stopped = missed_states_warning(ticks[:9000], 15.0)  # the last 6 s missing
    assert stopped is not None and '9000 of the 15000' in stopped
    assert 'next to no plant state' in missed_states_warning(np.full(5, 100.0), 15.0)
