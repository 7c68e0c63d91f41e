"""A rig's figures in datasheet terms (``pneumatic-rig rig info``) and a new rig file from a
datasheet (``pneumatic-rig rig new``). ROS-free.

The figures (:func:`rig_figures`), each with the rule it comes from:

* areas and dead volumes (from the datasheet keys: :mod:`pneumatic_rig_model.cylinder_geometry`);
* the force at supply in +x and -x: ``(p_s - p_0) A_a`` and ``(p_s - p_0) A_b`` (the other
  chamber exhausted); with chamber b held at the supply (``inlet_outlet_chamber_a``) +x
  pushes against it: ``(p_s - p_0)(A_a - A_b)``;
* the largest speed the valves allow: the smaller of (1) the choked supply flow into the
  driving chamber at the pressure the load and the sliding friction need,
  ``v = R T q / (p A)`` (``dp/dt = 0`` in the chamber equation), and (2) the choked exhaust
  of the other chamber, ``v = R T q_exhaust / (p A)`` with ``q_exhaust = g p`` (so
  ``v = R T g / A``), through the valve's exhaust path, or the flow-control valve's path
  out of the chamber where it is smaller; ``q = g p_up`` is the choked mass flow, with
  ``g = C rho_0 sqrt(T_0 / T)`` (ISO 6358) or ``g = Cf pi/4 d^2 C_1 / sqrt(T)`` (orifice,
  ``C_1 = sqrt(k / R (2 / (k + 1))^((k + 1) / (k - 1)))``);
* the pneumatic stiffness at mid-stroke: ``k = n p A^2 / V`` per chamber (n the polytropic
  index), both chambers together, at the rest pressures of ``initial.equilibrium`` (chamber
  b none where the regulator holds it at the supply: ``inlet_outlet_chamber_a``); the
  natural frequency ``f_n = sqrt(k / M) / (2 pi)``;
* the chamber filling time constant: the time the choked supply flow takes to raise the
  mid-stroke chamber from ambient to supply at fixed volume,
  ``tau = V (p_s - p_0) / (n R T g p_s)``;
* the PWM period against the natural period ``1 / f_n`` and against ``tau``;
* the static friction as a share of the force at supply;
* warnings where a combination is implausible.

The starting tuning (:func:`starting_tuning`; :func:`starting_tuning_inlet_outlet` for an
IPA-like rig) is written down in ``docs/YOUR_CYLINDER.md``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from itertools import pairwise
from pathlib import Path
from typing import Any

from pneumatic_rig_model.cylinder_geometry import circle_area, read_datasheet_cylinder
from pneumatic_rig_model.errors import ConfigError
from pneumatic_rig_model.plant_parameters import PlantParameters, equilibrium_pressures

from pneumatic_rig.configuration.rig_check import force_limits_n

__all__ = [
    'LIKE_RIGS',
    'Figure',
    'RigFigures',
    'choked_gain',
    'format_figures',
    'mean_rest_force',
    'new_rig_text',
    'resting_command',
    'rig_figures',
    'starting_tuning',
    'starting_tuning_inlet_outlet',
]

#: Warn where the PWM period exceeds this share of the natural period (the mass no longer
#: filters the PWM pulses: the piston follows each one).
PWM_SHARE_OF_NATURAL_PERIOD = 0.25
#: The share the starting tuning aims at (rule 1: 1 / (8 f_n)); between the two a note. Measured
#: with the rule's gains on a 32 mm bore, 0.8 kg cylinder (27.5 Hz, the period held at the
#: 5 ms floor, 0.14 natural periods): a +20 mm step hunts 0.16-0.19 mm peak to peak at rest;
#: at 4 ms (0.11) or with 1.2 kg (22.4 Hz, 0.11) it settles.
PWM_SHARE_AIMED_AT = 0.125
#: Warn where the static friction exceeds this share of the force at supply.
FRICTION_SHARE = 0.20


@dataclass(frozen=True)
class Figure:
    """One figure: SI value and unit, the datasheet's value and unit, the rule."""

    name: str
    value: float
    unit: str
    shown: float
    shown_unit: str
    rule: str


@dataclass
class RigFigures:
    """The figures of one rig, by name, and the warnings."""

    figures: dict[str, Figure] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def add(
        self, name: str, value: float, unit: str, scale: float, shown_unit: str, rule: str
    ) -> None:
        self.figures[name] = Figure(name, value, unit, value * scale, shown_unit, rule)

    def __getitem__(self, name: str) -> float:
        return self.figures[name].value


def choked_gain(plant: PlantParameters, restriction_size: float) -> float:
    """``g`` [kg/(s*Pa)] with ``q = g p_up`` the choked mass flow of a restriction of ``plant``.

    ISO 6358: ``C rho_0 sqrt(T_0 / T)``; orifice: ``Cf Av C_1 / sqrt(T)`` (the size is
    ``Cf Av`` there).
    """
    g = plant.gas
    if plant.flow_law == 'iso6358':
        return (
            restriction_size
            * g.reference_density_kg_per_m3
            * math.sqrt(g.reference_temperature_k / g.temperature_k)
        )
    k, r = g.heat_capacity_ratio, g.gas_constant_j_per_kg_k
    c1 = math.sqrt(k / r * (2.0 / (k + 1.0)) ** ((k + 1.0) / (k - 1.0)))
    return restriction_size * c1 / math.sqrt(g.temperature_k)


def largest_speeds(plant: PlantParameters) -> tuple[float, float]:
    """The largest speeds [m/s] in +x and -x the valves allow (module docstring, rule 3)."""
    c, fr = plant.cylinder, plant.friction
    p0, ps = plant.ambient_pressure_pa, plant.supply_pressure_pa
    rt = plant.gas.gas_constant_j_per_kg_k * plant.gas.temperature_k
    inlet_outlet = plant.wiring == 'inlet_outlet_chamber_a'
    speeds = []
    for sign in (+1, -1):
        coulomb = (fr.curve_positive if sign > 0 else fr.curve_negative)[0]
        load = max(0.0, sign * plant.external_force_n) + coulomb
        if inlet_outlet:
            # chamber b always at the supply: +x fills a through valve a's supply path
            # against b; -x exhausts a through valve b's exhaust path
            if sign > 0:
                p_in = min(ps, p0 + ((ps - p0) * c.piston_area_b_m2 + load) / c.piston_area_a_m2)
                g = choked_gain(plant, plant.valve_a.supply_path.size_12)
                speeds.append(rt * g * ps / (p_in * c.piston_area_a_m2))
            else:
                g = choked_gain(plant, plant.valve_b.exhaust_path.size_12)
                speeds.append(rt * g / c.piston_area_a_m2)
            continue
        if sign > 0:
            area_in, area_out = c.piston_area_a_m2, c.piston_area_b_m2
            valve_in, valve_out, fcv_out = plant.valve_a, plant.valve_b, plant.flow_control_b
        else:
            area_in, area_out = c.piston_area_b_m2, c.piston_area_a_m2
            valve_in, valve_out, fcv_out = plant.valve_b, plant.valve_a, plant.flow_control_a
        p_in = min(ps, p0 + load / area_in)
        fill = rt * choked_gain(plant, valve_in.supply_path.size_12) * ps / (p_in * area_in)
        exhaust_size = valve_out.exhaust_path.size_12
        if fcv_out.enabled:  # its path out of the chamber (port 2 -> 1) in series: the smaller
            exhaust_size = min(exhaust_size, fcv_out.path.size_21)
        exhaust = rt * choked_gain(plant, exhaust_size) / area_out
        speeds.append(min(fill, exhaust))
    return speeds[0], speeds[1]


