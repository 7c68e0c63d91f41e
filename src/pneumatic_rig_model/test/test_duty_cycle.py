"""Tests of pneumatic_rig_model.duty_cycle."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest
from pneumatic_rig_model.duty_cycle import (
    DUTY_CYCLE_LAWS,
    duty_cycle_law,
    ipa_duty_cycles,
    laship_duty_cycles,
    symmetric_duty_cycles,
)
from pneumatic_rig_model.errors import ConfigError

LAW_NAMES = sorted(DUTY_CYCLE_LAWS)
U_GRID = [float(u) for u in np.linspace(-1.5, 1.5, 3001)]


def test_laship_matches_locateli_fig10_discussion() -> None:
    # "control signal of approximately -0.2 ... the duty cycle of the valve B control
    # signal is set at 100% and approximately at 80% for valve A"
    duty_a, duty_b = laship_duty_cycles(-0.2)
    assert duty_b == 1.0
    assert duty_a == pytest.approx(0.8)


@pytest.mark.parametrize(
    ('name', 'u', 'expected'),
    [
        # Locateli eq. (6)
        ('laship', 0.0, (1.0, 1.0)),
        ('laship', 0.3, (1.0, 0.7)),
        ('laship', -0.3, (0.7, 1.0)),
        ('laship', 1.0, (1.0, 0.0)),
        ('laship', -1.0, (0.0, 1.0)),
        ('laship', 2.5, (1.0, 0.0)),
        ('laship', -7.0, (0.0, 1.0)),
        # Faudzi valve table: a = inlet, b = outlet of the regulated chamber
        ('ipa', 0.0, (0.0, 0.0)),
        ('ipa', 0.4, (0.4, 0.0)),
        ('ipa', -0.4, (0.0, 0.4)),
        ('ipa', 1.0, (1.0, 0.0)),
        ('ipa', -1.0, (0.0, 1.0)),
        ('ipa', 3.0, (1.0, 0.0)),
        ('ipa', -3.0, (0.0, 1.0)),
        # complementary
        ('symmetric', 0.0, (0.5, 0.5)),
        ('symmetric', 0.5, (0.75, 0.25)),
        ('symmetric', -0.5, (0.25, 0.75)),
        ('symmetric', 1.0, (1.0, 0.0)),
        ('symmetric', -2.0, (0.0, 1.0)),
    ],
)
def test_law_table(name: str, u: float, expected: tuple[float, float]) -> None:
    result = duty_cycle_law(name)(u)
    assert result == pytest.approx(expected, abs=1e-15)
    assert all(type(x) is float for x in result)


@pytest.mark.parametrize('name', LAW_NAMES)
def test_ranges_and_clipping(name: str) -> None:
    law = duty_cycle_law(name)
    for u in U_GRID:
        duty_a, duty_b = law(u)
        assert 0.0 <= duty_a <= 1.0
        assert 0.0 <= duty_b <= 1.0
        assert law(u) == law(min(max(u, -1.0), 1.0))


@pytest.mark.parametrize('name', LAW_NAMES)
def test_continuous_at_zero(name: str) -> None:
    law = duty_cycle_law(name)
    at_zero = law(0.0)
    for eps in (1e-6, 1e-9, 1e-12):
        for u in (eps, -eps):
            assert law(u) == pytest.approx(at_zero, abs=2 * eps)
    assert law(-0.0) == at_zero


@pytest.mark.parametrize('name', LAW_NAMES)
def test_monotonic(name: str) -> None:
    # more u never means less duty on valve a nor more on valve b
    law = duty_cycle_law(name)
    results = [law(u) for u in U_GRID]
    for (a0, b0), (a1, b1) in pairwise(results):
        assert a1 >= a0
        assert b1 <= b0


def test_ipa_never_energises_both() -> None:
    for u in U_GRID:
        duty_a, duty_b = ipa_duty_cycles(u)
        assert duty_a == 0.0 or duty_b == 0.0


def test_laship_keeps_one_chamber_pressurised() -> None:
    for u in U_GRID:
        assert max(laship_duty_cycles(u)) == 1.0


def test_symmetric_is_complementary() -> None:
    for u in U_GRID:
        assert sum(symmetric_duty_cycles(u)) == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize('name', LAW_NAMES)
def test_numpy_scalar_gives_python_floats(name: str) -> None:
    result = duty_cycle_law(name)(np.float64(-0.25))
    assert all(type(x) is float for x in result)


@pytest.mark.parametrize('name', LAW_NAMES)
@pytest.mark.parametrize('u', [math.nan, math.inf, -math.inf])
def test_non_finite_u_raises(name: str, u: float) -> None:
    with pytest.raises(ValueError, match='controller output u must be finite'):
        duty_cycle_law(name)(u)


@pytest.mark.parametrize('name', LAW_NAMES)
def test_lookup_by_name(name: str) -> None:
    assert duty_cycle_law(name) is DUTY_CYCLE_LAWS[name]


@pytest.mark.parametrize('name', ['LASHIP', 'eq6', '', 'symetric', 3, None])
def test_unknown_name_lists_allowed(name: object) -> None:
    with pytest.raises(ConfigError, match="expected one of 'laship', 'ipa', 'symmetric'") as info:
        duty_cycle_law(name, source='rig.yaml', key='controller.duty_cycle_law')  # type: ignore[arg-type]
    assert info.value.key == 'controller.duty_cycle_law'
    assert str(info.value).startswith('rig.yaml: controller.duty_cycle_law: ')


def test_unknown_name_default_source_and_key() -> None:
    with pytest.raises(ConfigError, match=r"^<parameters>: duty_cycle_law: .*got 'x'"):
        duty_cycle_law('x')
