"""Fault injection: each fault does to the plant or the readings what the hardware fault would."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.faults import (
    Fault,
    SensorFaults,
    apply_plant_faults,
    faults_from_parameters,
)
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import PlantParameters


def test_a_valve_stuck_closed_ignores_its_gate(
    laship_like: Callable[..., PlantParameters],
) -> None:
    nominal = laship_like()
    stuck = apply_plant_faults(nominal, [Fault('valve_stuck_closed', 0.0, target='b')], 0.0)
    plant = Plant(stuck)
    plant.advance(
        0.5, True, True
    )  # valve b commanded on, but its spool stays de-energised: B exhausts
    s = plant.state()
    assert s.valve_opening_b == 0.0 and s.valve_opening_a == 1.0
    assert (
        s.pressure_b_pa < 6.8e5 and s.position_m > nominal.initial_position_m + 0.005
    )  # B vents: moves to +x


def test_a_valve_stuck_open_stays_energised(laship_like: Callable[..., PlantParameters]) -> None:
    plant = Plant(
        apply_plant_faults(laship_like(), [Fault('valve_stuck_open', 0.0, target='a')], 0.0)
    )
    plant.advance(0.2, False, False)
    assert plant.state().valve_opening_a == 1.0 and plant.state().valve_opening_b == 0.0


def test_a_leak_between_closed_chambers_equalises_their_pressures(
    differential_cylinder: Callable[..., PlantParameters],
) -> None:
    nominal = differential_cylinder(
        wiring='three_way_per_chamber', initial_position_m=0.0, external_force_n=1.0e4
    )
    leaky = apply_plant_faults(nominal, [Fault('leak_between_chambers', 0.0, value=2e-9)], 0.0)
    # close both chambers: stuck de-energised 2/2-like behaviour via zero-size valves is not
    # available, so keep the piston at its stop and compare the pressure difference with and
    # without the leak after the same time
    tight, leaking = Plant(nominal), Plant(leaky)
    for plant in (tight, leaking):
        plant.state_vector[2], plant.state_vector[3] = 6.0e5, 3.0e5
        plant.advance(0.01, True, False)
    assert abs(leaking.state().pressure_a_pa - leaking.state().pressure_b_pa) < abs(
        tight.state().pressure_a_pa - tight.state().pressure_b_pa
    )


def test_a_leak_to_atmosphere_empties_a_closed_chamber(
    differential_cylinder: Callable[..., PlantParameters],
) -> None:
    nominal = differential_cylinder(initial_position_m=0.0, external_force_n=1.0e4)
    plant = Plant(
        apply_plant_faults(
            nominal, [Fault('leak_to_atmosphere', 0.0, target='a', value=5e-9)], 0.0
        )
    )
    plant.advance(2.0, False, False)  # both 2/2 valves closed: only the leak
    assert plant.state().pressure_a_pa == pytest.approx(nominal.ambient_pressure_pa, rel=0.02)


def test_a_supply_drop_lowers_the_pressurised_chamber_to_the_new_supply(
    laship_like: Callable[..., PlantParameters],
) -> None:
    plant = Plant(
        apply_plant_faults(laship_like(), [Fault('supply_pressure', 0.0, value=5.0e5)], 0.0)
    )
    plant.advance(2.0, True, True)
    assert plant.state().pressure_a_pa == pytest.approx(5.0e5, rel=2e-3)


def test_friction_increase_and_load_step_change_the_plant(
    laship_like: Callable[..., PlantParameters],
) -> None:
    nominal = laship_like()
    changed = apply_plant_faults(
        nominal,
        [Fault('friction_increase', 1.0, value=2.0), Fault('load_force', 1.0, value=50.0)],
        1.5,
    )
    assert changed.friction_scale == 2.0 and changed.external_force_n == 50.0
    assert (
        apply_plant_faults(nominal, [Fault('friction_increase', 1.0, 2.0, value=2.0)], 2.5)
        == nominal
    )


def test_sensor_faults_drop_freeze_bias_and_miss_counts() -> None:
    times = np.arange(10) * 0.1
    readings = np.arange(10, dtype=float)
    faults = [
        Fault('sensor_dropout', 0.2, 0.4, 'pressure_a'),
        Fault('sensor_frozen', 0.5, 0.8, 'pressure_b'),
        Fault('sensor_bias', 0.0, 0.3, 'position', 0.5),
        Fault('encoder_missed_counts', 0.6, math.inf, 'position', 3.0),
    ]
    sf = SensorFaults(faults, seed=1, encoder_pitch_m=1.69e-4)
    a, valid_a = sf.apply('pressure_a', times, readings)
    assert list(valid_a) == [True, True, False, False] + [True] * 6
    b, _ = sf.apply('pressure_b', times, readings)
    assert list(b[5:8]) == [4.0, 4.0, 4.0] and b[8] == 8.0
    x, _ = sf.apply('position', times, readings)
    assert list(x[:3]) == [0.5, 1.5, 2.5] and x[3] == 3.0
    assert x[6] == pytest.approx(6.0 - 3 * 1.69e-4)


def test_a_frozen_sensor_stays_frozen_when_the_fault_list_around_it_changes() -> None:
    """The plant node rebuilds the sensor faults at every change of its fault list: a sensor
    frozen under both lists keeps the value it froze at (it re-froze at the reading then)."""
    frozen = Fault('sensor_frozen', 0.0, math.inf, 'position')
    before = SensorFaults([frozen], seed=1)
    x, _ = before.apply('position', np.array([0.0, 0.1]), np.array([5.0, 6.0]))
    assert list(x) == [5.0, 5.0]
    after = SensorFaults([frozen, Fault('load_force', 0.2, 1.0, value=100.0)], seed=1)
    after.continue_from(before)
    x, _ = after.apply('position', np.array([0.2, 0.3]), np.array([7.0, 8.0]))
    assert list(x) == [5.0, 5.0]
    # a list without a position fault in between: a later freeze takes the reading then, not
    # the value kept from before
    between = SensorFaults([Fault('sensor_bias', 0.0, math.inf, 'pressure_a', 1.0)], seed=1)
    between.continue_from(after)
    again = SensorFaults([frozen], seed=1)
    again.continue_from(between)
    x, _ = again.apply('position', np.array([0.4]), np.array([9.0]))
    assert list(x) == [9.0]


def test_fault_entries_are_validated_naming_the_entry() -> None:
    entries = [
        {'kind': 'valve_stuck_closed', 'target': 'b', 'start_s': 1.0, 'end_s': 2.0},
        {'kind': 'supply_pressure', 'value': 5.0e5, 'start_s': 3.0},
    ]
    faults = faults_from_parameters(entries, source='s.yaml')
    assert faults[1].end_s == math.inf
    with pytest.raises(ConfigError, match=r'scenario.faults\[0\].end_s'):
        faults_from_parameters(
            [{'kind': 'valve_slow', 'target': 'a', 'value': 0.01, 'start_s': 2.0, 'end_s': 1.0}],
            source='s.yaml',
        )
    with pytest.raises(ConfigError, match='target: expected one of a, b'):
        faults_from_parameters(
            [{'kind': 'valve_stuck_open', 'target': 'c', 'start_s': 0.0}], source='s.yaml'
        )
    with pytest.raises(ConfigError, match=r'scenario.faults\[0\].colour'):
        faults_from_parameters(
            [{'kind': 'load_force', 'value': 1.0, 'start_s': 0.0, 'colour': 'red'}],
            source='s.yaml',
        )
