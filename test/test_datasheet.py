"""Rig files in datasheet terms and the `rig info` figures (issue 15), against hand calculations.

The hand calculations use the numbers of the files (bore, areas, conductances) and textbook
formulas written out here, not the code under test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pneumatic_rig.configuration.datasheet import RigFigures, rig_figures
from pneumatic_rig.configuration.rig_file import config_directory, load_rig_file
from pneumatic_rig_model.cylinder_geometry import with_datasheet_geometry
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.plant import Plant
from pneumatic_rig_model.plant_parameters import PlantParameters

EXAMPLE = config_directory() / 'examples' / 'dsnu_25_200.yaml'
P0 = 101325.0


def figures(name: str) -> RigFigures:
    path = EXAMPLE if name == 'dsnu' else config_directory() / f'{name}.yaml'
    return rig_figures(load_rig_file(path), source=str(path))


def test_example_areas_and_volumes_by_hand() -> None:
    f = figures('dsnu')
    # bore 25 mm, rod 10 mm in chamber b
    assert f['area_a'] == pytest.approx(math.pi / 4 * 0.025**2, rel=1e-12)  # 490.87 mm^2
    assert f['area_b'] == pytest.approx(math.pi / 4 * (0.025**2 - 0.010**2), rel=1e-12)
    assert f['area_a'] * 1e6 == pytest.approx(490.87, abs=0.01)
    assert f['area_b'] * 1e6 == pytest.approx(412.33, abs=0.01)
    # dead volume a: end volume 1.21 cm^3 + 0.3 m of 4 mm tube (3.770 cm^3)
    assert f['dead_volume_a'] == pytest.approx(1.21e-6 + math.pi / 4 * 0.004**2 * 0.3, rel=1e-9)
    assert f['swept_volume_a'] == pytest.approx(490.87e-6 * 0.2, rel=1e-4)


def test_forces_at_supply_by_hand() -> None:
    f = figures('dsnu')
    assert f['force_positive'] == pytest.approx(6.0e5 * 490.87e-6, rel=1e-4)  # 294.5 N
    assert f['force_negative'] == pytest.approx(6.0e5 * 412.33e-6, rel=1e-4)  # 247.4 N
    laship = figures('laship')
    assert laship['force_positive'] == pytest.approx((7.0e5 - P0) * 1.15e-2, rel=1e-12)
    ipa = figures('ipa')
    # IPA's wiring holds chamber b at the supply: +x pushes against it, -x has it alone
    assert ipa['force_positive'] == pytest.approx(0.6e6 * (1.2566e-3 - 1.0556e-3), rel=1e-3)
    assert ipa['force_negative'] == pytest.approx(0.6e6 * 1.0556e-3, rel=1e-3)  # 633 N
    # 50 N of static friction against the 121 N extend force: warned
    assert any('static friction is 41%' in w for w in ipa.warnings)


def test_natural_frequency_by_hand_laship() -> None:
    # symmetric cylinder: both chambers at 7 bar abs at rest; k = n p A^2 / V per chamber
    area, stroke, n, mass = 1.15e-2, 0.160, 1.4, 2.16
    va = 2.832e-5 + area * stroke / 2
    vb = 2.83e-5 + area * stroke / 2
    k = n * 7.0e5 * area**2 / va + n * 7.0e5 * area**2 / vb
    f = figures('laship')
    assert f['stiffness'] == pytest.approx(k, rel=1e-9)
    assert f['natural_frequency'] == pytest.approx(math.sqrt(k / mass) / (2 * math.pi), rel=1e-9)
    assert 50.0 < f['natural_frequency'] < 60.0  # ~56.6 Hz
    # the paper's 33 ms PWM is longer than a quarter of its natural period: warned
    assert any('quarter of the natural period' in w for w in f.warnings)


def test_example_rest_pressures_and_stiffness_by_hand() -> None:
    # rest: chamber b (smaller area) at supply, chamber a balancing it
    ps, gauge = 7.01325e5, 6.0e5
    aa, ab = math.pi / 4 * 0.025**2, math.pi / 4 * (0.025**2 - 0.010**2)
    pa = P0 + gauge * ab / aa
    tube = math.pi / 4 * 0.004**2 * 0.3
    va = 1.21e-6 + tube + aa * 0.1
    vb = 1.02e-6 + tube + ab * 0.1
    k = 1.4 * pa * aa**2 / va + 1.4 * ps * ab**2 / vb
    f = figures('dsnu')
    assert f['stiffness'] == pytest.approx(k, rel=1e-3)
    assert f['natural_frequency'] == pytest.approx(math.sqrt(k / 1.0) / (2 * math.pi), rel=1e-3)
    # the written PWM period is at most a quarter of the natural period: no PWM warning
    assert f['pwm_period'] <= 0.25 / f['natural_frequency']
    assert not any('PWM' in w for w in f.warnings)


def test_ipa_natural_period_is_the_plants_own_oscillation() -> None:
    """IPA's wiring holds chamber b at the supply: the air spring is chamber a's alone, so
    ``rig info``'s natural period is the period the plant itself oscillates with, valves
    shut (chamber a sealed) and no friction, after a 1 % push of chamber a's pressure."""
    nodes = load_rig_file(config_directory() / 'ipa.yaml')
    frictionless = {
        'friction.static_positive_n': 0.0,
        'friction.static_negative_n': 0.0,
        'friction.curve_positive_coefficients': [0.0, 0.0, 0.0],
        'friction.curve_negative_coefficients': [0.0, 0.0, 0.0],
    }
    plant_nodes = dict(nodes['plant_simulator'], **frictionless)
    f = rig_figures(dict(nodes, plant_simulator=plant_nodes), source='ipa, frictionless')
    assert f['stiffness_b'] == 0.0
    # at rest at mid-stroke: p_a A_a = p_s A_b + p_0 (A_a - A_b)
    aa, ab, ps = 1.2566e-3, 1.0556e-3, 701300.0
    rest = (ps * ab + P0 * (aa - ab)) / aa
    pushed = dict(plant_nodes, **{'initial.position_m': 0.1, 'initial.pressure_a_pa': 1.01 * rest})
    plant = Plant(PlantParameters.from_parameters(pushed, source='ipa, pushed'))
    dt = 1e-5
    position = np.empty(50_000)  # 0.5 s, about 10 periods
    for i in range(position.size):
        plant.advance(dt, False, False)
        position[i] = plant.state().position_m
    swing = position - 0.5 * (position.max() + position.min())
    upward = np.flatnonzero((swing[:-1] < 0.0) & (swing[1:] >= 0.0))
    assert upward.size >= 8
    period = np.mean(np.diff(upward)) * dt
    assert period == pytest.approx(f['natural_period'], rel=0.02)