def _plant(nodes: Mapping[str, Mapping[str, Any]], source: str) -> PlantParameters:
    params = dict(nodes['plant_simulator'])
    return PlantParameters.from_parameters(params, source=source)


def rig_figures(nodes: Mapping[str, Mapping[str, Any]], *, source: str) -> RigFigures:
    """The figures of a rig (its node sections as :func:`load_rig_file` gives them)."""
    plant = _plant(nodes, source)
    sheet = read_datasheet_cylinder(nodes['plant_simulator'], source=source)
    c, gas = plant.cylinder, plant.gas
    p0, ps = plant.ambient_pressure_pa, plant.supply_pressure_pa
    gauge = ps - p0
    rt = gas.gas_constant_j_per_kg_k * gas.temperature_k
    n = gas.polytropic_index
    out = RigFigures()
    derived = 'derived from cylinder.bore_m and the rods' if sheet.areas_m2 else 'as given'
    out.add('area_a', c.piston_area_a_m2, 'm^2', 1e6, 'mm^2', f'A_a, {derived}')
    out.add('area_b', c.piston_area_b_m2, 'm^2', 1e6, 'mm^2', f'A_b, {derived}')
    for chamber, volume, dead in (
        ('a', sheet.dead_volumes_m3[0], c.dead_volume_a_m3),
        ('b', sheet.dead_volumes_m3[1], c.dead_volume_b_m3),
    ):
        rule = 'end volume + tube' if volume is not None else 'as given'
        out.add(f'dead_volume_{chamber}', dead, 'm^3', 1e6, 'cm^3', f'V_{chamber}0, {rule}')
    out.add('swept_volume_a', c.piston_area_a_m2 * c.stroke_m, 'm^3', 1e6, 'cm^3', 'A_a L')
    out.add('swept_volume_b', c.piston_area_b_m2 * c.stroke_m, 'm^3', 1e6, 'cm^3', 'A_b L')
    out.add('supply_gauge', gauge, 'Pa', 1e-5, 'bar g', 'p_s - p_0')
    inlet_outlet = plant.wiring == 'inlet_outlet_chamber_a'  # chamber b always at the supply
    pulling, force_pos = force_limits_n(
        gauge, c.piston_area_a_m2, c.piston_area_b_m2, plant.wiring
    )
    if inlet_outlet:
        out.add(
            'force_positive', force_pos, 'N', 1.0, 'N', '+x: (p_s - p_0)(A_a - A_b), b at supply'
        )
    else:
        out.add('force_positive', force_pos, 'N', 1.0, 'N', '+x: (p_s - p_0) A_a, b exhausted')
    force_neg = -pulling
    out.add('force_negative', force_neg, 'N', 1.0, 'N', '-x: (p_s - p_0) A_b, a exhausted')
    fr = plant.friction
    speed_pos, speed_neg = largest_speeds(plant)
    out.add(
        'speed_max_positive',
        speed_pos,
        'm/s',
        1e3,
        'mm/s',
        '+x: min(choked supply into a at the pressure load + Coulomb friction need, '
        'choked exhaust of b), v = R T q / (p A)',
    )
    out.add(
        'speed_max_negative',
        speed_neg,
        'm/s',
        1e3,
        'mm/s',
        '-x: as +x with the chambers exchanged',
    )
    # stiffness at mid-stroke, rest pressures
    mid = 0.5 * c.stroke_m
    pa, pb = equilibrium_pressures(
        c,
        supply_pa=ps,
        ambient_pa=p0,
        external_force_n=plant.external_force_n,
        static_friction_n=(fr.static_positive_n, fr.static_negative_n),
        wiring=plant.wiring,
        source=source,
    )
    va = c.dead_volume_a_m3 + c.piston_area_a_m2 * mid
    vb = c.dead_volume_b_m3 + c.piston_area_b_m2 * (c.stroke_m - mid)
    ka = n * pa * c.piston_area_a_m2**2 / va
    out.add('stiffness_a', ka, 'N/m', 1e-3, 'N/mm', 'n p_a A_a^2 / V_a at mid-stroke, at rest')
    if inlet_outlet:
        kb = 0.0  # the regulator holds chamber b's pressure whatever its volume: no spring
        out.add('stiffness_b', kb, 'N/m', 1e-3, 'N/mm', 'chamber b held at the supply: no spring')
    else:
        kb = n * pb * c.piston_area_b_m2**2 / vb
        out.add('stiffness_b', kb, 'N/m', 1e-3, 'N/mm', 'n p_b A_b^2 / V_b at mid-stroke, at rest')
    stiffness = ka + kb
    out.add(
        'stiffness',
        stiffness,
        'N/m',
        1e-3,
        'N/mm',
        'chamber a alone (b at supply)' if inlet_outlet else 'both chambers together',
    )
    fn = math.sqrt(stiffness / plant.moving_mass_kg) / (2.0 * math.pi)
    out.add('natural_frequency', fn, 'Hz', 1.0, 'Hz', 'sqrt(k / M) / (2 pi)')
    out.add('natural_period', 1.0 / fn, 's', 1e3, 'ms', '1 / f_n')
    gain_a = choked_gain(plant, plant.valve_a.supply_path.size_12)
    tau = va * gauge / (n * rt * gain_a * ps)
    out.add(
        'filling_time_constant',
        tau,
        's',
        1e3,
        'ms',
        'chamber a at mid-stroke, ambient to supply at the choked supply flow: '
        'V (p_s - p_0) / (n R T g p_s)',
    )
    period = float(nodes['valve_driver'].get('pwm.period_s', 0.033))
    out.add('pwm_period', period, 's', 1e3, 'ms', 'pwm.period_s')
    out.add('pwm_per_natural_period', period * fn, '-', 1.0, '-', 'T_pwm f_n')
    out.add('pwm_per_filling_time', period / tau, '-', 1.0, '-', 'T_pwm / tau')
    # (a force at supply of zero or less: the rig cannot move that way, warned below)
    share = max(
        fr.static_positive_n / force_pos if force_pos > 0.0 else 0.0,
        fr.static_negative_n / force_neg,
    )
    out.add(
        'static_friction_share',
        share,
        '-',
        100.0,
        '%',
        'max(F_S+ / F(+x), F_S- / F(-x))',
    )
    # warnings
    if period * fn > PWM_SHARE_OF_NATURAL_PERIOD:
        out.warnings.append(
            f'PWM period {period * 1e3:.1f} ms is longer than a quarter of the natural period '
            f'({0.25e3 / fn:.1f} ms): the piston follows the single pulses (a PWM ripple, '
            'possibly a limit cycle) unless friction or a flow-control valve damps it'
        )
    elif period * fn > PWM_SHARE_AIMED_AT:
        out.warnings.append(
            f'PWM period {period * 1e3:.1f} ms is longer than an eighth of the natural period '
            f'({PWM_SHARE_AIMED_AT * 1e3 / fn:.1f} ms): the pulses may keep a light piston '
            'slipping at rest (a stick-slip cycle of some 0.1 mm); a shorter period if the '
            'valves switch fast enough, or more moving mass'
        )
    if force_pos <= 0.0:
        out.warnings.append(
            f'the force at supply in +x is {force_pos:.0f} N: chamber b held at the supply '
            'pushes at least as hard as chamber a can (A_b >= A_a), so the piston cannot extend'
        )
    if share > FRICTION_SHARE:
        out.warnings.append(
            f'static friction is {share:.0%} of the force at supply (more than 20 %): '
            'stick-slip and a large steady-state error are likely'
        )
    for chamber, dead, swept in (
        ('a', c.dead_volume_a_m3, c.piston_area_a_m2 * c.stroke_m),
        ('b', c.dead_volume_b_m3, c.piston_area_b_m2 * c.stroke_m),
    ):
        if dead > swept:
            out.warnings.append(
                f'dead volume of chamber {chamber} ({dead * 1e6:.1f} cm^3) is larger than its '
                f'swept volume ({swept * 1e6:.1f} cm^3): a long tube or a wrong unit?'
            )
    if plant.external_force_n and abs(plant.external_force_n) > 0.5 * max(
        0.0, min(force_pos, force_neg)
    ):
        out.warnings.append(
            'the external force is more than half the force at supply: little is left to '
            'accelerate and hold'
        )
    return out


