"""Physical properties of the plant (Faudzi eq. 3-4, Locateli eq. 3-5).

Conservation, balance, stick, stops.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from itertools import pairwise

import numpy as np
import pytest
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import FrictionParameters, PlantParameters


def chamber_volumes(p: PlantParameters, x: float) -> tuple[float, float]:
    c = p.cylinder
    return c.dead_volume_a_m3 + c.piston_area_a_m2 * x, c.dead_volume_b_m3 + c.piston_area_b_m2 * (
        c.stroke_m - x
    )


@pytest.mark.parametrize('polytropic_index', [1.0, 1.4])
def test_closed_chamber_follows_the_polytropic_law_while_the_piston_moves(
    differential_cylinder: Callable[..., PlantParameters],
    polytropic_index: float,
) -> None:
    # chamber a closed (both 2/2 valves off), chamber b at supply pushes the piston: p V^n must
    # stay constant
    p = differential_cylinder()
    p = dataclasses.replace(p, gas=dataclasses.replace(p.gas, polytropic_index=polytropic_index))
    plant = Plant(p)
    invariant0 = (
        p.initial_pressure_a_pa * chamber_volumes(p, p.initial_position_m)[0] ** polytropic_index
    )
    moved = 0.0
    for _ in range(200):
        plant.advance(1e-3, False, False)
        s = plant.state()
        moved = max(moved, abs(s.position_m - p.initial_position_m))
        invariant = s.pressure_a_pa * chamber_volumes(p, s.position_m)[0] ** polytropic_index
        assert invariant == pytest.approx(invariant0, rel=2e-4)
    assert moved > 0.01  # the test is about a moving piston


def test_supply_air_mass_equals_the_air_that_filled_a_fixed_chamber(
    differential_cylinder: Callable[..., PlantParameters],
) -> None:
    p = differential_cylinder(
        initial_position_m=0.0, external_force_n=1.0e4
    )  # a load holds it at the stop
    p = dataclasses.replace(p, gas=dataclasses.replace(p.gas, polytropic_index=1.0))
    plant = Plant(p)
    plant.advance(0.2, True, False)  # inlet open, outlet closed
    s = plant.state()
    assert s.position_m == 0.0
    volume = chamber_volumes(p, 0.0)[0]
    rt = p.gas.gas_constant_j_per_kg_k * p.gas.temperature_k
    assert s.pressure_a_pa > p.initial_pressure_a_pa + 1e5
    assert s.supply_air_mass_kg == pytest.approx(
        (s.pressure_a_pa - p.initial_pressure_a_pa) * volume / rt, rel=1e-3
    )


def test_a_balanced_piston_stays_at_rest(
    differential_cylinder: Callable[..., PlantParameters],
) -> None:
    # p_a A_a - p_b A_b - p_atm (A_a - A_b) = F_load: no motion without friction
    p = differential_cylinder()
    c = p.cylinder
    load = 35.0
    pressure_a = (
        load
        + p.initial_pressure_b_pa * c.piston_area_b_m2
        + p.ambient_pressure_pa * (c.piston_area_a_m2 - c.piston_area_b_m2)
    ) / c.piston_area_a_m2
    plant = Plant(dataclasses.replace(p, external_force_n=load, initial_pressure_a_pa=pressure_a))
    plant.advance(1.0, False, False)
    s = plant.state()
    assert abs(s.position_m - p.initial_position_m) < 1e-9
    assert abs(s.pneumatic_force_n - load) < 1e-6


def test_below_static_friction_the_piston_stays_stuck(
    laship_like: Callable[..., PlantParameters],
) -> None:
    p = laship_like()
    area = p.cylinder.piston_area_a_m2
    just_below = p.friction.static_positive_n * 0.95 / area  # pressure difference [Pa]
    plant = Plant(
        dataclasses.replace(p, initial_pressure_b_pa=p.initial_pressure_a_pa - just_below)
    )
    plant.state_vector[2:6] = [7.0e5, 7.0e5 - just_below, 7.0e5, 7.0e5 - just_below]
    # both valves energised: both chambers at supply... keep B below by holding its pressure:
    # advance in tiny steps
    x0 = plant.state().position_m
    for _ in range(100):
        plant.state_vector[3] = plant.state_vector[5] = 7.0e5 - just_below
        plant.advance(1e-3, True, True)
    assert plant.state().position_m == x0
    assert plant.state().velocity_m_per_s == 0.0


def test_above_static_friction_the_piston_breaks_away(
    laship_like: Callable[..., PlantParameters],
) -> None:
    p = laship_like()
    above = p.friction.static_positive_n * 1.05 / p.cylinder.piston_area_a_m2
    plant = Plant(p)
    x0 = plant.state().position_m
    for _ in range(20):
        plant.state_vector[3] = plant.state_vector[5] = 7.0e5 - above
        plant.advance(1e-3, True, True)
    assert plant.state().position_m > x0


@pytest.mark.parametrize('gates, stop', [((True, False), 'end'), ((False, True), 'start')])
def test_end_stops_hold_and_add_no_energy(
    laship_like: Callable[..., PlantParameters], gates: tuple[bool, bool], stop: str
) -> None:
    p = laship_like(
        friction=FrictionParameters(0.0, 0.0, 1e-3, 1e-3, 0.05, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    )
    plant = Plant(p)
    positions, speeds = [], []
    for _ in range(4000):
        plant.advance(1e-3, *gates)
        s = plant.state()
        positions.append(s.position_m)
        speeds.append(s.velocity_m_per_s)
    positions = np.array(positions)
    assert positions.min() >= 0.0 and positions.max() <= p.cylinder.stroke_m
    expected = p.cylinder.stroke_m if stop == 'end' else 0.0
    assert positions[-1] == expected
    assert speeds[-1] == 0.0
    # kinetic energy never jumps up at the stop
    touched = int(np.argmax(positions == expected))
    assert all(abs(v) <= abs(speeds[touched - 1]) + 1e-12 for v in speeds[touched:])


def fixed_gating_run(parameters: PlantParameters) -> tuple[float, float, float]:
    """15 s of the LASHIP plant under a decisive gating pattern: final x, min p_a, min p_b."""
    phases = [
        (1.0, 0.4),
        (1.0, 1.0),
        (0.4, 1.0),
        (1.0, 1.0),
        (1.0, 0.3),
        (1.0, 1.0),
        (0.5, 1.0),
        (1.0, 1.0),
    ]
    plant = Plant(parameters)
    period = 0.033
    low_a = low_b = math.inf
    for k in range(455):
        duty_a, duty_b = phases[int(k * period) % len(phases)] if k * period < 14.0 else (1.0, 1.0)
        cuts = sorted({0.0, duty_a * period, duty_b * period, period})
        for start, end in pairwise(cuts):
            middle = 0.5 * (start + end)
            plant.advance(end - start, middle < duty_a * period, middle < duty_b * period)
            s = plant.state()
            low_a, low_b = min(low_a, s.pressure_a_pa), min(low_b, s.pressure_b_pa)
    return plant.state().position_m, low_a, low_b


def test_halving_the_step_changes_a_15_s_run_by_less_than_a_micrometre(
    laship_like: Callable[..., PlantParameters],
) -> None:
    coarse = fixed_gating_run(laship_like(integration_step_s=5e-5))
    fine = fixed_gating_run(laship_like(integration_step_s=2.5e-5))
    assert abs(coarse[0] - fine[0]) < 1e-6
    assert coarse[1] == pytest.approx(fine[1], rel=1e-3)
    assert coarse[2] == pytest.approx(fine[2], rel=1e-3)
    assert abs(coarse[0] - 0.07) > 0.005  # the piston really moved


def test_the_stiff_pipes_stay_stable_at_a_coarse_step(
    laship_like: Callable[..., PlantParameters],
) -> None:
    plant = Plant(laship_like(integration_step_s=1e-3))
    assert plant.pressure_substeps > 1
    for k in range(300):
        plant.advance(0.0165, k % 2 == 0, k % 3 == 0)
        s = plant.state()
        for pressure in (
            s.pressure_a_pa,
            s.pressure_b_pa,
            s.pipe_pressure_a_pa,
            s.pipe_pressure_b_pa,
        ):
            assert 101325.0 * 0.999 <= pressure <= 7.0e5 * 1.001


def test_valve_delay_and_switching_time_shape_the_spool_opening(
    laship_like: Callable[..., PlantParameters],
) -> None:
    p = laship_like()
    valve = dataclasses.replace(p.valve_a, opening_delay_s=2e-3, switching_time_s=1e-3)
    plant = Plant(dataclasses.replace(p, valve_a=valve))
    plant.advance(1.9e-3, True, False)
    assert plant.state().valve_opening_a == 0.0
    plant.advance(0.6e-3, True, False)  # 0.5 ms into the 1 ms travel
    assert plant.state().valve_opening_a == pytest.approx(0.5, abs=0.06)
    plant.advance(1e-3, True, False)
    assert plant.state().valve_opening_a == 1.0


def test_an_array_of_cylinders_integrates_each_as_a_single_plant_would(
    laship_like: Callable[..., PlantParameters],
) -> None:
    from pneumatic_rig_model.plant import PlantArray

    parameters = [laship_like(initial_position_m=0.02 + 0.01 * i) for i in range(5)]
    array = PlantArray(parameters)
    singles = [Plant(p) for p in parameters]
    for k in range(60):
        array.gates[:, 0] = True
        array.gates[:, 1] = [(k + i) % 3 == 0 for i in range(5)]
        array.advance(0.0165)
        for i, plant in enumerate(singles):
            plant.advance(0.0165, True, bool(array.gates[i, 1]))
    for i, plant in enumerate(singles):
        assert array.plants[i].state() == plant.state()
    assert len({round(p.state().position_m, 6) for p in array.plants}) == 5


def test_cylinders_of_an_array_advanced_alone_then_together_match_single_plants(
    laship_like: Callable[..., PlantParameters],
) -> None:
    """A gate change on one cylinder integrates that cylinder alone to the change.

    The array then brings every cylinder to a common time with per-cylinder durations: the same
    states as single plants.
    """
    from pneumatic_rig_model.plant import PlantArray

    parameters = [laship_like(initial_position_m=0.03 + 0.01 * i) for i in range(3)]
    array = PlantArray(parameters)
    singles = [Plant(p) for p in parameters]
    gates = [[True, False], [False, True], [True, True]]
    for tick in range(40):
        done = [0.0, 0.0, 0.0]
        switch = tick % 3  # this cylinder's valve b toggles 4.1 ms into the 10 ms tick
        array.gates[:] = gates
        array.advance_cylinder(switch, 0.0041)
        singles[switch].advance(0.0041, *gates[switch])
        done[switch] = 0.0041
        gates[switch][1] = not gates[switch][1]
        array.gates[:] = gates
        array.advance([0.01 - d for d in done])
        for i, plant in enumerate(singles):
            plant.advance(0.01 - done[i], *gates[i])
    for i, plant in enumerate(singles):
        assert array.plants[i].state() == plant.state()
        assert array.plants[i].time_s == pytest.approx(0.4, abs=1e-12)
