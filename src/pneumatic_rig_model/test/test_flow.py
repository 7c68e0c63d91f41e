"""Valve flow laws: ISO 6358 (Locateli eq. 1-2) and the orifice (Faudzi eq. 8-10)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pneumatic_rig_model.flow import iso6358_mass_flow, orifice_mass_flow

C, B, T, RHO0, T0 = 6.90e-9, 0.33, 293.15, 1.22, 293.15


def iso(p_up: float, p_down: float, b: float = B) -> float:
    return iso6358_mass_flow(p_up, p_down, C, b, T, RHO0, T0, 0.999)


@pytest.mark.parametrize('b', [0.2, 0.33, 0.528, 0.6])
def test_iso_flow_is_continuous_at_the_critical_ratio(b: float) -> None:
    p_up = 7.0e5
    below, above = iso(p_up, p_up * (b - 1e-9), b), iso(p_up, p_up * (b + 1e-9), b)
    assert above == pytest.approx(below, rel=1e-6)


def test_iso_choked_flow_is_the_standard_value_and_ignores_downstream_pressure() -> None:
    p_up = 7.0e5
    choked = [iso(p_up, r * p_up) for r in np.linspace(0.0, B, 7)]
    # ISO 6358: q = C rho0 p1 sqrt(T0/T1) when choked
    assert choked == pytest.approx([C * RHO0 * p_up] * 7, rel=1e-12)


def test_iso_flow_is_zero_at_equal_pressures_and_never_reverses() -> None:
    assert iso(5e5, 5e5) == 0.0
    assert iso(5e5, 6e5) == 0.0
    assert iso(5e5, 5e5 * (1 - 1e-6)) > 0.0


def test_iso_flow_decreases_monotonically_and_continuously_to_zero() -> None:
    p_up = 7.0e5
    ratios = np.linspace(0.0, 1.0, 20001)
    flows = np.array([iso(p_up, r * p_up) for r in ratios])
    assert np.all(np.diff(flows) <= 1e-18)
    # no jump anywhere, including the laminar threshold 0.999
    assert np.max(np.abs(np.diff(flows))) < 0.01 * flows[0]


def test_iso_subsonic_flow_matches_the_ellipse() -> None:
    # independent point: a = 0.8, psi = sqrt(1 - ((0.8 - b)/(1 - b))^2)
    a = 0.8
    psi = math.sqrt(1.0 - ((a - B) / (1.0 - B)) ** 2)
    assert iso(6e5, a * 6e5) == pytest.approx(C * RHO0 * 6e5 * psi, rel=1e-12)


def test_orifice_critical_ratio_is_0528_for_air_and_flow_is_continuous_there() -> None:
    k = 1.4
    critical = (2 / (k + 1)) ** (k / (k - 1))
    assert critical == pytest.approx(0.5283, abs=1e-4)
    area, p_up = 1e-6, 6e5
    below = orifice_mass_flow(p_up, p_up * (critical - 1e-9), area, 294.5, k, 287.0)
    above = orifice_mass_flow(p_up, p_up * (critical + 1e-9), area, 294.5, k, 287.0)
    assert above == pytest.approx(below, rel=1e-6)


def test_orifice_choked_flow_ignores_downstream_pressure_and_matches_saint_venant() -> None:
    area, p_up, t = 1e-6, 6e5, 294.5
    flows = [orifice_mass_flow(p_up, r * p_up, area, t, 1.4, 287.0) for r in (0.0, 0.2, 0.5)]
    # Saint-Venant/Wantzel choked mass flux for air: 0.0404 * p / sqrt(T) per m^2
    # (Richer-Hurmuzlu C1 = 0.0404)
    assert flows == pytest.approx([0.040418 * p_up / math.sqrt(t) * area] * 3, rel=1e-4)


def test_orifice_flow_is_zero_at_equal_pressures() -> None:
    assert orifice_mass_flow(4e5, 4e5, 1e-6, 294.5) == 0.0
    assert orifice_mass_flow(4e5, 4e5 * (1 - 1e-6), 1e-6, 294.5) > 0.0