def test_a_pwm_period_above_an_eighth_of_the_natural_period_is_noted() -> None:
    """The example's 9 ms on its 13.7 Hz (1 kg) is 0.12 natural periods: no note. A quarter of
    the mass doubles f_n: 9 ms is then 0.25 of the period, past the 1/8 the tuning aims at."""
    nodes = load_rig_file(EXAMPLE)
    assert not rig_figures(nodes, source='example').warnings
    light = dict(nodes['plant_simulator'], **{'load.moving_mass_kg': 0.26})
    f = rig_figures(dict(nodes, plant_simulator=light), source='light')
    assert 0.125 < f['pwm_per_natural_period'] <= 0.25
    assert [w for w in f.warnings if 'an eighth of the natural period' in w]


def test_a_rig_that_cannot_extend_against_chamber_b_at_the_supply_is_warned() -> None:
    """A through-rod cylinder (A_a = A_b) with IPA's wiring: chamber b at the supply cancels
    chamber a at the supply, the +x force is 0: warned, no division by it."""
    nodes = load_rig_file(config_directory() / 'ipa.yaml')
    area = nodes['plant_simulator']['cylinder.piston_area_a_m2']
    through = dict(nodes['plant_simulator'], **{'cylinder.piston_area_b_m2': area})
    f = rig_figures(dict(nodes, plant_simulator=through), source='through-rod ipa')
    assert f['force_positive'] == 0.0
    assert any('cannot extend' in w for w in f.warnings)


def test_largest_speed_by_hand_laship() -> None:
    # meter-out: the choked flow out of chamber b through flow-control valve b's path
    # 1-2 (2.74e-9 m^3/(s Pa)): v = R T C rho0 / A (the pressure cancels)
    v = 288.0 * 293.15 * 2.74e-9 * 1.22 / 1.15e-2
    assert figures('laship')['speed_max_positive'] == pytest.approx(v, rel=1e-9)
    assert 0.02 < v < 0.03  # the rig file's "0.024 m/s"


def test_filling_time_by_hand_ipa() -> None:
    # orifice law, Cf 0.8, d 2.5 mm: q = Cf Av C1 p / sqrt(T), C1 = sqrt(k/R (2/(k+1))^6)
    k, r, t = 1.4, 287.0, 294.5
    c1 = math.sqrt(k / r * (2 / (k + 1)) ** ((k + 1) / (k - 1)))
    g = 0.8 * math.pi / 4 * 0.0025**2 * c1 / math.sqrt(t)
    va = 1.0e-5 + 1.2566e-3 * 0.1
    tau = va * 6.0e5 / (1.4 * r * t * g * 7.013e5)
    assert figures('ipa')['filling_time_constant'] == pytest.approx(tau, rel=1e-3)


def test_friction_share_by_hand() -> None:
    f = figures('laship')
    assert f['static_friction_share'] == pytest.approx(85.0 / ((7.0e5 - P0) * 1.15e-2), rel=1e-9)


