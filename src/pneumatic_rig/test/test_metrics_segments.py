"""Per-segment metrics, the initial hold apart, force metrics on the PWM-period mean.

Every expected value comes from how the signal is built (a second-order step response's
analytic overshoot, a constant offset, a zero-mean PWM ripple), not from the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pneumatic_rig.analysis.metrics import (
    SEGMENT_KEYS,
    PwmPeriod,
    compute_metrics,
    period_means,
    pwm_period,
)
from pneumatic_rig.analysis.run_data import RunData, TimeSeries

DT = 1e-3


def second_order(tau: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of wn² / (s² + 2 ζ wn s + wn²), 0 < ζ < 1; 0 for tau < 0."""
    wd = wn * math.sqrt(1 - zeta**2)
    tt = np.clip(tau, 0.0, None)
    s = 1 - np.exp(-zeta * wn * tt) * (
        np.cos(wd * tt) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * tt)
    )
    return np.where(tau >= 0, s, 0.0)


def overshoot_of(zeta: float) -> float:
    """Percent overshoot of the second-order step response."""
    return 100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))


def multi_step(
    levels: list[float], times: list[float], zetas: list[float], duration: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A staircase reference and a response that follows each step as a second-order system."""
    t = np.arange(round(duration / DT)) * DT
    r = np.full(t.size, levels[0])
    y = np.full(t.size, levels[0])
    for k, (t_step, zeta) in enumerate(zip(times, zetas, strict=True)):
        r[t >= t_step - 1e-12] = levels[k + 1]
        y = y + (levels[k + 1] - levels[k]) * second_order(t - t_step, zeta, 8.0)
    return t, r, y


def test_the_initial_hold_does_not_set_the_steady_state_error() -> None:
    """The user's case: moved 2.1 mm at start-up, 0.29 mm off after the step."""
    t = np.arange(8000) * DT
    r = np.where(t < 3.0, 0.05, 0.10)
    e = np.where(t < 3.0, 2.1e-3, 0.29e-3)
    m = compute_metrics(RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, r - e)))
    assert m['steady_state_error_m'] == pytest.approx(0.29e-3, rel=1e-9)
    assert m['initial_hold_error_m'] == pytest.approx(2.1e-3, rel=1e-9)
    assert m['initial_hold_error_n'] is None
    first, step = m['segments']
    assert (first['start_s'], first['reference'], first['step']) == (0.0, 0.05, None)
    assert first['steady_state_error'] == pytest.approx(2.1e-3, rel=1e-9)
    assert step['start_s'] == pytest.approx(3.0) and step['step'] == pytest.approx(0.05)
    assert step['unit'] == 'm'


def test_every_step_of_a_staircase_has_its_own_response() -> None:
    zetas = [0.2, 0.45, 0.7]
    t, r, y = multi_step([0.02, 0.06, 0.03, 0.09], [5.0, 12.0, 19.0], zetas, 26.0)
    m = compute_metrics(RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, y)))
    segments = m['segments']
    assert [list(seg) for seg in segments] == [list(SEGMENT_KEYS)] * 4
    assert [seg['reference'] for seg in segments] == [0.02, 0.06, 0.03, 0.09]
    assert [seg['start_s'] for seg in segments] == pytest.approx([0.0, 5.0, 12.0, 19.0])
    assert [seg['step'] for seg in segments[1:]] == pytest.approx([0.04, -0.03, 0.06])
    for seg, zeta in zip(segments[1:], zetas, strict=True):
        assert seg['overshoot_percent'] == pytest.approx(overshoot_of(zeta), abs=1e-3)
        assert seg['peak_time_s'] == pytest.approx(math.pi / (8 * math.sqrt(1 - zeta**2)), abs=DT)
    # the headline step keys are the first step's
    assert m['overshoot_percent'] == segments[1]['overshoot_percent']
    assert m['settling_time_s'] == segments[1]['settling_time_s']
    for key in SEGMENT_KEYS[6:]:
        assert segments[0][key] is None, key


def test_a_ramp_into_a_hold_has_no_step_but_a_steady_state() -> None:
    t = np.arange(8000) * DT
    r = np.clip((t - 1.0) * 0.05, 0.0, 0.1)  # 0 until 1 s, ramp to 0.1 at 3 s, hold
    m = compute_metrics(
        RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, r - 1e-4))
    )
    assert m['overshoot_percent'] is None and m['settling_time_s'] is None
    assert [seg['step'] for seg in m['segments']] == [None, None]
    assert m['segments'][-1]['start_s'] == pytest.approx(3.0)
    assert m['steady_state_error_m'] == pytest.approx(1e-4, rel=1e-6)


