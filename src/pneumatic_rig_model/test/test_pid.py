"""Tests of pneumatic_rig_model.pid against analytic oracles."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import pytest
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.pid import ANTIWINDUP_STRATEGIES, GainError, Pid, PidGains, SignalBounds

INF = math.inf
NAN = math.nan
WIDE = {'u_min': -1e9, 'u_max': 1e9}


def run_constant(pid: Pid, error: float, dt_s: float, steps: int) -> list[float]:
    """Commands for ``steps`` updates at a constant error (measurement 0)."""
    return [pid.update(error, 0.0, dt_s) for _ in range(steps)]


# -- proportional ---------------------------------------------------------------------


@pytest.mark.parametrize(
    ('p', 'error', 'u_min', 'u_max', 'expected'),
    [
        (2.0, 0.1, -1.0, 1.0, 0.2),
        (2.0, -0.1, -1.0, 1.0, -0.2),
        (1000.0, 0.0005, -1.0, 1.0, 0.5),
        (1000.0, 0.01, -1.0, 1.0, 1.0),  # clamped high
        (1000.0, -0.01, -1.0, 1.0, -1.0),  # clamped low
        (1000.0, -0.01, 0.0, 1.0, 0.0),  # asymmetric clamp
        (3.0, 2.0, -INF, INF, 6.0),  # no clamp
    ],
)
@pytest.mark.parametrize('antiwindup', ANTIWINDUP_STRATEGIES)
def test_p_only_is_p_times_error_clamped(
    p: float, error: float, u_min: float, u_max: float, expected: float, antiwindup: str
) -> None:
    pid = Pid(PidGains(p, 0.0, 0.0, u_min=u_min, u_max=u_max, antiwindup=antiwindup))
    for u in run_constant(pid, error, 0.001, 5):
        assert u == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert pid.last_command == pytest.approx(expected, rel=1e-12, abs=1e-15)
    assert pid.integral == 0.0


# -- integral -------------------------------------------------------------------------


@pytest.mark.parametrize('antiwindup', ANTIWINDUP_STRATEGIES)
@pytest.mark.parametrize(
    ('i', 'error', 'dt_s', 'steps'),
    [
        (70.0, 0.01, 0.001, 1000),
        (70.0, -0.002, 5e-5, 4000),
        (1.0, 3.0, 0.033, 50),
    ],
)
def test_integral_of_constant_error_grows_linearly(
    antiwindup: str, i: float, error: float, dt_s: float, steps: int
) -> None:
    pid = Pid(PidGains(0.0, i, 0.0, antiwindup=antiwindup, **WIDE))
    commands = run_constant(pid, error, dt_s, steps)
    # forward-Euler integral: the command uses the integral up to the previous step
    for n, u in enumerate(commands, start=1):
        assert u == pytest.approx(i * error * (n - 1) * dt_s, rel=1e-9, abs=1e-12)
    assert pid.integral == pytest.approx(i * error * steps * dt_s, rel=1e-9)


def test_pi_command_is_p_error_plus_integral() -> None:
    p, i, e, dt = 1000.0, 70.0, 0.0004, 0.001
    pid = Pid(PidGains(p, i, 0.0))
    commands = run_constant(pid, e, dt, 200)
    assert commands[-1] == pytest.approx(p * e + i * e * 199 * dt, rel=1e-9)


@pytest.mark.parametrize(
    ('i_min', 'i_max', 'error', 'limit'),
    [
        (-0.3, 0.3, 1.0, 0.3),
        (-0.3, 0.3, -1.0, -0.3),
        (0.0, 0.5, -1.0, 0.0),
    ],
)
def test_integral_clamp(i_min: float, i_max: float, error: float, limit: float) -> None:
    pid = Pid(PidGains(0.0, 1.0, 0.0, i_min=i_min, i_max=i_max, **WIDE))
    run_constant(pid, error, 0.01, 500)
    assert pid.integral == limit
    assert pid.last_command == limit


# -- anti-windup ----------------------------------------------------------------------


def wound_up(antiwindup: str, **changes: float) -> Pid:
    """P = 0.5, I = 1: a constant error of +1 saturates the output (|u| <= 1) for 2 s."""
    gains = PidGains(0.5, 1.0, 0.0, antiwindup=antiwindup, **changes)
    pid = Pid(gains)
    run_constant(pid, 1.0, 0.001, 2000)
    return pid


def test_conditional_integration_stops_while_saturated_in_same_direction() -> None:
    pid = wound_up('conditional_integration')
    # integration stops once p*e + I exceeds u_max: I = u_max - p*e within one step
    assert pid.integral == pytest.approx(0.5, abs=1.0 * 0.001 * 1.0001)
    assert pid.last_command == 1.0
    frozen = pid.integral
    run_constant(pid, 1.0, 0.001, 1000)
    assert pid.integral == frozen
    # without anti-windup the integral would be i*e*t
    plain = wound_up('none')
    assert plain.integral == pytest.approx(2.0, rel=1e-9)


@pytest.mark.parametrize(('error', 'integrates'), [(1.0, False), (-1.0, True)])
def test_conditional_integration_integrates_when_error_leads_out(
    error: float, integrates: bool
) -> None:
    gains = PidGains(0.1, 1.0, 0.0, u_min=-10.0, u_max=10.0, antiwindup='conditional_integration')
    pid = Pid(gains)
    run_constant(pid, 1.0, 0.01, 200)  # I = 2, not saturated
    assert pid.integral == pytest.approx(2.0)
    pid.set_gains(dataclasses.replace(gains, u_max=1.0))  # now saturated high, I kept
    before = pid.integral
    u = pid.update(error, 0.0, 0.01)
    assert u == 1.0
    if integrates:
        assert pid.integral == pytest.approx(before + 1.0 * error * 0.01)
    else:
        assert pid.integral == before


@pytest.mark.parametrize(
    ('p', 'i', 'd', 'tt', 'expected_tt'),
    [
        (0.5, 1.0, 0.0, 0.0, 0.5),  # default Ti = p/i
        (1000.0, 70.0, 1.0, 0.0, math.sqrt(1.0 / 70.0)),  # default sqrt(Ti*Td) = sqrt(d/i)
        (0.5, 1.0, 0.0, 0.2, 0.2),  # explicit
    ],
)
def test_back_calculation_fixed_point(
    p: float, i: float, d: float, tt: float, expected_tt: float
) -> None:
    gains = PidGains(p, i, d, antiwindup='back_calculation', tracking_time_constant_s=tt)
    assert gains.effective_tracking_time_constant_s == pytest.approx(expected_tt)
    pid = Pid(gains)
    e, dt = 1.0, 1e-4
    run_constant(pid, e, dt, int(20 * expected_tt / dt))
    # steady saturation: i*e*h + (h/Tt)*(u_max - p*e - I) = 0  =>  I = u_max - p*e + i*e*Tt
    assert pid.integral == pytest.approx(1.0 - p * e + i * e * expected_tt, rel=1e-6)
    assert pid.last_command == 1.0


def time_to_leave_saturation(pid: Pid, error: float, dt_s: float, limit_s: float) -> float:
    t = 0.0
    while t < limit_s:
        t += dt_s
        if pid.update(error, 0.0, dt_s) < 1.0:
            return t
    return math.inf


def test_back_calculation_unwinds_faster_than_none() -> None:
    dt = 0.001
    t_none = time_to_leave_saturation(wound_up('none'), -0.1, dt, 20.0)
    t_back = time_to_leave_saturation(wound_up('back_calculation'), -0.1, dt, 20.0)
    t_cond = time_to_leave_saturation(wound_up('conditional_integration'), -0.1, dt, 20.0)
    # none: I = 2 - 0.1*t must fall below u_max - p*e = 1.05  =>  t = 9.5 s
    assert t_none == pytest.approx(9.5, abs=2 * dt)
    # back-calculation: I* = 1 - 0.5 + 1*0.5 = 1.0 < 1.05 -> leaves at once
    assert t_back <= 2 * dt
    assert t_cond <= 2 * dt


def test_back_calculation_with_tt_below_dt_is_dead_beat() -> None:
    pid = Pid(
        PidGains(0.5, 1.0, 0.0, antiwindup='back_calculation', tracking_time_constant_s=1e-6)
    )
    run_constant(pid, 1.0, 0.01, 100)
    # gain min(h/Tt, 1) = 1: I = u_max - p*e + i*e*h each step, no oscillation
    assert pid.integral == pytest.approx(1.0 - 0.5 + 0.01)


def test_back_calculation_without_integral_does_nothing() -> None:
    pid = Pid(PidGains(5.0, 0.0, 0.0, antiwindup='back_calculation'))
    run_constant(pid, 1.0, 0.01, 100)
    assert pid.integral == 0.0
    assert pid.gains.effective_tracking_time_constant_s == INF


# -- derivative -----------------------------------------------------------------------


def test_derivative_on_measurement_gives_no_kick_on_setpoint_step() -> None:
    p, d, dt = 2.0, 0.5, 0.001
    pid = Pid(PidGains(p, 0.0, d, **WIDE))
    pid_err = Pid(PidGains(p, 0.0, d, derivative_on='error', **WIDE))
    for controller in (pid, pid_err):
        run_constant(controller, 0.0, dt, 10)
    u = pid.update(1.0, 0.0, dt)
    u_err = pid_err.update(1.0, 0.0, dt)
    assert u == pytest.approx(p * 1.0)
    assert u_err == pytest.approx(p * 1.0 + d * 1.0 / dt)


@pytest.mark.parametrize('derivative_on', ['measurement', 'error'])
def test_no_derivative_kick_on_first_update(derivative_on: str) -> None:
    pid = Pid(PidGains(0.0, 0.0, 1.0, derivative_on=derivative_on, **WIDE))
    assert pid.update(0.0, 5.0, 0.001) == 0.0


@pytest.mark.parametrize(('derivative_on', 'sign'), [('measurement', -1.0), ('error', -1.0)])
def test_derivative_of_measurement_ramp(derivative_on: str, sign: float) -> None:
    # y = 0.2 t, r = 0: de/dt = -dy/dt = -0.2 either way
    d, dt = 3.0, 0.001
    pid = Pid(PidGains(0.0, 0.0, d, derivative_on=derivative_on, **WIDE))
    commands = [pid.update(0.0, 0.2 * k * dt, dt) for k in range(20)]
    assert commands[0] == 0.0
    for u in commands[1:]:
        assert u == pytest.approx(sign * d * 0.2, rel=1e-9)


@pytest.mark.parametrize('tf', [0.002, 0.01, 0.1])
@pytest.mark.parametrize(
    'dts',
    [
        [0.001] * 300,
        [5e-5] * 4000,
        [0.0007, 0.0013, 0.0004, 0.002] * 80,  # irregular sampling
    ],
)
@pytest.mark.parametrize('derivative_on', ['measurement', 'error'])
def test_derivative_filter_step_response_is_first_order(
    tf: float, dts: list[float], derivative_on: str
) -> None:
    # a ramp in the measurement is a step in its derivative; the filtered derivative
    # follows rate * (1 - exp(-(t - t0) / Tf)) from the first sample t0 on
    rate, d = 0.05, 2.0
    pid = Pid(
        PidGains(
            0.0, 0.0, d, derivative_on=derivative_on, derivative_filter_time_constant_s=tf, **WIDE
        )
    )
    t = 0.0
    assert pid.update(0.0, 0.0, 0.001) == 0.0
    for dt in dts:
        t += dt
        u = pid.update(0.0, rate * t, dt)
        assert u == pytest.approx(-d * rate * (1.0 - math.exp(-t / tf)), rel=1e-9, abs=1e-15)


# -- time step, non-finite inputs, gains changes, reset -------------------------------


def test_dt_zero_returns_last_command_and_changes_nothing() -> None:
    pid = Pid(PidGains(1.0, 1.0, 1.0, **WIDE))
    run_constant(pid, 0.5, 0.01, 10)
    state = (pid.last_command, pid.integral)
    assert pid.update(100.0, -3.0, 0.0) == state[0]
    assert (pid.last_command, pid.integral) == state


@pytest.mark.parametrize('dt_s', [-1e-9, -0.001, NAN, INF, -INF])
def test_invalid_dt_raises(dt_s: float) -> None:
    pid = Pid(PidGains(1.0, 1.0, 0.0))
    with pytest.raises(ValueError, match='dt_s must be >= 0 and finite'):
        pid.update(1.0, 0.0, dt_s)


@pytest.mark.parametrize(
    ('setpoint', 'measurement'),
    [
        (NAN, 0.0),
        (0.0, NAN),
        (INF, 0.0),
        (0.0, -INF),
        (INF, INF),
    ],
)
def test_non_finite_input_returns_last_command_and_keeps_state(
    setpoint: float, measurement: float
) -> None:
    gains = PidGains(10.0, 5.0, 0.1, derivative_filter_time_constant_s=0.01)
    pid, twin = Pid(gains), Pid(gains)
    inputs = [(0.01 * k, 0.004 * k) for k in range(1, 30)]
    for r, y in inputs[:15]:
        pid.update(r, y, 0.001)
        twin.update(r, y, 0.001)
    last = pid.last_command
    assert pid.update(setpoint, measurement, 0.001) == last
    assert math.isfinite(pid.integral)
    for r, y in inputs[15:]:
        assert pid.update(r, y, 0.001) == twin.update(r, y, 0.001)


INVALID_GAINS = [
    ({'p': -1.0}, 'p'),
    ({'i': -0.1}, 'i'),
    ({'d': -0.1}, 'd'),
    ({'p': NAN}, 'p'),
    ({'i': INF}, 'i'),
    ({'u_min': 1.0}, 'u_min'),
    ({'u_min': 2.0}, 'u_min'),
    ({'u_max': NAN}, 'u_max'),
    ({'i_min': 0.1}, 'i_min'),
    ({'i_max': -0.1}, 'i_max'),
    ({'i_min': NAN}, 'i_min'),
    ({'antiwindup': 'clamp'}, 'antiwindup'),
    ({'derivative_on': 'setpoint'}, 'derivative_on'),
    ({'tracking_time_constant_s': -1.0}, 'tracking_time_constant_s'),
    ({'derivative_filter_time_constant_s': NAN}, 'derivative_filter_time_constant_s'),
    ({'p': '1.0'}, 'p'),
    ({'d': True}, 'd'),
]


@pytest.mark.parametrize(('changes', 'field'), INVALID_GAINS)
def test_validate_names_the_field(changes: dict[str, object], field: str) -> None:
    gains = dataclasses.replace(PidGains(1.0, 1.0, 0.0), **changes)
    with pytest.raises(ValueError, match=f'^{field}: '):
        gains.validate()
    with pytest.raises(ValueError, match=f'^{field}: '):
        Pid(gains)


@pytest.mark.parametrize(('changes', 'field'), INVALID_GAINS)
def test_invalid_new_gains_refused_and_old_kept(changes: dict[str, object], field: str) -> None:
    old = PidGains(2.0, 1.0, 0.0)
    pid, twin = Pid(old), Pid(old)
    run_constant(pid, 0.1, 0.01, 5)
    run_constant(twin, 0.1, 0.01, 5)
    with pytest.raises(ValueError, match=f'^{field}: '):
        pid.set_gains(dataclasses.replace(old, **changes))
    assert pid.gains is old
    assert run_constant(pid, 0.1, 0.01, 5) == run_constant(twin, 0.1, 0.01, 5)


def test_set_gains_takes_effect_and_keeps_integral() -> None:
    pid = Pid(PidGains(0.0, 1.0, 0.0, **WIDE))
    run_constant(pid, 1.0, 0.1, 10)
    assert pid.integral == pytest.approx(1.0)
    pid.set_gains(PidGains(2.0, 1.0, 0.0, **WIDE))
    assert pid.integral == pytest.approx(1.0)
    assert pid.update(1.0, 0.0, 0.1) == pytest.approx(2.0 + 1.0)
    pid.set_gains(PidGains(2.0, 1.0, 0.0, i_max=0.5, **WIDE))
    assert pid.integral == 0.5


def test_reset_clears_state() -> None:
    gains = PidGains(1.0, 1.0, 1.0, **WIDE)
    pid = Pid(gains)
    run_constant(pid, 1.0, 0.01, 10)
    pid.update(1.0, 0.3, 0.01)
    pid.reset()
    assert (pid.last_command, pid.integral) == (0.0, 0.0)
    fresh = Pid(gains)
    assert [pid.update(0.5, 0.1 * k, 0.01) for k in range(5)] == [
        fresh.update(0.5, 0.1 * k, 0.01) for k in range(5)
    ]


def test_update_returns_python_float() -> None:
    pid = Pid(PidGains(1000.0, 70.0, 1.0))
    assert type(pid.update(0.01, 0.0, 0.001)) is float


# -- extreme gains: the state stays finite, the loop recovers ------------------------

#: config/laship.yaml's gains, without its integral clamp (the integral unbounded by it)
LASHIP = PidGains(
    1000.0,
    70.0,
    1.0,
    antiwindup='conditional_integration',
    derivative_filter_time_constant_s=0.01,
)


def piston_loop(
    pid: Pid, y: float, steps: int, setpoint: float = 0.0705, dt_s: float = 0.001
) -> tuple[float, list[float]]:
    """A piston moving at 0.05 m/s per unit of u, on end stops at 0 and 0.16 m (LASHIP's stroke).

    Returns the final position and the commands.
    """
    commands = []
    for _ in range(steps):
        u = pid.update(setpoint, y, dt_s)
        commands.append(u)
        y = min(max(y + 0.05 * u * dt_s, 0.0), 0.16)
    return y, commands


def all_finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


@pytest.mark.parametrize('i_clamp', [INF, 1.0])
@pytest.mark.parametrize('antiwindup', ANTIWINDUP_STRATEGIES)
def test_integral_gain_1e308_then_70_leaves_a_working_loop(
    antiwindup: str, i_clamp: float
) -> None:
    """Issue 13: i = 1e308 for a few samples, then back to 70: the loop is not pinned."""
    gains = dataclasses.replace(LASHIP, antiwindup=antiwindup, i_min=-i_clamp, i_max=i_clamp)
    pid = Pid(gains)
    y, _ = piston_loop(pid, 0.070, 1)  # 0.5 mm below the setpoint: u = 0.5, not saturated
    pid.set_gains(dataclasses.replace(gains, i=1e308))  # accepted: finite for this state
    y, commands = piston_loop(pid, y, 5)
    assert all_finite(pid.integral, pid.last_command, *commands)
    if i_clamp == INF:
        assert abs(pid.integral) > 1e300  # wound up (finite): this pinned the loop for good
    else:
        assert abs(pid.integral) <= i_clamp
    pid.set_gains(gains)
    # the windup beyond the output range goes with the old integral gain: |I| <= max |u|
    assert abs(pid.integral) <= 1.0
    y, _ = piston_loop(pid, y, 1000)  # 1 s to settle, then 2 s looked at
    y, commands = piston_loop(pid, y, 2000)
    assert all_finite(y, pid.integral, *commands)
    # not pinned: the piston is near the setpoint, not on a stop, and u is inside its range
    assert abs(0.0705 - y) < 1.5e-3
    assert max(abs(u) for u in commands) < 0.01
    # the integral unwinds at the restored rate (PI: integral time P / I = 14 s)
    before = pid.integral
    y, _ = piston_loop(pid, y, 1000)
    assert abs(pid.integral) < abs(before)


def test_a_changed_integral_gain_drops_only_the_windup_beyond_the_output_range() -> None:
    pid = wound_up('none')  # I = 2 (the output clamp is [-1, 1])
    gains = pid.gains
    pid.set_gains(dataclasses.replace(gains, p=0.6))  # not i: the windup is kept
    assert pid.integral == pytest.approx(2.0)
    pid.set_gains(dataclasses.replace(gains, i=2.0))
    assert pid.integral == 1.0
    inside = Pid(gains)
    run_constant(inside, 0.3, 1.0, 1)  # I = 0.3: inside the output range, kept (bumpless)
    inside.set_gains(dataclasses.replace(gains, i=70.0))
    assert inside.integral == pytest.approx(0.3)


@pytest.mark.parametrize(
    ('changes', 'field', 'match'),
    [
        ({'p': 1e308}, 'p', r'proportional term p \* e non-finite for the current error 10$'),
        ({'i': 1e308}, 'i', r'integral step i \* e \* dt non-finite .* over dt = 0.5 s$'),
        ({'d': 1e307}, 'd', r'derivative term d \* D non-finite .*\(derivative D 20\)$'),
        # finite terms whose sum is not: the larger term's gain is named
        ({'p': 1.5e307, 'd': 5e306}, 'p', r'command p \* e \+ I \+ d \* D non-finite'),
    ],
)
def test_gains_making_the_output_non_finite_for_the_current_state_are_refused(
    changes: dict[str, float], field: str, match: str
) -> None:
    old = PidGains(0.01, 0.001, 0.001)
    pid, twin = Pid(old), Pid(old)
    for controller in (pid, twin):
        controller.update(10.0, 0.0, 0.5)
        controller.update(0.0, -10.0, 0.5)  # e = 10, dy/dt = -20: D = 20, h = 0.5 s
    with pytest.raises(GainError, match=f'^{field}: .*{match}') as info:
        pid.set_gains(dataclasses.replace(old, **changes))
    assert isinstance(info.value, ValueError)
    assert (info.value.field, f'{field}: {info.value.reason}') == (field, str(info.value))
    assert pid.gains is old
    assert run_constant(pid, 5.0, 0.1, 5) == run_constant(twin, 5.0, 0.1, 5)


FORCE_LOOP = SignalBounds(error=2800.0, dt_min_s=0.001, dt_max_s=0.6)  # N, IPA-like
POSITION_LOOP = SignalBounds(error=0.32, dt_min_s=0.001, dt_max_s=0.6)  # m, LASHIP-like


@pytest.mark.parametrize(
    ('bounds', 'changes', 'field'),
    [
        (FORCE_LOOP, {'p': 1e306}, 'p'),
        (FORCE_LOOP, {'i': 1e306}, 'i'),
        (FORCE_LOOP, {'d': 1e303}, 'd'),
        (POSITION_LOOP, {'d': 1e306}, 'd'),
    ],
)
def test_gains_non_finite_for_an_error_the_loop_can_produce_are_refused(
    bounds: SignalBounds, changes: dict[str, float], field: str
) -> None:
    old = PidGains(0.002, 0.05, 0.0)
    pid = Pid(old)
    run_constant(pid, 1.0, 0.001, 10)
    new = dataclasses.replace(old, **changes)
    with pytest.raises(
        GainError, match=f'^{field}: .*non-finite for an error of {bounds.error:g}'
    ):
        pid.set_gains(new, bounds=bounds)
    assert pid.gains is old
    pid.set_gains(new)  # for the current state alone these gains are fine


def test_an_extreme_but_finite_integral_gain_is_accepted_for_a_position_loop() -> None:
    pid = Pid(LASHIP)
    piston_loop(pid, 0.070, 10)
    pid.set_gains(dataclasses.replace(LASHIP, i=1e308), bounds=POSITION_LOOP)  # 2e307 per step
    assert pid.gains.i == 1e308


@pytest.mark.parametrize(
    'bad', [{'error': INF}, {'error': 0.0}, {'dt_min_s': 0.0}, {'dt_max_s': 1e-4}]
)
def test_signal_bounds_are_checked(bad: dict[str, float]) -> None:
    with pytest.raises(ValueError, match='expected'):
        SignalBounds(**{'error': 1.0, 'dt_min_s': 0.001, 'dt_max_s': 0.5, **bad})


def test_an_integral_that_overflows_step_by_step_is_reset() -> None:
    pid = Pid(PidGains(0.0, 1e308, 0.0, **WIDE))
    values = []
    for _ in range(20):  # + 1e307 per step: past the float range (1.8e308) at step 18
        pid.update(1.0, 0.0, 0.1)
        values.append(pid.integral)
    assert all_finite(*values)
    assert values[16] == pytest.approx(1.7e308)
    assert values[17] == 0.0  # reset (no finite clamp): it then integrates again
    assert values[18] == pytest.approx(1e307)


@pytest.mark.parametrize(
    ('error', 'i_min', 'i_max', 'held'),
    [
        (1e3, -INF, INF, 0.0),
        (-1e3, -INF, INF, 0.0),
        (1e3, -5.0, 5.0, 5.0),
        (-1e3, -5.0, 5.0, -5.0),
    ],
)
@pytest.mark.parametrize('antiwindup', ANTIWINDUP_STRATEGIES)
def test_an_integral_step_that_overflows_holds_it_at_the_clamp_or_resets_it(
    error: float, i_min: float, i_max: float, held: float, antiwindup: str
) -> None:
    pid = Pid(PidGains(0.0, 1e308, 0.0, i_min=i_min, i_max=i_max, antiwindup=antiwindup))
    assert pid.update(error, 0.0, 0.01) == 0.0  # u = I = 0: integrates, 1e308 * 1e3 * 0.01 = inf
    assert pid.integral == held


@pytest.mark.parametrize(
    ('gains', 'setpoint', 'measurement'),
    [
        (PidGains(1e308, 0.0, 0.0, **WIDE), 10.0, 0.0),  # p * e = inf
        (PidGains(0.0, 0.0, 1.0, **WIDE), 0.0, 1e308),  # dy/dt = 1e308 / 1e-3 = inf
        (PidGains(1e308, 0.0, 1e308, **WIDE), 11.0, 1.0),  # p * e = inf, d * D = -inf: NaN
    ],
)
def test_a_step_whose_command_is_not_finite_is_skipped_and_the_state_kept(
    gains: PidGains, setpoint: float, measurement: float
) -> None:
    pid, twin = Pid(gains), Pid(gains)
    run_constant(pid, 1e-300, 0.001, 3)
    run_constant(twin, 1e-300, 0.001, 3)
    last = pid.last_command  # 1e8 with p = 1e308: inside the output clamp
    assert pid.update(setpoint, measurement, 0.001) == last
    assert all_finite(pid.integral, pid.last_command)
    assert run_constant(pid, 1e-300, 0.001, 3) == run_constant(twin, 1e-300, 0.001, 3)


# -- parameters -----------------------------------------------------------------------

FULL_PARAMETERS = {
    'pid.p': 1000.0,
    'pid.i': 70.0,
    'pid.d': 1.0,
    'pid.u_min': -1.0,
    'pid.u_max': 1.0,
    'pid.i_min': -0.5,
    'pid.i_max': 0.5,
    'pid.antiwindup': 'back_calculation',
    'pid.tracking_time_constant_s': 0.1,
    'pid.derivative_filter_time_constant_s': 0.002,
    'pid.derivative_on': 'error',
    'other.key': 3,
    'pidx': 'ignored',
}


def test_from_parameters_reads_every_field() -> None:
    gains = PidGains.from_parameters(FULL_PARAMETERS, source='laship.yaml')
    assert gains == PidGains(
        1000.0,
        70.0,
        1.0,
        u_min=-1.0,
        u_max=1.0,
        i_min=-0.5,
        i_max=0.5,
        antiwindup='back_calculation',
        tracking_time_constant_s=0.1,
        derivative_filter_time_constant_s=0.002,
        derivative_on='error',
    )


def test_from_parameters_defaults_and_prefix() -> None:
    gains = PidGains.from_parameters(
        {'position_pid.p': 1.0, 'position_pid.i': 0.0, 'position_pid.d': 0.0, 'pid.p': -1},
        source='x',
        prefix='position_pid.',
    )
    assert gains == PidGains(1.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ('changes', 'key', 'match'),
    [
        ({'pid.p': None}, 'pid.p', 'missing; expected a float'),
        ({'pid.d': None}, 'pid.d', 'missing'),
        ({'pid.p': 1000}, 'pid.p', r'expected a float \(write 1000.0, not 1000\), got int'),
        ({'pid.i': True}, 'pid.i', 'expected a float, got bool'),
        ({'pid.i': '70.0'}, 'pid.i', 'expected a float, got str'),
        ({'pid.p': NAN}, 'pid.p', 'NaN'),
        ({'pid.p': -1.0}, 'pid.p', 'expected a finite value >= 0'),
        ({'pid.u_min': 1.0}, 'pid.u_min', 'expected u_min < u_max'),
        (
            {'pid.antiwindup': 'clamping'},
            'pid.antiwindup',
            "expected one of 'none', 'conditional_integration', 'back_calculation'",
        ),
        ({'pid.antiwindup': 1.0}, 'pid.antiwindup', 'expected a string'),
        ({'pid.kp': 1.0}, 'pid.kp', 'unknown key; expected one of pid.p, pid.i, pid.d'),
        ({'pid.u_clamp_max': 1.0}, 'pid.u_clamp_max', 'unknown key'),
    ],
)
def test_from_parameters_errors_name_the_key(
    changes: dict[str, object], key: str, match: str
) -> None:
    params = {k: v for k, v in FULL_PARAMETERS.items() if k not in changes}
    params.update({k: v for k, v in changes.items() if v is not None})
    with pytest.raises(ConfigError, match=match) as info:
        PidGains.from_parameters(params, source='laship.yaml')
    assert info.value.source == 'laship.yaml'
    assert info.value.key == key
    assert str(info.value).startswith(f'laship.yaml: {key}: ')


# -- the core stays ROS-free ------------------------------------------------------------


@pytest.mark.parametrize('module', ['pid', 'duty_cycle', 'pwm', 'reference'])
def test_module_imports_without_rclpy(module: str) -> None:
    code = f"import sys\nsys.modules['rclpy'] = None\nimport pneumatic_rig_model.{module}\n"
    subprocess.run([sys.executable, '-c', code], check=True)


def test_switching_derivative_source_restarts_derivative_without_kick() -> None:
    gains = PidGains(0.0, 0.0, 1.0, **WIDE)
    pid = Pid(gains)
    for k in range(5):
        pid.update(1.0, 0.01 * k, 0.01)
    pid.set_gains(dataclasses.replace(gains, derivative_on='error'))
    assert pid.update(1.0, 0.05, 0.01) == 0.0
    assert pid.update(1.0, 0.06, 0.01) == pytest.approx(-1.0)


def test_initial_integral_holds_the_command_at_zero_error_from_the_first_update() -> None:
    """A start at rest: with ``initial_integral = I0`` the first command at zero error is I0
    (not 0), and a reset returns to it after the integral moved."""
    pid = Pid(PidGains(p=1000.0, i=70.0, d=0.0, initial_integral=-0.4))
    assert pid.integral == -0.4
    assert pid.update(0.01, 0.01, 1e-3) == -0.4
    pid.update(0.02, 0.01, 1e-3)  # the integral moves on
    assert pid.integral != -0.4
    pid.reset()
    assert pid.update(0.0, 0.0, 1e-3) == -0.4


@pytest.mark.parametrize('value', [math.inf, math.nan, 0.6])
def test_initial_integral_outside_the_integral_clamp_is_refused(value: float) -> None:
    with pytest.raises(GainError, match='initial_integral'):
        PidGains(p=1.0, i=1.0, d=0.0, i_max=0.5, initial_integral=value).validate()