def test_area_and_bore_for_one_chamber_refused_naming_both_keys() -> None:
    flat = {
        'cylinder.bore_m': 0.025,
        'cylinder.rod_diameter_m': 0.01,
        'cylinder.rod_side': 'b',
        'cylinder.piston_area_a_m2': 4.9e-4,
    }
    with pytest.raises(ConfigError) as error:
        with_datasheet_geometry(flat, source='rig.yaml')
    assert 'cylinder.piston_area_a_m2' in str(error.value)
    assert 'cylinder.bore_m' in str(error.value)
    assert str(error.value).startswith('rig.yaml: ')


def test_dead_volume_and_end_volume_refused_naming_both_keys() -> None:
    flat = {'cylinder.dead_volume_b_m3': 1e-5, 'cylinder.end_volume_b_m3': 1e-6}
    with pytest.raises(ConfigError) as error:
        with_datasheet_geometry(flat, source='rig.yaml')
    assert 'cylinder.dead_volume_b_m3' in str(error.value)
    assert 'cylinder.end_volume_b_m3' in str(error.value)


def test_rod_wider_than_bore_refused() -> None:
    flat = {'cylinder.bore_m': 0.025, 'cylinder.rod_diameter_m': 0.03, 'cylinder.rod_side': 'b'}
    with pytest.raises(ConfigError, match='cylinder.rod_diameter_m'):
        with_datasheet_geometry(flat, source='rig.yaml')


def test_rod_side_a_puts_the_annulus_on_chamber_a() -> None:
    flat = {'cylinder.bore_m': 0.04, 'cylinder.rod_diameter_m': 0.016, 'cylinder.rod_side': 'a'}
    out = with_datasheet_geometry(flat, source='x')
    assert out['cylinder.piston_area_a_m2'] < out['cylinder.piston_area_b_m2']
    assert out['cylinder.piston_area_b_m2'] == pytest.approx(math.pi / 4 * 0.04**2)


def test_equilibrium_zero_net_force_and_refuses_given_pressures() -> None:
    nodes = load_rig_file(EXAMPLE)
    plant = PlantParameters.from_parameters(nodes['plant_simulator'], source=str(EXAMPLE))
    c = plant.cylinder
    force = (plant.initial_pressure_a_pa - P0) * c.piston_area_a_m2 - (
        plant.initial_pressure_b_pa - P0
    ) * c.piston_area_b_m2
    assert abs(force - plant.external_force_n) < 1e-6
    assert plant.initial_pressure_b_pa == plant.supply_pressure_pa  # the smaller area at supply
    flat = dict(nodes['plant_simulator'], **{'initial.pressure_a_pa': 6.0e5})
    with pytest.raises(ConfigError, match='initial.pressure_a_pa'):
        PlantParameters.from_parameters(flat, source='x')


def test_equilibrium_with_a_load_balances_it() -> None:
    nodes = load_rig_file(EXAMPLE)
    flat = dict(nodes['plant_simulator'], **{'load.external_force_n': 100.0})
    plant = PlantParameters.from_parameters(flat, source='x')
    c = plant.cylinder
    force = (plant.initial_pressure_a_pa - P0) * c.piston_area_a_m2 - (
        plant.initial_pressure_b_pa - P0
    ) * c.piston_area_b_m2
    assert force == pytest.approx(100.0, abs=1e-6)
    too_much = dict(nodes['plant_simulator'], **{'load.external_force_n': 1000.0})
    with pytest.raises(ConfigError, match='initial.equilibrium'):
        PlantParameters.from_parameters(too_much, source='x')


def test_example_starting_tuning_by_hand() -> None:
    """The example's controller values from the rule (docs/YOUR_CYLINDER.md): f_n = 13.69 Hz,
    v_max = 23.08 mm/s (-x) -> K_v = 2 pi 13.69 / 8 = 10.75 1/s, P = K_v / v_max = 466 u/m,
    D = 1 / v_max = 43.3 u s/m, I = 0; the friction band F_S / (F P) = 18.9 N /
    (247.4 N x 466 u/m) = 0.164 mm; PWM min(33 ms, 1 / (8 f_n) = 9.1 ms) -> 9 ms."""
    nodes = load_rig_file(EXAMPLE)
    f = rig_figures(nodes, source=str(EXAMPLE))
    assert f['natural_frequency'] == pytest.approx(13.69, abs=0.01)
    v_max = min(f['speed_max_positive'], f['speed_max_negative'])
    assert v_max * 1e3 == pytest.approx(23.08, abs=0.01)
    k_v = 2 * math.pi * 13.69 / 8
    pid = nodes['controller']
    assert pid['pid.p'] == pytest.approx(k_v / 0.02308, rel=3e-3)  # 466
    assert pid['pid.d'] == pytest.approx(1 / 0.02308, rel=3e-3)  # 43.3
    assert pid['pid.i'] == 0.0
    assert 18.9 / (247.4 * pid['pid.p']) == pytest.approx(0.164e-3, rel=1e-2)
    assert nodes['valve_driver']['pwm.period_s'] == 0.009
    # the resting command: valve a at ~55 % duty, in the integral clamp
    assert pid['pid.i_min'] <= pid['pid.initial_integral'] <= 0.0
    assert pid['pid.initial_integral'] == pytest.approx(-0.45, abs=0.01)