def format_figures(figures: RigFigures, title: str) -> str:
    """The figures as text: name, SI value, datasheet value, rule; then the warnings."""
    lines = [title]
    for f in figures.figures.values():
        si = f'{f.value:.4g} {f.unit}'
        shown = f'{f.shown:.4g} {f.shown_unit}'
        lines.append(f'  {f.name:24s} {si:>16s} {shown:>16s}   {f.rule}')
    if figures.warnings:
        lines.append('warnings:')
        lines.extend(f'  - {text}' for text in figures.warnings)
    else:
        lines.append('warnings: none')
    return '\n'.join(lines)


# ------------------------------------------------------------------------- rig new


@dataclass(frozen=True)
class LikeRig:
    """A shipped rig a new one is like: its file and its cylinder's datasheet figures."""

    name: str
    bore_m: float
    rod_diameter_m: float
    why: str


#: The shipped rigs' cylinders in datasheet terms (their files give areas).
LIKE_RIGS = {
    'laship': LikeRig(
        'laship',
        0.125,
        0.032,
        'Festo DNG-125-160 (config/laship.yaml); rod 32 mm, the DNG-125 rod, whose annulus '
        "pi/4 (125^2 - 32^2) mm^2 = 1.147e-2 m^2 is P2 Table 2's A = 1.15e-2 m^2",
    ),
    'ipa': LikeRig('ipa', 0.040, 0.016, 'P1 Table I: bore 40 mm, rod 16 mm (config/ipa.yaml)'),
}


def _like_rig_nodes(like: str) -> tuple[dict[str, dict[str, Any]], Path]:
    from pneumatic_rig.configuration.rig_file import load_rig_file, resolve_rig_file

    path = resolve_rig_file(like)
    return load_rig_file(path), path


@dataclass(frozen=True)
class Tuning:
    """A starting tuning and the reason of each value."""

    pwm_period_s: float
    p: float
    i: float
    d: float
    initial_integral: float
    reasons: dict[str, str]
    #: ``pwm.min_pulse_width_s`` and ``pid.derivative_filter_time_constant_s`` where the rule
    #: sets them (:func:`starting_tuning_inlet_outlet`); None: copied from the like-rig.
    min_pulse_width_s: float | None = None
    derivative_filter_s: float | None = None


#: The loop's velocity gain ``K_v = P v_max`` [1/s] as a share of the natural angular
#: frequency ``omega_n`` (rule 2 of :func:`starting_tuning`): ``K_v = omega_n / 8``.
#: Merritt's stability limit of a position loop around an actuator whose speed follows
#: the valve command (an integrator into a mass on a gas spring) is ``K_v < 2 zeta omega_n``
#: (H. E. Merritt, Hydraulic Control Systems, 1967, ch. 8); the air spring of a piston
#: at rest is hardly damped (its friction is stuck or Coulomb: no viscous share), so
#: ``zeta ~ 0.06`` is taken, which gives ``omega_n / 8``. On the DSNU-25-200 example
#: ``omega_n / 5`` hunts after a step and ``omega_n / 6`` to ``omega_n / 12`` do not
#: (docs/YOUR_CYLINDER.md, "The starting tuning").
VELOCITY_GAIN_SHARE = 1.0 / 8.0


def starting_pwm_period(natural_frequency_hz: float, like_pwm_period_s: float) -> float:
    """Rule 1 of :func:`starting_tuning`: ``min(T_like, 1 / (8 f_n))`` rounded down to
    1 ms, at least 5 ms."""
    period = min(like_pwm_period_s, PWM_SHARE_AIMED_AT / natural_frequency_hz)
    return max(5.0e-3, math.floor(period * 1e3 + 1e-9) / 1e3)


