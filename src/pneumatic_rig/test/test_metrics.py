"""Metrics against independent oracles: analytic second-order step response, sines, switchings."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from pneumatic_rig.analysis.metrics import (
    METRIC_KEYS,
    compute_metrics,
    constant_segments,
    find_first_step,
    tracking_error,
    write_metrics,
)
from pneumatic_rig.analysis.run_data import RunData, TimeSeries
from scipy.optimize import brentq

#: the documented order (test_contract_docs.py pins METRIC_KEYS to docs/ARCHITECTURE.md)
CONTRACT_KEYS = list(METRIC_KEYS)
STEP_KEYS = (
    'overshoot_percent',
    'peak_time_s',
    'rise_time_s',
    'settling_time_s',
    'steady_state_error_percent',
)
DT = 1e-3


def second_order(tau: np.ndarray | float, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn² / (s² + 2 ζ wn s + wn²), 0 < ζ < 1; 0 for tau < 0."""
    tau = np.asarray(tau, dtype=float)
    wd = wn * math.sqrt(1 - zeta**2)
    tt = np.clip(tau, 0.0, None)
    s = 1 - np.exp(-zeta * wn * tt) * (
        np.cos(wd * tt) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tt)
    )
    return np.where(tau >= 0, s, 0.0)


def step_run(
    zeta: float,
    wn: float,
    *,
    r0: float,
    r1: float,
    t_step: float,
    duration: float,
    setpoint_dt: float = 0.01,
    mode: str = 'position',
) -> RunData:
    t = np.arange(round(duration / DT)) * DT
    ts = np.arange(round(duration / setpoint_dt)) * setpoint_dt
    y = r0 + (r1 - r0) * second_order(t - t_step, zeta, wn)
    ref = TimeSeries(ts, np.where(ts >= t_step - 1e-12, r1, r0))
    meas = TimeSeries(t, y)
    if mode == 'force':
        return RunData(setpoint=ref, piston_effort=meas, mode='force', scenario='step_force')
    return RunData(setpoint=ref, encoder_position=meas, scenario='step')


# ---------------------------------------------------------------- step response oracle


@pytest.mark.parametrize(
    ('zeta', 'wn', 'r0', 'r1'),
    [
        (0.3, 10.0, 0.02, 0.12),  # upward step
        (0.5, 25.0, 0.15, 0.05),  # downward step
        (0.15, 6.0, 0.0, 0.2),  # lightly damped, slow
    ],
)
def test_underdamped_step_against_analytic_formulas(
    zeta: float, wn: float, r0: float, r1: float
) -> None:
    t_step = 1.0
    run = step_run(zeta, wn, r0=r0, r1=r1, t_step=t_step, duration=12.0)
    m = compute_metrics(run)
    wd = wn * math.sqrt(1 - zeta**2)

    overshoot = 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m['overshoot_percent'] == pytest.approx(overshoot, abs=1e-3)
    assert m['peak_time_s'] == pytest.approx(math.pi / wd, abs=DT)

    t_peak = math.pi / wd
    t10 = brentq(lambda x: second_order(x, zeta, wn) - 0.1, 0.0, t_peak)
    t90 = brentq(lambda x: second_order(x, zeta, wn) - 0.9, 0.0, t_peak)
    assert m['rise_time_s'] == pytest.approx(t90 - t10, abs=1e-4)

    # Exact 2 % settling time: the last crossing of the band, by a dense search then brentq.
    dense = np.arange(0.0, 10.0, 1e-5)
    outside = np.flatnonzero(np.abs(second_order(dense, zeta, wn) - 1) > 0.02)
    j = outside[-1]
    side = np.sign(second_order(dense[j], zeta, wn) - 1)
    t_settle = brentq(
        lambda x: side * (second_order(x, zeta, wn) - 1) - 0.02, dense[j], dense[j + 1]
    )
    assert m['settling_time_s'] == pytest.approx(t_settle, abs=1e-4)
    envelope = -math.log(0.02 * math.sqrt(1 - zeta**2)) / (zeta * wn)
    assert m['settling_time_s'] <= envelope  # inside the exponential envelope bound

    # What is left of the decay over the last 1 s (lightly damped: not quite zero).
    tail = np.arange(10999, 12000) * DT - t_step  # last 1 s, both ends included
    residual = 1 - second_order(tail, zeta, wn)
    assert m['steady_state_error_percent'] == pytest.approx(100 * abs(residual.mean()), abs=1e-9)
    assert m['steady_state_error_m'] == pytest.approx(
        abs(r1 - r0) * np.abs(residual).mean(), abs=1e-12
    )
    assert m['steady_state_error_percent'] < 1e-3
    assert m['steady_state_error_n'] is None
    assert m['max_abs_error_m'] == pytest.approx(abs(r1 - r0), rel=1e-9)  # right at the step
    assert m['sim_time_s'] == pytest.approx(12.0 - DT)