def test_a_sine_lists_only_its_first_sample_as_a_segment() -> None:
    t = np.arange(5000) * DT
    r = 0.1 + 0.01 * np.sin(2 * math.pi * t)
    m = compute_metrics(RunData(setpoint=TimeSeries(t, r), encoder_position=TimeSeries(t, r)))
    assert len(m['segments']) == 1 and m['segments'][0]['steady_state_error'] is None
    assert m['steady_state_error_m'] is None and m['initial_hold_error_m'] is None


# ---------------------------------------------------------------- force on the PWM period


def pwm_force_run(zeta: float, ripple_n: float, duty: float, period_s: float = 0.02) -> RunData:
    """A 0 -> 20 N step answered as a second-order system, plus a zero-mean PWM ripple.

    Valve a's gate is on for ``duty`` of every period from its start; the force is
    ``+ripple (1 - duty)`` while it is on and ``-ripple duty`` while off: its mean over every
    period is 0, so the PWM-period mean is the step response averaged over the period.
    """
    t = np.arange(round(10.0 / DT)) * DT
    r = np.where(t >= 3.0 - 1e-12, 20.0, 0.0)
    phase = np.round(t / DT).astype(int) % round(period_s / DT)
    on = phase < round(duty * period_s / DT)
    ripple = np.where(on, ripple_n * (1 - duty), -ripple_n * duty)
    force = 20.0 * second_order(t - 3.0, zeta, 6.0) + ripple
    return RunData(
        setpoint=TimeSeries(t, r),
        piston_effort=TimeSeries(t, force),
        gate_a=TimeSeries(t, on),
        gate_b=TimeSeries(t, np.ones(t.size, dtype=bool)),
        mode='force',
    )


def test_force_metrics_see_the_mean_force_not_the_pwm_ripple() -> None:
    run = pwm_force_run(zeta=0.5, ripple_n=30.0, duty=0.3)
    m = compute_metrics(run)
    assert m['force_mean_period_s'] == pytest.approx(0.02, rel=1e-9)
    # the period mean of a slow response: its peak within a fraction of a percent point
    assert m['overshoot_percent'] == pytest.approx(overshoot_of(0.5), abs=0.5)
    # the ripple alone is +21 / -9 N: on the raw force the overshoot would exceed 100 %
    assert m['steady_state_error_n'] < 0.01
    assert m['max_abs_error_n'] == pytest.approx(20.0, abs=0.5)  # at the step
    assert m['segments'][1]['unit'] == 'N'


def test_force_without_gates_is_taken_as_it_is() -> None:
    run = pwm_force_run(zeta=0.5, ripple_n=30.0, duty=0.3)
    run.gate_a = TimeSeries.empty(boolean=True)
    run.gate_b = TimeSeries.empty(boolean=True)
    m = compute_metrics(run)
    assert m['force_mean_period_s'] is None
    assert m['overshoot_percent'] > 100.0  # the ripple's +21 N on a 20 N step


def test_pwm_period_from_gates_with_skipped_pulses() -> None:
    """Period 33 ms from 0.7 s on, pulses only in some periods: period and starts recovered."""
    starts = 0.7 + 0.033 * np.array([0, 1, 2, 4, 5, 9, 10, 11, 30, 31])
    t = np.sort(np.concatenate((starts, starts + 0.01)))
    gate = TimeSeries(t, np.tile([True, False], starts.size))
    periods = pwm_period(gate)
    assert periods is not None
    assert periods.period_s == pytest.approx(0.033, rel=1e-9)
    index = (periods.anchor_s - 0.7) / 0.033  # a period start: on the 33 ms grid from 0.7 s
    assert index == pytest.approx(round(index), abs=1e-6)
    assert pwm_period(TimeSeries(t[:4], np.array([True, False, True, False]))) is None


def test_period_means_cancel_a_ripple_at_the_pwm_frequency() -> None:
    t = np.arange(2000) * DT
    y = 5.0 + 3.0 * np.sin(2 * math.pi * 50.0 * t)
    means = period_means(TimeSeries(t, y), PwmPeriod(0.02, 0.0))
    np.testing.assert_allclose(means.y, 5.0, atol=1e-9)
    np.testing.assert_allclose(np.diff(means.t), 0.02)
    assert 0.0 < means.t[0] < means.t[-1] < 2.0  # at the middles of periods inside the run