def starting_tuning(
    *,
    natural_frequency_hz: float,
    like_pwm_period_s: float,
    largest_speed_m_per_s: float,
    static_friction_n: float,
    force_n: float,
    resting_command: float,
) -> Tuning:
    """The starting tuning rule (docs/YOUR_CYLINDER.md, "The starting tuning").

    1. PWM period: the like-rig's, but at most an eighth of the natural period
       (``T_pwm <= 1 / (8 f_n)``: half the limit ``rig info`` warns at, so the mass filters
       the pulses), rounded down to 1 ms and not below 5 ms (some 2-3 switching times of a
       fast solenoid valve).
    2. P: a loop velocity gain ``K_v = P v_max`` of :data:`VELOCITY_GAIN_SHARE` ``omega_n``
       (``v_max`` the smaller of the largest speeds ``rig info`` prints: the speed per unit
       of u): ``P = omega_n / (8 v_max)``. With static friction ``F_S`` the piston then
       stops within ``e_f = F_S / (F P)`` of the setpoint (u = 1 gives about the force at
       supply F), the steady-state error this tuning allows.
    3. I = 0: a PD loop. An integral with static friction above the Coulomb friction makes
       a hunting limit cycle whatever its gain (it winds up while the piston sticks within
       ``e_f`` and the piston jumps past on breaking loose: Olsson & Astrom, "Friction
       generated limit cycles", IEEE Trans. Control Syst. Technol. 9(4), 2001); the
       command that holds the load instead is a fixed integral, rule 5.
    4. D: a derivative time ``T_d = 1 / K_v``, ``D = P / K_v = 1 / v_max``: the command is
       ``u = (K_v e - v) / v_max``, the difference between the approach speed ``K_v e``
       asked for and the speed ``v``, over the largest speed (no overshoot of the approach).
    5. ``pid.initial_integral`` = ``resting_command`` (:func:`resting_command`): the
       command that holds the piston at its initial position, so the loop starts at rest;
       with I = 0 it stays the feedforward of the load the datasheet gives.
    """
    period = starting_pwm_period(natural_frequency_hz, like_pwm_period_s)
    omega_n = 2.0 * math.pi * natural_frequency_hz
    velocity_gain = VELOCITY_GAIN_SHARE * omega_n
    p = velocity_gain / largest_speed_m_per_s
    d = p / velocity_gain
    band = static_friction_n / (force_n * p)
    reasons = {
        'period': (
            f'derived: min(like-rig {like_pwm_period_s * 1e3:.0f} ms, 1 / (8 f_n) = '
            f'{PWM_SHARE_AIMED_AT * 1e3 / natural_frequency_hz:.1f} ms) rounded down to 1 ms, '
            '>= 5 ms'
        ),
        'p': (
            f'derived: K_v / v_max, K_v = omega_n / 8 = {velocity_gain:.3g} 1/s (below '
            f"Merritt's 2 zeta omega_n), v_max = {largest_speed_m_per_s * 1e3:.3g} mm/s; "
            f'the piston stops within F_S / (F P) = {band * 1e3:.2g} mm'
        ),
        'i': (
            'derived: 0, a PD loop: an integral with static friction hunts (docs/'
            'YOUR_CYLINDER.md); pid.initial_integral holds the load'
        ),
        'd': (
            f'derived: P / K_v = 1 / v_max (T_d = 1 / K_v = {1e3 / velocity_gain:.0f} ms): '
            'u = (K_v e - v) / v_max'
        ),
        'initial_integral': (
            'derived: u_rest, the command whose duty cycles hold the piston at '
            'initial.position_m (zero mean net force over a PWM period, valves in periodic '
            'steady state, root found on the plant model): a start at rest'
        ),
    }
    return Tuning(period, p, 0.0, d, resting_command, reasons)


#: ``v_max D`` of the inlet/outlet rule (rule 3 of :func:`starting_tuning_inlet_outlet`): the
#: velocity feedback stiffens the air spring of chamber a by ``1 + v_max D`` = 4 during a
#: slip, cutting the stick-slip jump and the dead band that captures it to a quarter.
#: Measured on the two IPA-like cylinders of docs/YOUR_CYLINDER.md (4 steps each): 3 settles
#: all 8 runs, 5 one run fewer (0.5 mm off), 0 (no D) hunts.
INLET_OUTLET_SPEED_FEEDBACK = 3.0
#: The least damping ratio the inlet/outlet rule takes for the air spring of chamber a
#: (where the friction curve gives no viscous share): Merritt's "hardly damped" figure.
LEAST_DAMPING_RATIO = 0.05


def starting_tuning_inlet_outlet(
    *,
    stiffness_a_n_per_m: float,
    moving_mass_kg: float,
    viscous_n_s_per_m: float,
    largest_speed_m_per_s: float,
    stick_slip_force_n: float,
    like_pwm_period_s: float,
    sample_period_s: float,
    resting_command: float,
) -> Tuning:
    """The starting tuning of an IPA-like rig (``inlet_outlet_chamber_a``: 2/2 inlet and outlet
    valves on chamber a, chamber b held at the supply; docs/YOUR_CYLINDER.md, "The starting
    tuning"). With both valves shut the chamber's air mass is held, so its pressure
    integrates u: the piston's speed follows u (``v ~ v_max u``) into a mass on the air
    spring of chamber a alone (``k_a``; chamber b at the supply is no spring).

    1. PWM period: ``min(T_like, 1 / (8 f_a))``, ``f_a = sqrt(k_a / M) / (2 pi)``, rounded
       down to 1 ms, at least 5 ms (rule 1 of :func:`starting_tuning` on chamber a's spring).
    2. D = ``INLET_OUTLET_SPEED_FEEDBACK / v_max`` (``v_max D = 3``), through a first-order
       filter of two controller samples (the derivative of an encoder count over one sample
       is a spike of pitch / T_s).
    3. P = ``K_v / v_max`` with ``K_v = zeta omega_a (1 + v_max D) / 2``: half the stability
       limit of ``s^3 + 2 zeta omega_a s^2 + omega_a^2 (1 + v_max D) s + v_max P omega_a^2``
       (Routh; the integrator, the mass on chamber a's spring with the viscous friction's
       damping ``zeta = c_1 / (2 sqrt(k_a M))``, at least :data:`LEAST_DAMPING_RATIO`, and the
       speed feedback D). Merritt's ``K_v < 2 zeta omega_n`` at D = 0.
    4. I = 0: the plant already integrates u.
    5. A dead band, as ``pwm.min_pulse_width_s`` (the valve driver drops shorter pulses, so
       the valves stay shut and the pressure is held): ``w = T_pwm P e_d``, the command
       ``|u| < P e_d`` shut, with ``e_d = (F_S - F_C) / (k_a (1 + v_max D))``. Without it
       the loop hunts whatever its gains: while the piston sticks at an error e the held
       chamber keeps integrating ``P e`` until the force breaks it loose, and it jumps
       ``~2 (F_S - F_C) / (k_a (1 + v_max D))`` (the excess of static over Coulomb friction
       on the D-stiffened spring), past the setpoint and back (the stiction cycle of an
       integrating loop). ``e_d`` is half that jump: a jump ends inside the band and the
       piston stays there. The price: it rests anywhere within ``e_d`` of the setpoint.
    6. ``pid.initial_integral`` = ``resting_command`` (~0 here: the held chamber needs no
       command to hold the piston).
    """
    omega_a = math.sqrt(stiffness_a_n_per_m / moving_mass_kg)
    f_a = omega_a / (2.0 * math.pi)
    period = starting_pwm_period(f_a, like_pwm_period_s)
    zeta = max(
        LEAST_DAMPING_RATIO,
        viscous_n_s_per_m / (2.0 * math.sqrt(stiffness_a_n_per_m * moving_mass_kg)),
    )
    feedback = INLET_OUTLET_SPEED_FEEDBACK
    d = feedback / largest_speed_m_per_s
    velocity_gain = 0.5 * zeta * omega_a * (1.0 + feedback)
    p = velocity_gain / largest_speed_m_per_s
    band = max(0.0, stick_slip_force_n) / (stiffness_a_n_per_m * (1.0 + feedback))
    p_written = float(f'{p:.3g}')
    width = float(f'{period * p_written * band:.2g}')
    filter_s = 2.0 * sample_period_s
    reasons = {
        'period': (
            f'derived: min(like-rig {like_pwm_period_s * 1e3:.0f} ms, 1 / (8 f_a) = '
            f'{PWM_SHARE_AIMED_AT * 1e3 / f_a:.1f} ms) rounded down to 1 ms, >= 5 ms; '
            f'f_a = {f_a:.1f} Hz, '
            'chamber a alone (b is held at the supply)'
        ),
        'p': (
            f'derived: K_v / v_max, K_v = zeta omega_a (1 + v_max D) / 2 = '
            f'{velocity_gain:.3g} 1/s (half the Routh limit), zeta = {zeta:.2f} (viscous '
            f'friction on chamber a), omega_a = {omega_a:.3g} rad/s, v_max = '
            f'{largest_speed_m_per_s * 1e3:.3g} mm/s'
        ),
        'i': 'derived: 0, the held chamber a already integrates u (docs/YOUR_CYLINDER.md)',
        'd': (f'derived: {feedback:g} / v_max (v_max D = {feedback:g}): stiffens the slip 4x'),
        'filter': (
            f'derived: 2 controller samples ({filter_s * 1e3:g} ms): an encoder count over '
            'one sample is a speed spike'
        ),
        'min_pulse': (
            f'derived: dead band T_pwm P e_d, e_d = (F_S - F_C) / (k_a (1 + v_max D)) = '
            f'{band * 1e3:.2f} mm, half the stick-slip jump: the valves shut and the piston '
            'rests within e_d (without it the loop hunts)'
        ),
        'initial_integral': (
            'derived: u_rest, the command whose duty cycles hold the piston at '
            'initial.position_m (zero mean net force over a PWM period, valves in periodic '
            'steady state, root found on the plant model): a start at rest'
        ),
    }
    return Tuning(period, p, 0.0, d, resting_command, reasons, width, filter_s)