def test_step_metrics_are_measured_from_the_step_time() -> None:
    early = compute_metrics(step_run(0.3, 10.0, r0=0.0, r1=0.1, t_step=1.0, duration=8.0))
    late = compute_metrics(step_run(0.3, 10.0, r0=0.0, r1=0.1, t_step=3.5, duration=10.5))
    for key in STEP_KEYS:
        assert late[key] == pytest.approx(early[key], abs=2 * DT), key


def test_force_mode_fills_newton_keys() -> None:
    run = step_run(0.4, 15.0, r0=0.0, r1=200.0, t_step=1.0, duration=6.0, mode='force')
    m = compute_metrics(run)
    assert m['overshoot_percent'] == pytest.approx(
        100 * math.exp(-0.4 * math.pi / math.sqrt(0.84)), abs=1e-3
    )
    for key in ('steady_state_error', 'max_abs_error', 'rms_error'):
        assert m[f'{key}_m'] is None
        assert m[f'{key}_n'] is not None
    assert m['max_abs_error_n'] == pytest.approx(200.0)


def test_open_loop_has_no_tracking_figures_but_the_rest() -> None:
    """Open loop the setpoint is the command u [-]: a step of u is no position step to
    measure against (it would be an error of ~u metres), so every tracking figure is null."""
    closed_run = step_run(0.4, 15.0, r0=0.0, r1=0.5, t_step=1.0, duration=6.0)
    run = dataclasses.replace(closed_run, mode='open_loop')
    closed = compute_metrics(closed_run)
    assert closed['overshoot_percent'] is not None and closed['segments']  # the same samples
    m = compute_metrics(run)
    assert m['segments'] == []
    for key in (*STEP_KEYS, 'steady_state_error_m', 'max_abs_error_m', 'rms_error_m'):
        assert m[key] is None, key
    for key in ('pressure_a_min_pa', 'pressure_a_max_pa', 'sim_time_s'):
        assert m[key] == closed[key], key


def test_steady_state_error_and_stats_with_known_offsets() -> None:
    """Reference 0 / 0.05 / 0.1 m over [0,3) [3,4) [4,8) s with constant errors +1, +10, -2 mm."""
    t = np.arange(8000) * DT
    r = np.select([t < 3.0, t < 4.0], [0.0, 0.05], 0.1)
    e = np.select([t < 3.0, t < 4.0], [0.001, 0.010], -0.002)
    run = RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, r - e))
    m = compute_metrics(run)
    # The 1 s segment is shorter than 2 s, so its 10 mm do not count.
    assert m['steady_state_error_m'] == pytest.approx(0.002, rel=1e-9)
    late = e[t >= 1.0]
    assert m['max_abs_error_m'] == pytest.approx(0.010, rel=1e-9)
    assert m['rms_error_m'] == pytest.approx(math.sqrt(np.mean(late**2)), rel=1e-9)
    # First step: 0 → 0.05 at 3 s, held 1 s; final error 10 mm = 20 % of the step.
    assert m['steady_state_error_percent'] == pytest.approx(20.0, rel=1e-6)
    assert m['settling_time_s'] is None  # 20 % off: never inside the 2 % band
    assert m['overshoot_percent'] == 0.0


def test_response_that_never_reaches_90_percent() -> None:
    t = np.arange(5000) * DT
    r = np.where(t >= 1.0, 0.1, 0.0)
    y = np.where(t >= 1.0, 0.08 * (1 - np.exp(-(t - 1.0) / 0.2)), 0.0)
    m = compute_metrics(RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, y)))
    assert m['rise_time_s'] is None
    assert m['settling_time_s'] is None
    assert m['overshoot_percent'] == 0.0
    assert m['steady_state_error_percent'] == pytest.approx(20.0, abs=1e-3)


# ---------------------------------------------------------------- sines


@pytest.mark.parametrize(('amp_err', 'freq_hz', 'phase'), [(0.004, 1.0, 0.3), (0.0005, 0.5, -1.0)])
def test_sine_tracking_error_amplitude(amp_err: float, freq_hz: float, phase: float) -> None:
    """Error e = E sin(wt + phase) exactly; 10 s after the first second = whole periods."""
    t = np.arange(11000) * DT
    w = 2 * math.pi * freq_hz
    r = 0.1 + 0.05 * np.sin(w * t)
    y = r - amp_err * np.sin(w * t + phase)
    m = compute_metrics(
        RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, y), scenario='sine'),
        wall_time_s=2.0,
    )
    assert m['max_abs_error_m'] == pytest.approx(amp_err, rel=1e-5)
    assert m['rms_error_m'] == pytest.approx(amp_err / math.sqrt(2), rel=1e-4)
    assert m['steady_state_error_m'] is None  # no constant segment
    for key in STEP_KEYS:
        assert m[key] is None, key
    assert m['real_time_factor'] == pytest.approx(m['sim_time_s'] / 2.0)


def test_sample_and_hold_onto_encoder_times() -> None:
    ref = TimeSeries([0.0, 0.01, 0.02], [1.0, 2.0, 3.0])
    meas = TimeSeries([-0.005, 0.0, 0.005, 0.01, 0.0149, 0.025], np.zeros(6))
    err = tracking_error(ref, meas)
    np.testing.assert_array_equal(err.t, [0.0, 0.005, 0.01, 0.0149, 0.025])
    np.testing.assert_array_equal(err.y, [1.0, 1.0, 2.0, 2.0, 3.0])


