"""Fixtures of the core's tests: plant parameters built directly (no rig file)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import pytest
from pneumatic_rig_model.plant_parameters import (
    CylinderParameters,
    FlowControlParameters,
    FrictionParameters,
    GasParameters,
    PlantParameters,
    Restriction,
    ValveParameters,
)

NO_FRICTION = FrictionParameters(0.0, 0.0, 1e-3, 1e-3, 0.05, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def _ideal_valve(supply: tuple[float, float], exhaust: tuple[float, float]) -> ValveParameters:
    """A valve with no delays or switching time and the same paths both ways.

    ``supply``, ``exhaust``: (size [m^3/(s*Pa)] or [m^2], critical ratio [-]) of each path.
    """
    supply_path, exhaust_path = (
        Restriction(size, ratio, size, ratio) for size, ratio in (supply, exhaust)
    )
    return ValveParameters(supply_path, exhaust_path, 0.0, 0.0, 0.0)


def _laship_like(**changes: object) -> PlantParameters:
    """Locateli's rig (Table 1-2) with the flow-control valves, 7 bar absolute supply."""
    parameters = PlantParameters(
        cylinder=CylinderParameters(0.16, 1.15e-2, 1.15e-2, 2.832e-5, 2.83e-5),
        gas=GasParameters(288.0, 1.4, 1.4, 1.0, 293.15, 1.22, 293.15),
        valve_a=_ideal_valve((6.90e-9, 0.33), (6.17e-9, 0.36)),
        valve_b=_ideal_valve((7.03e-9, 0.30), (6.16e-9, 0.33)),
        flow_control_a=FlowControlParameters(
            True, Restriction(5.70e-9, 0.26, 2.80e-9, 0.56), 9e-6
        ),
        flow_control_b=FlowControlParameters(
            True, Restriction(4.91e-9, 0.23, 2.74e-9, 0.60), 9e-6
        ),
        friction=FrictionParameters(
            250.0, 230.0, 0.003, 0.003, 0.05, (180.0, 3000.0, 20000.0), (170.0, 2800.0, 25000.0)
        ),
        moving_mass_kg=2.16,
        external_force_n=0.0,
        supply_pressure_pa=7.0e5,
        ambient_pressure_pa=101325.0,
        wiring='three_way_per_chamber',
        flow_law='iso6358',
        laminar_ratio=0.999,
        integration_step_s=5e-5,
        initial_position_m=0.07,
        initial_pressure_a_pa=7.0e5,
        initial_pressure_b_pa=7.0e5,
    )
    return dataclasses.replace(parameters, **changes)


def _differential_cylinder(**changes: object) -> PlantParameters:
    """A 40 mm bore, 16 mm rod cylinder (IPA-like), chamber a the cap side, inlet/outlet wiring."""
    bore = math.pi / 4 * 0.040**2
    annulus = bore - math.pi / 4 * 0.016**2
    area = 1.2e-6  # Cf * Av of a ~1.4 mm orifice
    valve = _ideal_valve((area, 0.0), (area, 0.0))
    off = FlowControlParameters(False, Restriction(0.0, 0.0, 0.0, 0.0), 0.0)
    parameters = _laship_like(
        cylinder=CylinderParameters(0.2, bore, annulus, 5e-6, 5e-6),
        valve_a=valve,
        valve_b=valve,
        flow_control_a=off,
        flow_control_b=off,
        flow_law='orifice',
        wiring='inlet_outlet_chamber_a',
        friction=NO_FRICTION,
        moving_mass_kg=0.5,
        supply_pressure_pa=7.013e5,
        initial_position_m=0.1,
        initial_pressure_a_pa=4.0e5,
        initial_pressure_b_pa=7.013e5,
    )
    return dataclasses.replace(parameters, **changes)


@pytest.fixture
def laship_like() -> Callable[..., PlantParameters]:
    """Factory: ``laship_like(**field_changes)``."""
    return _laship_like


@pytest.fixture
def differential_cylinder() -> Callable[..., PlantParameters]:
    """Factory: ``differential_cylinder(**field_changes)``."""
    return _differential_cylinder