#: How long :func:`resting_command` lets the chambers settle at a constant command [s]:
#: some 2 time constants of a chamber filling through LASHIP-style needle valves (~1.4 s
#: on the example), from the rest pressures of ``initial.equilibrium``, which are already
#: within ~1 kPa of the answer.
REST_SETTLE_S = 3.0


def _held(plant: PlantParameters) -> PlantParameters:
    """``plant`` with a static friction no pneumatic force reaches: the piston stays put."""
    return dataclasses.replace(
        plant,
        friction=dataclasses.replace(
            plant.friction, static_positive_n=1.0e12, static_negative_n=1.0e12
        ),
    )


def mean_rest_force(
    plant: PlantParameters,
    u: float,
    *,
    duty_cycle_law: str,
    period_s: float,
    min_pulse_width_s: float = 0.0,
    settle_s: float = REST_SETTLE_S,
) -> float:
    """The mean net force [N] (pneumatic force less the external force, +x) on the piston
    held at ``initial.position_m`` when the command ``u`` is applied for good.

    The rig's duty-cycle law turns ``u`` into the two duty cycles; each PWM period switches
    a gate on at its start for ``d T`` (a pulse or gap shorter than the minimum width
    dropped, as the valve driver does); after ``settle_s`` from the plant's initial state
    the force is averaged over one more period (90 samples).
    """
    from pneumatic_rig_model.duty_cycle import duty_cycle_law as law_of
    from pneumatic_rig_model.plant import Plant

    duty_a, duty_b = law_of(duty_cycle_law, source='<rig new>')(u)

    def on_time(duty: float) -> float:
        if duty * period_s < min_pulse_width_s:
            return 0.0
        if (1.0 - duty) * period_s < min_pulse_width_s:
            return period_s
        return duty * period_s

    on_a, on_b = on_time(duty_a), on_time(duty_b)
    core = Plant(_held(plant))
    edges = sorted({0.0, on_a, on_b, period_s})
    for _ in range(max(10, math.ceil(settle_s / period_s))):
        for start, end in pairwise(edges):
            core.advance(end - start, on_a > start, on_b > start)
    samples = 90
    total = 0.0
    for k in range(samples):
        start = k * period_s / samples
        core.advance(period_s / samples, on_a > start, on_b > start)
        total += core.state().pneumatic_force_n
    return total / samples - plant.external_force_n


def resting_command(
    plant: PlantParameters,
    *,
    duty_cycle_law: str,
    period_s: float,
    min_pulse_width_s: float = 0.0,
    bounds: tuple[float, float] = (-1.0, 1.0),
) -> float:
    """``u_rest``: the constant command whose duty cycles hold the piston at rest at
    ``initial.position_m``, the root of :func:`mean_rest_force` in ``bounds``
    (scipy's brentq, to 1e-4).

    Open loop on the plant model itself (the piston held, so the chambers reach the
    periodic steady state of the PWM at that position): the mean net force over a period
    is zero there. Not an analytic mass-flow balance ``d q_in(p) = (1 - d) q_out(p)``:
    that holds at the mean pressure only where the ripple is negligible, and the pipe of
    a flow-control valve pulses between supply and exhaust each period. Under the LASHIP
    law with an asymmetric cylinder ``u_rest < 0``: valve b on for good (chamber b at the
    supply), valve a pulsed so that chamber a averages the pressure
    ``initial.equilibrium`` starts it at (``(p_s - p_0) A_b / A_a`` gauge, unloaded).

    Raises:
        ConfigError: no command in ``bounds`` holds the load (no sign change).
    """
    from scipy.optimize import brentq

    def force(u: float) -> float:
        return mean_rest_force(
            plant,
            u,
            duty_cycle_law=duty_cycle_law,
            period_s=period_s,
            min_pulse_width_s=min_pulse_width_s,
        )

    low, high = bounds
    f_low, f_high = force(low), force(high)
    if f_low == 0.0:
        return low
    if f_high == 0.0:
        return high
    if f_low * f_high > 0.0:
        raise ConfigError(
            '<rig new>',
            'pid.initial_integral',
            f'no command in [{low}, {high}] holds the piston at rest (mean net force '
            f'{f_low:+.1f} N at u = {low}, {f_high:+.1f} N at u = {high}): the load is '
            'too large for the supply',
        )
    return float(brentq(force, low, high, xtol=1.0e-4))


#: The tubes from the valves to the ports when the datasheet does not give them [m]: a 6 x 1 mm
#: tube (the valves' QS-6 push-in fittings), the valve 0.3 m from the port.
ASSUMED_TUBE_INNER_DIAMETER_M = 4.0e-3
ASSUMED_TUBE_LENGTH_M = 0.3


@dataclass(frozen=True)
class Datasheet:
    """What ``rig new`` is given (SI units; None: derived by the rule written beside it)."""

    like: str
    bore_m: float
    rod_diameter_m: float
    stroke_m: float
    moving_mass_kg: float
    supply_gauge_pa: float
    second_rod_diameter_m: float = 0.0
    rod_side: str = 'b'
    end_volume_a_m3: float | None = None
    end_volume_b_m3: float | None = None
    tube_inner_diameter_m: float | None = None
    tube_length_m: float | None = None
    external_force_n: float = 0.0
    position_m: float | None = None
    static_friction_n: float | None = None
    description: str = ''


def _tube_diameter_m(sheet: Datasheet) -> float:
    """The tubes' inner diameter [m]: given, else :data:`ASSUMED_TUBE_INNER_DIAMETER_M`."""
    given = sheet.tube_inner_diameter_m
    return ASSUMED_TUBE_INNER_DIAMETER_M if given is None else given


