"""Tests of pneumatic_rig_model.pwm against the analytic gate timeline."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest
from pneumatic_rig_model.pwm import Pwm

Edge = tuple[float, bool]


def advance_in_steps(pwm: Pwm, t_end_s: float, step_s: float) -> list[Edge]:
    """Advance with a fixed step (times from the step index) and collect the edges."""
    edges: list[Edge] = []
    t0 = pwm.t_now_s
    n = math.ceil((t_end_s - t0) / step_s - 1e-9)
    for k in range(1, n + 1):
        edges.extend(pwm.advance(min(t0 + k * step_s, t_end_s)))
    return edges


def analytic_edges(period_s: float, duty: float, phase_s: float, periods: int) -> list[Edge]:
    edges: list[Edge] = []
    for k in range(periods):
        start = phase_s + k * period_s
        edges.append((start, True))
        edges.append((start + duty * period_s, False))
    return edges


def on_time(edges: list[Edge], t0: float, t1: float, initial: bool = False) -> float:
    total, gate, since = 0.0, initial, t0
    for t, state in edges:
        if gate:
            total += t - since
        gate, since = state, t
    if gate:
        total += t1 - since
    return total


@pytest.mark.parametrize(
    ('period_s', 'duty', 'phase_s', 'step_s'),
    [
        (0.033, 0.5, 0.0, 0.001),  # LASHIP period, 1 kHz controller
        (0.033, 0.8, 0.0, 5e-5),  # LASHIP integration step
        (0.033, 0.13, 0.004, 0.0007),  # steps incommensurate with the period
        (0.02, 0.999, 0.0, 0.003),
        (0.01, 0.01, 0.0075, 0.001),
    ],
)
def test_timeline_matches_analytic_over_100_periods(
    period_s: float, duty: float, phase_s: float, step_s: float
) -> None:
    pwm = Pwm(period_s, phase_s=phase_s)
    pwm.set_duty_cycle(duty)
    periods = 100
    t_end = phase_s + periods * period_s - 1e-9  # stop before the 101st start
    edges = advance_in_steps(pwm, t_end, step_s)
    expected = analytic_edges(period_s, duty, phase_s, periods)
    assert [state for _, state in edges] == [state for _, state in expected]
    worst = max(abs(t - t_ref) for (t, _), (t_ref, _) in zip(edges, expected, strict=True))
    assert worst < 0.005 * period_s
    assert worst < 1e-12  # computed from the period index: exact to float precision


def test_edges_do_not_depend_on_how_time_is_cut() -> None:
    a, b = Pwm(0.033), Pwm(0.033)
    a.set_duty_cycle(0.37)
    b.set_duty_cycle(0.37)
    assert advance_in_steps(a, 3.3, 0.001) == b.advance(3.3)


def test_edges_are_in_the_advance_interval_and_ordered() -> None:
    pwm = Pwm(0.01, phase_s=0.003)
    t_prev = 0.0
    for k in range(1, 500):
        pwm.set_duty_cycle((k % 7) / 6.0)
        t = k * 0.0013
        gate_before = pwm.gate
        edges = pwm.advance(t)
        times = [e[0] for e in edges]
        assert all(t_prev < x <= t for x in times)
        assert times == sorted(times)
        states = [gate_before] + [e[1] for e in edges]
        assert all(s0 != s1 for s0, s1 in pairwise(states))  # only real changes
        assert pwm.gate == states[-1]
        assert pwm.t_now_s == t
        t_prev = t


def test_duty_latched_at_period_start() -> None:
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(0.5)
    assert pwm.advance(0.002) == [(0.0, True)]
    pwm.set_duty_cycle(0.2)  # mid-period: the 50 % pulse runs on
    assert pwm.latched_duty_cycle == 0.5
    assert pwm.advance(0.01) == [(0.005, False), (0.01, True)]
    assert pwm.latched_duty_cycle == 0.2
    assert pwm.advance(0.02) == [(0.012, False), (0.02, True)]


def test_duty_set_mid_period_waits_for_next_start() -> None:
    pwm = Pwm(0.01)
    assert pwm.advance(0.004) == []
    pwm.set_duty_cycle(1.0)
    assert pwm.advance(0.0099) == []
    assert pwm.gate is False
    assert pwm.advance(0.0101) == [(0.01, True)]


@pytest.mark.parametrize(
    ('duty', 'effective_duty', 'edge_count'),
    [
        (0.05, 0.0, 0),  # on-pulse 0.5 ms < 1 ms: dropped, gate stays off
        (0.1, 0.1, 20),  # on-pulse exactly 1 ms: kept
        (0.5, 0.5, 20),
        (0.9, 0.9, 20),  # off-gap exactly 1 ms: kept
        (0.95, 1.0, 1),  # off-gap 0.5 ms < 1 ms: dropped, gate stays on
    ],
)
def test_min_pulse_width(duty: float, effective_duty: float, edge_count: int) -> None:
    # 1 ms less a hair, so that the exactly-1-ms cases are not at the mercy of rounding
    pwm = Pwm(0.01, min_pulse_width_s=0.001 * (1 - 1e-9))
    pwm.set_duty_cycle(duty)
    t_end = 0.1 - 1e-9  # ten periods
    edges = advance_in_steps(pwm, t_end, 0.0005)
    assert len(edges) == edge_count
    if edge_count:
        assert edges[0] == (0.0, True)
    assert on_time(edges, 0.0, t_end) / t_end == pytest.approx(effective_duty, abs=1e-7)


def test_min_pulse_width_both_dropped_when_period_too_short() -> None:
    # on-pulse 4 ms and off-gap 6 ms both < 7 ms: the on-pulse rule comes first
    pwm = Pwm(0.01, min_pulse_width_s=0.007)
    pwm.set_duty_cycle(0.4)
    assert pwm.advance(1.0) == []


@pytest.mark.parametrize('duty', [0.0, 1.0, -0.5, 2.0])
def test_duty_zero_and_one_produce_no_edges(duty: float) -> None:
    pwm = Pwm(0.033)
    pwm.set_duty_cycle(duty)
    first = pwm.advance(0.0)
    assert first == ([(0.0, True)] if duty >= 1.0 else [])
    assert pwm.advance(3.3) == []
    assert pwm.gate is (duty >= 1.0)
    assert pwm.duty_cycle == min(max(duty, 0.0), 1.0)


def test_switching_between_full_and_zero_gives_single_edges() -> None:
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(1.0)
    assert pwm.advance(0.025) == [(0.0, True)]
    pwm.set_duty_cycle(0.0)
    assert pwm.advance(0.045) == [(0.03, False)]
    pwm.set_duty_cycle(1.0)
    assert pwm.advance(0.05) == [(0.05, True)]


@pytest.mark.parametrize('duty', [0.01, 0.1, 0.25, 1 / 3, 0.5, 0.8, 0.97])
def test_mean_on_fraction_equals_duty(duty: float) -> None:
    period, periods = 0.033, 1000
    pwm = Pwm(period)
    pwm.set_duty_cycle(duty)
    t_end = periods * period
    edges = advance_in_steps(pwm, t_end, 0.001)
    assert on_time(edges, 0.0, t_end) / t_end == pytest.approx(duty, abs=1e-9)


def test_period_change_takes_effect_at_next_start() -> None:
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(0.5)
    assert pwm.advance(0.012) == [(0.0, True), (0.005, False), (0.01, True)]
    pwm.period_s = 0.02
    assert pwm.period_s == 0.02
    # the period in progress keeps 10 ms; the new one starts at 0.02
    assert pwm.advance(0.05) == [
        (0.015, False),
        (0.02, True),
        (0.03, False),
        (0.04, True),
        (0.05, False),
    ]
    edges = pwm.advance(0.04 + 100 * 0.02 - 1e-9)
    expected = analytic_edges(0.02, 0.5, 0.04, 100)[2:]
    assert len(edges) == len(expected)
    assert max(abs(t - t_ref) for (t, _), (t_ref, _) in zip(edges, expected, strict=True)) < 1e-12


def test_reset_arms_the_generator_at_its_time() -> None:
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(0.5)
    pwm.advance(0.123)
    pwm.reset(0.2)  # a period start
    assert (pwm.t_now_s, pwm.gate, pwm.duty_cycle) == (0.2, False, 0.0)
    pwm.set_duty_cycle(0.3)
    assert pwm.advance(0.2) == [(0.2, True)]  # latched at 0.2 itself
    assert pwm.advance(0.21) == [(pytest.approx(0.203), False), (pytest.approx(0.21), True)]


def test_skip_to_keeps_the_duty_for_the_next_period_start() -> None:
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(0.5)
    pwm.advance(0.0021)  # on since 0
    pwm.skip_to(0.1234)  # no edges on the way, the gate off
    assert (pwm.t_now_s, pwm.gate, pwm.duty_cycle) == (0.1234, False, 0.5)
    assert pwm.advance(0.131) == [(pytest.approx(0.13), True)]
    pwm.skip_to(0.05)  # never backwards: at t_now_s
    assert (pwm.t_now_s, pwm.gate, pwm.duty_cycle) == (0.131, False, 0.5)


def test_periods_before_phase_exist() -> None:
    # periods start at phase_s + k * period_s for every integer k, also k < 0
    pwm = Pwm(0.01, phase_s=0.0125)
    pwm.set_duty_cycle(0.5)
    assert pwm.advance(0.0126) == [
        (pytest.approx(0.0025), True),
        (pytest.approx(0.0075), False),
        (0.0125, True),
    ]


def test_reset_mid_period_waits_for_next_start() -> None:
    pwm = Pwm(0.01, phase_s=0.004)
    pwm.reset(0.0)
    pwm.set_duty_cycle(0.5)
    assert pwm.advance(0.0039) == []
    edges = pwm.advance(0.0141)
    assert edges == [(0.004, True), (pytest.approx(0.009), False), (pytest.approx(0.014), True)]


def test_construction_is_reset_at_zero() -> None:
    pwm = Pwm(0.033)
    assert (pwm.t_now_s, pwm.gate, pwm.duty_cycle, pwm.period_s) == (0.0, False, 0.0, 0.033)
    pwm.set_duty_cycle(0.5)
    assert pwm.advance(0.001) == [(0.0, True)]


@pytest.mark.parametrize('duty', [math.nan, math.inf, -math.inf])
def test_non_finite_duty_raises(duty: float) -> None:
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(0.4)
    with pytest.raises(ValueError, match='duty cycle must be finite'):
        pwm.set_duty_cycle(duty)
    assert pwm.duty_cycle == 0.4


@pytest.mark.parametrize('t_end', [0.0049, math.nan, math.inf, 0.02 * 0.25 - 1e-6])
def test_advance_backwards_or_non_finite_raises(t_end: float) -> None:
    pwm = Pwm(0.01)
    pwm.advance(0.005)
    with pytest.raises(ValueError, match=r't_end_s must be finite and >= t_now_s'):
        pwm.advance(t_end)
    assert pwm.t_now_s == 0.005


def test_advance_to_now_is_empty() -> None:
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(0.5)
    pwm.advance(0.003)
    assert pwm.advance(0.003) == []


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'period_s': 0.0}, 'period_s must be finite and > 0'),
        ({'period_s': -0.01}, 'period_s must be finite and > 0'),
        ({'period_s': math.nan}, 'period_s must be finite and > 0'),
        ({'period_s': math.inf}, 'period_s must be finite and > 0'),
        ({'period_s': 0.01, 'min_pulse_width_s': -1e-3}, 'min_pulse_width_s must satisfy'),
        ({'period_s': 0.01, 'min_pulse_width_s': 0.01}, 'min_pulse_width_s must satisfy'),
        ({'period_s': 0.01, 'min_pulse_width_s': math.nan}, 'min_pulse_width_s must satisfy'),
        ({'period_s': 0.01, 'phase_s': math.nan}, 'phase_s must be finite'),
    ],
)
def test_invalid_construction(kwargs: dict[str, float], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        Pwm(**kwargs)


@pytest.mark.parametrize(
    ('value', 'match'),
    [
        (0.0, 'period_s must be finite and > 0'),
        (math.nan, 'period_s must be finite and > 0'),
        (0.0005, r'period_s must be > min_pulse_width_s \(0.001\)'),
    ],
)
def test_invalid_period_refused_and_old_kept(value: float, match: str) -> None:
    pwm = Pwm(0.01, min_pulse_width_s=0.001)
    with pytest.raises(ValueError, match=match):
        pwm.period_s = value
    assert pwm.period_s == 0.01


def test_edge_types() -> None:
    pwm = Pwm(0.01)
    pwm.set_duty_cycle(0.5)
    for t, state in pwm.advance(0.1):
        assert type(t) is float
        assert type(state) is bool


@pytest.mark.parametrize('min_pulse_s', [0.0, 0.002])
def test_next_edge_is_the_first_edge_advance_reports(min_pulse_s: float) -> None:
    """Random duties (0 and 1 included), times and period changes.

    ``next_edge_s`` is the first edge of advancing a copy far enough (or inf if there is none),
    and it leaves the generator unchanged.
    """
    import copy
    import random

    rng = random.Random(7)
    pwm = Pwm(0.02, min_pulse_width_s=min_pulse_s)
    t = 0.0
    checked = {'edge': 0, 'none': 0}
    for _ in range(3000):
        action = rng.random()
        if action < 0.5:
            pwm.set_duty_cycle(rng.choice([0.0, 1.0, rng.random(), 0.05, 0.95]))
        elif action < 0.53:
            pwm.period_s = rng.choice([0.01, 0.02, 0.033])
        elif action < 0.55:
            pwm.reset(t)
        else:
            t += rng.choice([rng.random() * 0.03, 0.0])
            pwm.advance(t)
        probe = copy.copy(pwm)
        edges = probe.advance(pwm.t_now_s + 3.0 * max(0.033, pwm.period_s))
        expected = edges[0][0] if edges else math.inf
        before = (pwm.t_now_s, pwm.gate, pwm.next_period_start_s, pwm.duty_cycle)
        assert pwm.next_edge_s() == expected
        assert (pwm.t_now_s, pwm.gate, pwm.next_period_start_s, pwm.duty_cycle) == before
        checked['edge' if edges else 'none'] += 1
    assert checked['edge'] > 500 and checked['none'] > 100  # both cases exercised