def test_constant_segments_and_first_step() -> None:
    ref = TimeSeries([0.0, 0.5, 1.0, 1.5, 2.0, 4.0], [0.0, 0.0, 0.1, 0.1, 0.1, 0.3])
    segs = constant_segments(ref, 6.0)
    assert [(s.start_s, s.end_s, s.value) for s in segs] == [
        (0.0, 1.0, 0.0),
        (1.0, 4.0, 0.1),
        (4.0, 6.0, 0.3),
    ]
    step = find_first_step(ref, 6.0)
    assert step is not None
    assert (step.time_s, step.r0, step.r1, step.end_s) == (1.0, 0.0, 0.1, 4.0)
    ramp = TimeSeries(np.arange(100) * 0.01, np.arange(100) * 0.001)
    assert find_first_step(ramp, 1.0) is None


# ---------------------------------------------------------------- valves, pressures, keys


@pytest.mark.parametrize(
    ('gates', 'expected'),
    [
        ([False, False, True, True, False, True, False, False], 4),
        ([True, False], 1),
        ([True, True, True], 0),
        ([False], 0),
        ([], None),
    ],
)
def test_switch_counting(gates: list[bool], expected: int | None) -> None:
    t = np.arange(len(gates)) * DT
    run = RunData(gate_a=TimeSeries(t, np.array(gates, dtype=bool)))
    assert compute_metrics(run)['valve_a_switches'] == expected
    assert compute_metrics(run)['valve_b_switches'] is None


def test_pwm_switch_count() -> None:
    """50 Hz PWM at duty 0.3 for 2 s sampled at 1 kHz: 100 falling + 99 rising edges."""
    t = np.arange(2000) * DT
    gate = ((t * 50.0 + 1e-9) % 1.0) < 0.3
    m = compute_metrics(RunData(gate_b=TimeSeries(t, gate)))
    assert m['valve_b_switches'] == 199


def test_keys_pressures_air_and_nulls() -> None:
    t = np.arange(3000) * DT
    run = RunData(
        pressure_a=TimeSeries(t, 2e5 + 1e5 * np.sin(t)),
        pressure_b=TimeSeries(t, np.linspace(6e5, 1.5e5, t.size)),
        air_consumption_kg=3.5e-3,
        scenario='pressures_only',
    )
    m = compute_metrics(run)
    assert list(m) == CONTRACT_KEYS == list(METRIC_KEYS)
    assert m['pressure_a_min_pa'] == pytest.approx(2e5)
    assert m['pressure_a_max_pa'] == pytest.approx(3e5, rel=1e-7)  # sin peaks at pi/2 s
    assert (m['pressure_b_min_pa'], m['pressure_b_max_pa']) == (1.5e5, 6e5)
    assert m['air_consumption_kg'] == 3.5e-3
    assert m['scenario'] == 'pressures_only'
    assert m['wall_time_s'] is None and m['real_time_factor'] is None
    for key in (
        'steady_state_error_m',
        'max_abs_error_m',
        'rms_error_m',
        *STEP_KEYS,
        'valve_a_switches',
    ):
        assert m[key] is None, key


def test_empty_run_has_every_key() -> None:
    m = compute_metrics(RunData())
    assert list(m) == CONTRACT_KEYS
    assert m['sim_time_s'] == 0.0
    assert m['segments'] == []  # a list, empty: no setpoint
    others = ('scenario', 'sim_time_s', 'segments')
    assert all(m[k] is None for k in CONTRACT_KEYS if k not in others)


def test_sim_time_override() -> None:
    m = compute_metrics(
        RunData(setpoint=TimeSeries([0.0, 14.999], [0.0, 0.0])), sim_time_s=15.0, wall_time_s=3.0
    )
    assert m['sim_time_s'] == 15.0
    assert m['real_time_factor'] == 5.0


def test_write_metrics_never_writes_nan(tmp_path: Path) -> None:
    metrics = compute_metrics(RunData(scenario='x'))
    metrics['rms_error_m'] = float('nan')
    metrics['max_abs_error_m'] = np.float64('inf')
    metrics['valve_a_switches'] = np.int64(7)
    metrics['overshoot_percent'] = np.float64(12.5)
    del metrics['air_consumption_kg']
    path = tmp_path / 'metrics.json'
    write_metrics(path, metrics)
    text = path.read_text()

    def refuse(token: str) -> None:
        raise AssertionError(f'non-JSON constant {token} written')

    data = json.loads(text, parse_constant=refuse)
    assert list(data) == CONTRACT_KEYS
    assert data['rms_error_m'] is None and data['max_abs_error_m'] is None
    assert data['valve_a_switches'] == 7 and data['overshoot_percent'] == 12.5
    assert data['air_consumption_kg'] is None
    assert text.startswith('{\n  "scenario": "x"')
