"""Tests of pneumatic_rig_model.reference."""

from __future__ import annotations

import array
import math
from typing import Any

import numpy as np
import pytest
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.reference import (
    PROFILE_KINDS,
    MultiSine,
    MultiStep,
    Profile,
    Ramp,
    Sine,
    Step,
    reference_from_parameters,
)

PROFILES = [
    Step(0.07, 0.08, 2.0),  # LASHIP Fig. 6: 10 mm step
    MultiStep(0.07, [2.0, 8.0, 12.0], [0.08, 0.078, 0.07]),
    Sine(0.096, 0.008, 0.05),  # LASHIP Fig. 11
    Sine(0.1, 0.01, 1.0, phase_rad=0.3, start_time_s=1.5),
    MultiSine(0.1, [0.01, 0.002], [0.05, 1.3], [0.0, 1.0], start_time_s=0.5),
    Ramp(0.0, 0.1, 1.0, 3.0),
]
TIMES = [-1.0, 0.0, 0.5, 1.0, 1.5, 1.999, 2.0, 2.5, 3.0, 7.9, 8.0, 11.0, 12.0, 30.0]


@pytest.mark.parametrize(
    ('profile', 't_s', 'expected'),
    [
        (Step(0.07, 0.08, 2.0), 1.999, 0.07),
        (Step(0.07, 0.08, 2.0), 2.0, 0.08),
        (Step(0.07, 0.08, 2.0), 100.0, 0.08),
        (MultiStep(0.0, [1.0, 2.0], [5.0, -5.0]), 0.999, 0.0),
        (MultiStep(0.0, [1.0, 2.0], [5.0, -5.0]), 1.0, 5.0),
        (MultiStep(0.0, [1.0, 2.0], [5.0, -5.0]), 1.5, 5.0),
        (MultiStep(0.0, [1.0, 2.0], [5.0, -5.0]), 2.0, -5.0),
        (MultiStep(0.0, [1.0, 2.0], [5.0, -5.0]), 99.0, -5.0),
        (Sine(0.1, 0.01, 0.05), 0.0, 0.1),
        (Sine(0.1, 0.01, 0.05), 5.0, 0.11),  # quarter period of 20 s
        (Sine(0.1, 0.01, 0.05), 15.0, 0.09),
        (Sine(0.1, 0.01, 0.05, start_time_s=2.0), 1.0, 0.1),
        (Sine(0.1, 0.01, 0.05, start_time_s=2.0), 7.0, 0.11),
        (Sine(0.0, 2.0, 1.0, phase_rad=math.pi / 2), 0.0, 2.0),
        (Sine(0.0, 2.0, 1.0, phase_rad=math.pi / 2, start_time_s=1.0), 0.999, 0.0),
        (MultiSine(1.0, [1.0, 0.5], [1.0, 2.0]), 0.125, 1.0 + math.sqrt(0.5) + 0.5),
        (MultiSine(1.0, [1.0], [1.0], start_time_s=3.0), 2.0, 1.0),
        (Ramp(0.0, 0.1, 1.0, 3.0), 0.5, 0.0),
        (Ramp(0.0, 0.1, 1.0, 3.0), 1.0, 0.0),
        (Ramp(0.0, 0.1, 1.0, 3.0), 2.0, 0.05),
        (Ramp(0.0, 0.1, 1.0, 3.0), 3.0, 0.1),
        (Ramp(0.2, -0.2, 0.0, 4.0), 1.0, 0.1),
        (Ramp(0.0, 0.1, 1.0, 3.0), 9.0, 0.1),
    ],
)
def test_value_at_known_times(profile: Profile, t_s: float, expected: float) -> None:
    value = profile.value(t_s)
    assert type(value) is float
    assert value == pytest.approx(expected, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize('profile', PROFILES, ids=lambda p: type(p).__name__)
def test_values_matches_value(profile: Profile) -> None:
    t = np.array(TIMES + list(np.linspace(-2.0, 40.0, 997)))
    vector = profile.values(t)
    assert vector.dtype == np.float64
    assert vector.shape == t.shape
    np.testing.assert_allclose(
        vector, [profile.value(float(x)) for x in t], rtol=1e-12, atol=1e-15
    )
    grid = t[:996].reshape(83, 12)
    assert profile.values(grid).shape == (83, 12)
    assert profile.values(list(TIMES)).shape == (len(TIMES),)


def test_multi_sine_is_the_sum_of_sines() -> None:
    amplitudes, frequencies, phases = [0.01, 0.003, 0.001], [0.05, 0.7, 3.1], [0.0, 0.4, -2.0]
    multi = MultiSine(0.1, amplitudes, frequencies, phases, start_time_s=0.25)
    sines = [
        Sine(0.0, a, f, p, 0.25) for a, f, p in zip(amplitudes, frequencies, phases, strict=True)
    ]
    for t in np.linspace(-1.0, 30.0, 311):
        expected = 0.1 + sum(s.value(float(t)) for s in sines)
        assert multi.value(float(t)) == pytest.approx(expected, rel=1e-12)


def test_single_step_multi_step_equals_step() -> None:
    step, multi = Step(1.0, 2.0, 3.0), MultiStep(1.0, [3.0], [2.0])
    t = np.linspace(0.0, 6.0, 601)
    np.testing.assert_array_equal(step.values(t), multi.values(t))


def test_multi_sine_default_phases_are_zero() -> None:
    assert MultiSine(0.0, [1.0, 2.0], [1.0, 2.0]).phases_rad == (0.0, 0.0)


def test_sine_is_continuous_at_start_with_zero_phase() -> None:
    sine = Sine(0.1, 0.01, 0.05, start_time_s=2.0)
    assert sine.value(2.0 - 1e-9) == pytest.approx(sine.value(2.0), abs=1e-10)


def test_profiles_are_frozen_and_comparable() -> None:
    a = MultiStep(0.0, [1.0, 2.0], [1.0, 2.0])
    b = MultiStep(0, (1, 2), np.array([1.0, 2.0]))
    assert a == b and hash(a) == hash(b)
    assert a.levels == (1.0, 2.0)
    with pytest.raises(AttributeError):
        a.initial_value = 3.0  # type: ignore[misc]


@pytest.mark.parametrize('profile', PROFILES, ids=lambda p: type(p).__name__)
@pytest.mark.parametrize('t', [math.nan, math.inf, -math.inf])
def test_non_finite_time_raises(profile: Profile, t: float) -> None:
    with pytest.raises(ValueError, match='finite'):
        profile.value(t)
    with pytest.raises(ValueError, match='finite'):
        profile.values(np.array([0.0, t]))


@pytest.mark.parametrize(
    ('build', 'match'),
    [
        (
            lambda: MultiStep(0.0, [1.0, 2.0], [1.0]),
            r'^values: expected 2 elements \(as many as times_s\), got 1',
        ),
        (lambda: MultiStep(0.0, [1.0], [1.0, 2.0]), '^values: expected 1 elements'),
        (lambda: MultiStep(0.0, [2.0, 1.0], [1.0, 2.0]), '^times_s: expected strictly increasing'),
        (lambda: MultiStep(0.0, [1.0, 1.0], [1.0, 2.0]), '^times_s: expected strictly increasing'),
        (lambda: MultiStep(0.0, [], []), '^times_s: expected a non-empty list'),
        (lambda: MultiStep(0.0, 1.0, [1.0]), '^times_s: expected a list of numbers'),
        (
            lambda: MultiStep(0.0, [1.0, math.nan], [1.0, 2.0]),
            '^times_s: element 1: expected a finite',
        ),
        (lambda: MultiStep(math.nan, [1.0], [1.0]), '^initial_value: expected a finite'),
        (lambda: Step(0.0, 1.0, math.inf), '^step_time_s: expected a finite'),
        (lambda: Step(0.0, True, 1.0), '^final_value: expected a number, got bool'),
        (lambda: Step('0', 1.0, 1.0), '^initial_value: expected a number, got str'),
        (lambda: Sine(0.0, 1.0, 0.0), '^frequency_hz: expected a value > 0'),
        (lambda: Sine(0.0, 1.0, -1.0), '^frequency_hz: expected a value > 0'),
        (lambda: Sine(0.0, math.nan, 1.0), '^amplitude: expected a finite'),
        (lambda: MultiSine(0.0, [1.0, 1.0], [1.0]), '^frequencies_hz: expected 2 elements'),
        (lambda: MultiSine(0.0, [1.0], [1.0], [0.0, 0.0]), '^phases_rad: expected 1 elements'),
        (
            lambda: MultiSine(0.0, [1.0, 1.0], [1.0, 0.0]),
            '^frequencies_hz: element 1: expected a value > 0',
        ),
        (lambda: MultiSine(0.0, 'ab', [1.0]), '^amplitudes: expected a list of numbers'),
        (lambda: Ramp(0.0, 1.0, 2.0, 2.0), '^end_time_s: expected end_time_s > start_time_s'),
        (lambda: Ramp(0.0, 1.0, 2.0, 1.0), '^end_time_s: expected end_time_s > start_time_s'),
    ],
)
def test_invalid_arguments_raise(build: Any, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        build()


# -- parameters -----------------------------------------------------------------------

VALID_PARAMETERS = [
    (
        {'kind': 'step', 'initial_value': 0.07, 'final_value': 0.08, 'step_time_s': 2.0},
        Step(0.07, 0.08, 2.0),
    ),
    (
        {'kind': 'multi_step', 'initial_value': 0.0, 'times_s': [1.0, 2.0], 'values': [1.0, 0.5]},
        MultiStep(0.0, [1.0, 2.0], [1.0, 0.5]),
    ),
    (
        {'kind': 'sine', 'offset': 0.096, 'amplitude': 0.008, 'frequency_hz': 0.05},
        Sine(0.096, 0.008, 0.05),
    ),
    (
        {
            'kind': 'sine',
            'offset': 0.0,
            'amplitude': 1.0,
            'frequency_hz': 2.0,
            'phase_rad': 0.5,
            'start_time_s': 1.0,
        },
        Sine(0.0, 1.0, 2.0, 0.5, 1.0),
    ),
    (
        {
            'kind': 'multi_sine',
            'offset': 0.1,
            'amplitudes': [0.01, 0.002],
            'frequencies_hz': [0.05, 1.0],
        },
        MultiSine(0.1, [0.01, 0.002], [0.05, 1.0]),
    ),
    (
        {
            'kind': 'multi_sine',
            'offset': 0.1,
            'amplitudes': [0.01],
            'frequencies_hz': [0.05],
            'phases_rad': [1.0],
            'start_time_s': 2.0,
        },
        MultiSine(0.1, [0.01], [0.05], [1.0], 2.0),
    ),
    (
        {
            'kind': 'ramp',
            'initial_value': 0.0,
            'final_value': 0.1,
            'start_time_s': 1.0,
            'end_time_s': 3.0,
        },
        Ramp(0.0, 0.1, 1.0, 3.0),
    ),
]


def with_prefix(fields: dict[str, Any], prefix: str = 'reference.') -> dict[str, Any]:
    return {prefix + key: value for key, value in fields.items()}


@pytest.mark.parametrize(
    ('fields', 'expected'), VALID_PARAMETERS, ids=[f['kind'] for f, _ in VALID_PARAMETERS]
)
def test_from_parameters_builds_each_kind(fields: dict[str, Any], expected: Profile) -> None:
    params = with_prefix(fields) | {'controller.mode': 'position', 'referencex': 1}
    profile = reference_from_parameters(params, source='scenario.yaml')
    assert profile == expected
    assert type(profile).kind == fields['kind']


def test_every_kind_is_covered() -> None:
    assert {f['kind'] for f, _ in VALID_PARAMETERS} == set(PROFILE_KINDS)


def test_from_parameters_custom_prefix_and_ros_arrays() -> None:
    params = {
        'ref.kind': 'multi_step',
        'ref.initial_value': 0.0,
        'ref.times_s': array.array('d', [1.0, 2.0]),
        'ref.values': np.array([3.0, 4.0]),
    }
    profile = reference_from_parameters(params, source='x', prefix='ref.')
    assert profile == MultiStep(0.0, [1.0, 2.0], [3.0, 4.0])


STEP = {'kind': 'step', 'initial_value': 0.0, 'final_value': 1.0, 'step_time_s': 1.0}
MULTI_STEP = {
    'kind': 'multi_step',
    'initial_value': 0.0,
    'times_s': [1.0, 2.0],
    'values': [1.0, 2.0],
}
MULTI_SINE = {
    'kind': 'multi_sine',
    'offset': 0.0,
    'amplitudes': [1.0, 2.0],
    'frequencies_hz': [1.0, 2.0],
}


@pytest.mark.parametrize(
    ('fields', 'key', 'match'),
    [
        (
            {},
            'reference.kind',
            "missing; expected one of 'step', 'multi_step', 'sine', 'multi_sine', 'ramp'",
        ),
        ({**STEP, 'kind': 'square'}, 'reference.kind', "expected one of .*got 'square'"),
        ({**STEP, 'kind': 1.0}, 'reference.kind', 'expected one of'),
        (
            {k: v for k, v in STEP.items() if k != 'step_time_s'},
            'reference.step_time_s',
            "missing; kind 'step' expects a float",
        ),
        (
            {k: v for k, v in MULTI_STEP.items() if k != 'values'},
            'reference.values',
            "missing; kind 'multi_step' expects a list of floats",
        ),
        (
            {**STEP, 'amplitude': 1.0},
            'reference.amplitude',
            "unknown key for kind 'step'; expected one of reference.kind, reference.initial_value",
        ),
        ({**STEP, 'time_s': 1.0}, 'reference.time_s', 'unknown key'),
        (
            {**STEP, 'step_time_s': 1},
            'reference.step_time_s',
            r'expected a float \(write 1.0, not 1\), got int',
        ),
        ({**STEP, 'final_value': True}, 'reference.final_value', 'expected a float, got bool'),
        ({**STEP, 'final_value': '1.0'}, 'reference.final_value', 'expected a float, got str'),
        ({**STEP, 'final_value': [1.0]}, 'reference.final_value', 'expected a float, got list'),
        (
            {**STEP, 'initial_value': math.nan},
            'reference.initial_value',
            'expected a finite number',
        ),
        (
            {**MULTI_STEP, 'values': [1.0]},
            'reference.values',
            r'expected 2 elements \(as many as times_s\), got 1',
        ),
        (
            {**MULTI_STEP, 'times_s': [2.0, 2.0]},
            'reference.times_s',
            'expected strictly increasing times',
        ),
        (
            {**MULTI_STEP, 'times_s': [1.0, 2]},
            'reference.times_s',
            'element 1: expected a float, got int',
        ),
        (
            {**MULTI_STEP, 'times_s': 1.0},
            'reference.times_s',
            'expected a list of floats, got float',
        ),
        (
            {**MULTI_STEP, 'times_s': '1.0'},
            'reference.times_s',
            'expected a list of floats, got str',
        ),
        ({**MULTI_STEP, 'times_s': [], 'values': []}, 'reference.times_s', 'non-empty'),
        (
            {**MULTI_STEP, 'values': [1.0, math.inf]},
            'reference.values',
            'element 1: expected a finite number',
        ),
        (
            {**MULTI_SINE, 'frequencies_hz': [1.0]},
            'reference.frequencies_hz',
            r'expected 2 elements \(as many as amplitudes\)',
        ),
        (
            {**MULTI_SINE, 'phases_rad': [0.0, 0.0, 0.0]},
            'reference.phases_rad',
            'expected 2 elements',
        ),
        (
            {**MULTI_SINE, 'frequencies_hz': [1.0, -2.0]},
            'reference.frequencies_hz',
            'element 1: expected a value > 0',
        ),
        (
            {'kind': 'sine', 'offset': 0.0, 'amplitude': 1.0, 'frequency_hz': 0.0},
            'reference.frequency_hz',
            'expected a value > 0',
        ),
        (
            {
                'kind': 'ramp',
                'initial_value': 0.0,
                'final_value': 1.0,
                'start_time_s': 2.0,
                'end_time_s': 1.0,
            },
            'reference.end_time_s',
            'expected end_time_s > start_time_s',
        ),
    ],
)
def test_from_parameters_errors_name_the_key(fields: dict[str, Any], key: str, match: str) -> None:
    with pytest.raises(ConfigError, match=match) as info:
        reference_from_parameters(with_prefix(fields), source='scenario.yaml')
    assert info.value.source == 'scenario.yaml'
    assert info.value.key == key
    assert str(info.value).startswith(f'scenario.yaml: {key}: ')
