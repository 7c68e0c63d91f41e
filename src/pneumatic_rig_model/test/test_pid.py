"""Tests of pneumatic_rig_model.pid against analytic oracles."""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import pytest
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.pid import ANTIWINDUP_STRATEGIES, Pid, PidGains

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