def _tube_length_m(sheet: Datasheet) -> float:
    """Each tube's length [m]: given, else :data:`ASSUMED_TUBE_LENGTH_M`."""
    return ASSUMED_TUBE_LENGTH_M if sheet.tube_length_m is None else sheet.tube_length_m


def _number(value: float) -> str:
    """A float as rcl reads a double (never an integer)."""
    text = f'{value:.6g}'
    if not any(ch in text for ch in '.en'):
        text += '.0'
    return text


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, float):
        return _number(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(_value(v) for v in value) + ']'
    return str(value)


def _emit(section: str, entries: Sequence[tuple[str, Any, str]]) -> list[str]:
    """YAML lines of one node section, nested by the dotted keys, each with its comment."""
    lines = [f'{section}:', '  ros__parameters:']
    open_path: list[str] = []
    for key, value, comment in entries:
        if key.startswith('#'):
            lines.append(' ' * (4 + 2 * len(open_path)) + key)
            continue
        parts = key.split('.')
        groups = parts[:-1]
        common = 0
        while common < min(len(groups), len(open_path)) and groups[common] == open_path[common]:
            common += 1
        open_path = open_path[:common]
        for group in groups[common:]:
            lines.append(' ' * (4 + 2 * len(open_path)) + f'{group}:')
            open_path.append(group)
        text = ' ' * (4 + 2 * len(open_path)) + f'{parts[-1]}: {_value(value)}'
        lines.append(f'{text:44s} # {comment}' if comment else text)
    return lines


_COPIED_PLANT_PREFIXES = (
    'integration_step_s',
    'publish_rate_hz',
    'seed',
    'gas.',
    'pneumatics.',
    'valve_a.',
    'valve_b.',
    'flow_control_a.',
    'flow_control_b.',
    'sensors.',
)


def _like_comments(path: Path) -> dict[str, str]:
    """The comment beside each value of a rig file, by its flat key (plant and controller)."""
    comments: dict[str, str] = {}
    stack: list[tuple[int, str]] = []
    for raw in path.read_text(encoding='utf-8').splitlines():
        stripped = raw.strip()
        if not stripped or stripped.startswith('#') or ':' not in stripped:
            continue
        indent = len(raw) - len(raw.lstrip())
        key, _, rest = stripped.partition(':')
        while stack and stack[-1][0] >= indent:
            stack.pop()
        value, _, comment = rest.partition(' #')
        if value.strip() == '':
            stack.append((indent, key))
            continue
        names = [name for _, name in stack if name not in ('ros__parameters',)]
        flat = '.'.join([*names[1:], key]) if names else key
        if comment.strip():
            comments.setdefault(flat, comment.strip())
    return comments


def _scaled(value: float, factor: float) -> float:
    return float(f'{value * factor:.3g}')


#: ``rig new`` datasheet values outside these [SI] are refused: field -> (command-line option,
#: lowest, highest, unit). The cylinders modelled run from ISO 6432 minis (8 mm bore) to ISO
#: 15552's 320 mm, with strokes up to a few metres and industrial supplies up to 16 bar; the
#: margins are wide, so that only a value in the wrong unit (25 for a 25 mm bore, 6 for
#: 6 bar) lands outside. The lowest is 0 where 0 means none.
DATASHEET_RANGES: dict[str, tuple[str, float, float, str]] = {
    'bore_m': ('--bore', 0.002, 0.5, 'm'),
    'rod_diameter_m': ('--rod', 0.0, 0.5, 'm'),
    'stroke_m': ('--stroke', 0.001, 6.0, 'm'),
    'moving_mass_kg': ('--mass', 0.001, 1.0e4, 'kg'),
    'supply_gauge_pa': ('--supply-gauge', 1.0e4, 2.0e6, 'Pa'),
    'second_rod_diameter_m': ('--second-rod', 0.0, 0.5, 'm'),
    'tube_inner_diameter_m': ('--tube-inner-diameter', 0.0005, 0.05, 'm'),
    'tube_length_m': ('--tube-length', 0.0, 50.0, 'm'),
}
_UNIT_HINTS = {
    'm': 'metres: a 25 mm bore is 0.025',
    'kg': 'kilograms: 500 g is 0.5',
    'Pa': 'pascals, gauge: 6 bar is 6.0e5',
}


def check_datasheet_values(sheet: Datasheet) -> None:
    """Refuse a value of ``sheet`` outside :data:`DATASHEET_RANGES`, naming its option and
    the SI unit (a value typed in mm, bar or g)."""
    for name, (option, low, high, unit) in DATASHEET_RANGES.items():
        value = getattr(sheet, name)
        if value is not None and not low <= value <= high:
            raise ConfigError(
                '<command line>',
                option,
                f'{value:g} {unit} is outside {low:g}..{high:g} {unit}, the range of the '
                f'cylinders this models; the values are SI ({_UNIT_HINTS[unit]})',
            )


def new_rig_text(sheet: Datasheet) -> str:
    """A complete, commented rig file for the cylinder of ``sheet``, like ``sheet.like``
    (values checked first: :func:`check_datasheet_values`)."""
    check_datasheet_values(sheet)
    if sheet.like not in LIKE_RIGS:
        raise ConfigError('--like', 'like', f'expected one of {", ".join(LIKE_RIGS)}')
    like = LIKE_RIGS[sheet.like]
    like_nodes, like_path = _like_rig_nodes(sheet.like)
    like_source = f'config/{like_path.name}'
    comments = _like_comments(like_path)
    like_plant_flat = like_nodes['plant_simulator']
    like_plant = PlantParameters.from_parameters(like_plant_flat, source=str(like_path))
    if not 0.0 < sheet.rod_diameter_m < sheet.bore_m and sheet.rod_diameter_m != 0.0:
        raise ConfigError(
            '--rod', 'rod', f'a rod of {sheet.rod_diameter_m} m does not fit the bore'
        )
    ambient = like_plant.ambient_pressure_pa
    supply = ambient + sheet.supply_gauge_pa
    # geometry
    area_rod = circle_area(sheet.bore_m) - circle_area(sheet.rod_diameter_m)
    area_other = circle_area(sheet.bore_m) - circle_area(sheet.second_rod_diameter_m)
    area_a, area_b = (area_rod, area_other) if sheet.rod_side == 'a' else (area_other, area_rod)
    like_c = like_plant.cylinder
    dead_length = 0.5 * (
        like_c.dead_volume_a_m3 / like_c.piston_area_a_m2
        + like_c.dead_volume_b_m3 / like_c.piston_area_b_m2
    )
    ends = []
    end_reasons = []
    for chamber, given, area in (
        ('a', sheet.end_volume_a_m3, area_a),
        ('b', sheet.end_volume_b_m3, area_b),
    ):
        if given is not None:
            ends.append(given)
            end_reasons.append('given (--end-volume-' + chamber + ')')
        else:
            ends.append(float(f'{area * dead_length:.3g}'))
            end_reasons.append(
                f"assumed: A_{chamber} x {dead_length * 1e3:.2f} mm, the like-rig's dead "
                f'volume per area ({like_source}: V_0 / A); measure it (docs/YOUR_CYLINDER.md)'
            )
    # friction: scaled with the seal perimeter (piston seal pi D + rod seals pi d)
    perimeter = sheet.bore_m + sheet.rod_diameter_m + sheet.second_rod_diameter_m
    like_perimeter = like.bore_m + like.rod_diameter_m
    scale = perimeter / like_perimeter
    fr = like_plant.friction
    friction_rule = (
        f'assumed: {like_source} x {scale:.3f}, the seal perimeter ratio (D + d) / '
        f'(D_like + d_like) = {perimeter * 1e3:.0f} / {like_perimeter * 1e3:.0f} mm'
    )
    static_pos = _scaled(fr.static_positive_n, scale)
    static_neg = _scaled(fr.static_negative_n, scale)
    static_rule = friction_rule
    if sheet.static_friction_n is not None:
        static_pos = static_neg = sheet.static_friction_n
        static_rule = 'given (--static-friction)'
    position = 0.5 * sheet.stroke_m if sheet.position_m is None else sheet.position_m
    # the plant's flat section, for the figures
    plant_flat: dict[str, Any] = {
        key: value
        for key, value in like_plant_flat.items()
        if key.startswith(_COPIED_PLANT_PREFIXES)
    }
    geometry = {
        'cylinder.bore_m': sheet.bore_m,
        'cylinder.rod_diameter_m': sheet.rod_diameter_m,
        'cylinder.second_rod_diameter_m': sheet.second_rod_diameter_m,
        'cylinder.rod_side': sheet.rod_side,
        'cylinder.stroke_m': sheet.stroke_m,
        'cylinder.end_volume_a_m3': ends[0],
        'cylinder.end_volume_b_m3': ends[1],
        'cylinder.tube_a.inner_diameter_m': _tube_diameter_m(sheet),
        'cylinder.tube_a.length_m': _tube_length_m(sheet),
        'cylinder.tube_b.inner_diameter_m': _tube_diameter_m(sheet),
        'cylinder.tube_b.length_m': _tube_length_m(sheet),
        'supply_pressure_pa': supply,
        'ambient_pressure_pa': ambient,
    }
    friction = {
        'friction.static_positive_n': static_pos,
        'friction.static_negative_n': static_neg,
        'friction.limit_speed_positive_m_per_s': fr.limit_speed_positive_m_per_s,
        'friction.limit_speed_negative_m_per_s': fr.limit_speed_negative_m_per_s,
        'friction.stick_speed_ratio': fr.stick_speed_ratio,
        'friction.curve_positive_coefficients': [_scaled(v, scale) for v in fr.curve_positive],
        'friction.curve_negative_coefficients': [_scaled(v, scale) for v in fr.curve_negative],
    }
    # flow-control valves (meter-out needle valves): set for the like-rig's piston speed, so
    # their conductances scale with the piston area
    area_scale = (
        0.5 * (area_a + area_b) / (0.5 * (like_c.piston_area_a_m2 + like_c.piston_area_b_m2))
    )
    fcv_rule = (
        f'derived: {like_source} x {area_scale:.4f}, the piston area ratio: the needle valve '
        "set for the like-rig's piston speed"
    )
    for key in list(plant_flat):
        if key.startswith('flow_control_') and key.endswith('_conductance_m3_per_s_pa'):
            plant_flat[key] = float(f'{plant_flat[key] * area_scale:.3g}')
    plant_flat.update(geometry)
    plant_flat.update(friction)
    plant_flat.update(
        {
            'load.moving_mass_kg': sheet.moving_mass_kg,
            'load.external_force_n': sheet.external_force_n,
            'initial.position_m': position,
            'initial.equilibrium': True,
        }
    )
    like_driver = like_nodes['valve_driver']
    like_controller = like_nodes['controller']
    new_nodes = {'plant_simulator': plant_flat, 'valve_driver': dict(like_driver)}
    figures = rig_figures(new_nodes, source='<rig new>')

    def speed(f: RigFigures) -> float:
        return min(f['speed_max_positive'], f['speed_max_negative'])

    like_period = float(like_driver['pwm.period_s'])
    inlet_outlet = like_plant.wiring == 'inlet_outlet_chamber_a'
    # (inlet/outlet wiring: chamber b held at the supply, chamber a's spring alone)
    period = starting_pwm_period(figures['natural_frequency'], like_period)
    law = str(like_controller['duty_cycle_law'])
    u_rest = resting_command(
        PlantParameters.from_parameters(plant_flat, source='<rig new>'),
        duty_cycle_law=law,
        period_s=period,
        min_pulse_width_s=float(like_driver.get('pwm.min_pulse_width_s', 0.0)),
        bounds=(
            max(float(like_controller['pid.u_min']), float(like_controller['pid.i_min'])),
            min(float(like_controller['pid.u_max']), float(like_controller['pid.i_max'])),
        ),
    )
    if inlet_outlet:
        curves = (
            friction['friction.curve_positive_coefficients'],
            friction['friction.curve_negative_coefficients'],
        )
        tuning = starting_tuning_inlet_outlet(
            stiffness_a_n_per_m=figures['stiffness_a'],
            moving_mass_kg=sheet.moving_mass_kg,
            viscous_n_s_per_m=0.5 * (curves[0][1] + curves[1][1]),
            largest_speed_m_per_s=speed(figures),
            stick_slip_force_n=max(static_pos - curves[0][0], static_neg - curves[1][0]),
            like_pwm_period_s=like_period,
            sample_period_s=float(like_controller['sample_period_s']),
            resting_command=round(u_rest, 3) + 0.0,
        )
    else:
        tuning = starting_tuning(
            natural_frequency_hz=figures['natural_frequency'],
            like_pwm_period_s=like_period,
            largest_speed_m_per_s=speed(figures),
            static_friction_n=max(static_pos, static_neg),
            force_n=min(figures['force_positive'], figures['force_negative']),
            resting_command=round(u_rest, 3) + 0.0,  # to 1e-3 (the brentq tolerance is 1e-4)
        )
    tuning.reasons['initial_integral'] += (
        f' ({law} law, {period * 1e3:g} ms PWM: u_rest = {u_rest:.4f}; '
        'configuration/datasheet.resting_command)'
    )
    rod_text = (
        'x = 0 is the retracted end (the piston at the cap), x > 0 extends the rod'
        if sheet.rod_side == 'b'
        else 'x = 0 is the extended end (the piston at the rod-end cap), x > 0 retracts the rod'
    )
    fig = figures.figures
    header = [
        f'# {sheet.description or "A cylinder from its datasheet"}: written by '
        f'`pneumatic-rig rig new --like {sheet.like}`.',
        '# ROS 2 parameter file; SI units, absolute pressures (the supply is given as gauge).',
        '# Every value says where it comes from: given (the datasheet), derived: (the rule),',
        f'# assumed: (the rule; measure it), or copied from the like-rig {like_source} (its',
        '# source is written there). `pneumatic-rig rig info FILE` prints the figures.',
        '#',
        '# SIGN CONVENTION: chamber a grows with x. x = 0 at the a-side end of the stroke,',
        f'# x > 0 towards the b-side end, up to the stroke. Chamber {sheet.rod_side} is the rod '
        f'side, so {rod_text}.',
        '#',
        f'# Derived figures (rig info): A_a = {fig["area_a"].shown:.1f} mm^2, A_b = '
        f'{fig["area_b"].shown:.1f} mm^2, V_a0 = {fig["dead_volume_a"].shown:.2f} cm^3, '
        f'V_b0 = {fig["dead_volume_b"].shown:.2f} cm^3,',
        f'# force at supply {fig["force_positive"].value:.0f} N (+x) / '
        f'{fig["force_negative"].value:.0f} N (-x), natural frequency at mid-stroke '
        f'{fig["natural_frequency"].value:.1f} Hz, largest speed '
        f'{figures["speed_max_positive"] * 1e3:.0f} mm/s (+x) / '
        f'{figures["speed_max_negative"] * 1e3:.0f} mm/s (-x).',
    ]
    like_text = f'as {like_source}'

    def copied(key: str) -> str:
        why = comments.get(key, '')
        return f'copied: {like_text}' + (f' ({why})' if why else '')

    shared = [
        ('cylinder.bore_m', sheet.bore_m, 'given: datasheet bore D'),
        ('cylinder.rod_diameter_m', sheet.rod_diameter_m, 'given: datasheet rod diameter d'),
        (
            'cylinder.second_rod_diameter_m',
            sheet.second_rod_diameter_m,
            "given: a double-rod cylinder's second rod (0: single rod)",
        ),
        ('cylinder.rod_side', sheet.rod_side, f'given: chamber {sheet.rod_side} holds the rod'),
        ('cylinder.stroke_m', sheet.stroke_m, 'given: datasheet stroke L'),
        ('cylinder.end_volume_a_m3', ends[0], end_reasons[0]),
        ('cylinder.end_volume_b_m3', ends[1], end_reasons[1]),
        (
            'cylinder.tube_a.inner_diameter_m',
            _tube_diameter_m(sheet),
            "assumed: 6 x 1 mm tube (the valves' QS-6 push-in fittings)"
            if sheet.tube_inner_diameter_m is None
            else 'given (--tube-inner-diameter)',
        ),
        (
            'cylinder.tube_a.length_m',
            _tube_length_m(sheet),
            'assumed: valve 0.3 m from the port'
            if sheet.tube_length_m is None
            else 'given (--tube-length)',
        ),
        ('cylinder.tube_b.inner_diameter_m', _tube_diameter_m(sheet), 'as tube_a'),
        ('cylinder.tube_b.length_m', _tube_length_m(sheet), 'as tube_a'),
        (
            'supply_pressure_pa',
            supply,
            f'given: {sheet.supply_gauge_pa / 1e5:g} bar gauge + ambient',
        ),
        ('ambient_pressure_pa', ambient, copied('ambient_pressure_pa')),
    ]
    plant_entries: list[tuple[str, Any, str]] = []
    for key, value in like_plant_flat.items():
        if key.startswith('flow_control_') and key.endswith('_conductance_m3_per_s_pa'):
            plant_entries.append((key, plant_flat[key], fcv_rule))
        elif key.startswith(_COPIED_PLANT_PREFIXES):
            plant_entries.append((key, value, copied(key)))
    plant_entries += [
        ('load.moving_mass_kg', sheet.moving_mass_kg, 'given: piston, rod and load'),
        (
            'load.external_force_n',
            sheet.external_force_n,
            'given' if sheet.external_force_n else 'assumed: unloaded (against +x)',
        ),
        ('friction.static_positive_n', static_pos, static_rule),
        ('friction.static_negative_n', static_neg, static_rule),
        (
            'friction.limit_speed_positive_m_per_s',
            fr.limit_speed_positive_m_per_s,
            f'assumed: as {like_source} (a few mm/s)',
        ),
        ('friction.limit_speed_negative_m_per_s', fr.limit_speed_negative_m_per_s, 'as above'),
        ('friction.stick_speed_ratio', fr.stick_speed_ratio, f'as {like_source}'),
        (
            'friction.curve_positive_coefficients',
            friction['friction.curve_positive_coefficients'],
            friction_rule,
        ),
        (
            'friction.curve_negative_coefficients',
            friction['friction.curve_negative_coefficients'],
            'as above',
        ),
        (
            'initial.position_m',
            position,
            'given (--position)' if sheet.position_m is not None else 'assumed: mid-stroke',
        ),
        (
            'initial.equilibrium',
            True,
            'the plant computes chamber pressures of zero net force here, the mean '
            'pressures of the valves at u_rest (pid.initial_integral): at rest at t = 0',
        ),
    ]
    plant_entries.sort(key=lambda entry: _plant_order(entry[0]))
    driver_entries: list[tuple[str, Any, str]] = []
    for key, value in like_driver.items():
        if key == 'pwm.period_s':
            driver_entries.append((key, tuning.pwm_period_s, tuning.reasons['period']))
        elif key == 'pwm.min_pulse_width_s' and tuning.min_pulse_width_s is not None:
            driver_entries.append((key, tuning.min_pulse_width_s, tuning.reasons['min_pulse']))
        elif key.startswith(('pwm.', 'command_timeout_s')):
            driver_entries.append((key, value, copied(key)))
    controller_entries: list[tuple[str, Any, str]] = []
    for key, value in like_controller.items():
        if key.startswith(('cylinder.', 'supply_pressure_pa', 'ambient_pressure_pa')):
            continue
        if key == 'pid.initial_integral':
            continue  # written below: u_rest of this rig
        if key in ('pid.p', 'pid.i', 'pid.d'):
            tuned = {'pid.p': tuning.p, 'pid.i': tuning.i, 'pid.d': tuning.d}[key]
            controller_entries.append(
                (key, float(f'{tuned:.3g}'), tuning.reasons[key.split('.')[1]])
            )
        elif (
            key == 'pid.derivative_filter_time_constant_s'
            and tuning.derivative_filter_s is not None
        ):
            controller_entries.append((key, tuning.derivative_filter_s, tuning.reasons['filter']))
        else:
            controller_entries.append((key, value, copied(key)))
    controller_entries.append(
        ('pid.initial_integral', tuning.initial_integral, tuning.reasons['initial_integral'])
    )
    lines = [
        *header,
        *_emit('/**', shared),
        '',
        *_emit('/**/plant_simulator', plant_entries),
        '',
        *_emit('/**/valve_driver', driver_entries),
        '',
        *_emit('/**/controller', controller_entries),
    ]
    return '\n'.join(lines) + '\n'


_PLANT_ORDER = (
    'integration_step_s',
    'publish_rate_hz',
    'seed',
    'gas.',
    'load.',
    'pneumatics.',
    'valve_a.',
    'valve_b.',
    'flow_control_a.',
    'flow_control_b.',
    'friction.',
    'initial.',
    'sensors.',
)


def _plant_order(key: str) -> int:
    for index, prefix in enumerate(_PLANT_ORDER):
        if key.startswith(prefix):
            return index
    return len(_PLANT_ORDER)
